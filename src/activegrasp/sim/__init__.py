"""MuJoCo simulation: hand model, objects, scene, depth camera, grasp trial (the label oracle).

This layer imports MuJoCo and numpy, never torch.
"""

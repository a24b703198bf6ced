"""Metrics and evaluation of grasp models and planners."""

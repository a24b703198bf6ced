"""Grasp planners: the geometric heuristic of the paper's data collection."""

from activegrasp.planning.heuristic import HeuristicConfig, HeuristicPlanner

__all__ = ["HeuristicConfig", "HeuristicPlanner"]

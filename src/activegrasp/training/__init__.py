"""Fitting the grasp model on stored grasp datasets."""

from activegrasp.training.data import GraspData, load_grasp_data
from activegrasp.training.train import TrainConfig, train_model

__all__ = ["GraspData", "TrainConfig", "load_grasp_data", "train_model"]

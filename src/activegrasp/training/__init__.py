"""Fitting the grasp model on stored grasp datasets."""

from activegrasp.training.autoencoder import train_autoencoder
from activegrasp.training.data import GraspData, load_grasp_data
from activegrasp.training.heads import HeadData, HeadUpdateConfig, head_metrics, update_heads
from activegrasp.training.train import TrainConfig, config_of, head_data, train_model

__all__ = [
    "GraspData",
    "HeadData",
    "HeadUpdateConfig",
    "TrainConfig",
    "config_of",
    "head_data",
    "head_metrics",
    "load_grasp_data",
    "train_autoencoder",
    "train_model",
    "update_heads",
]

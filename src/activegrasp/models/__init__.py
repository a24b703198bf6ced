"""The learned grasp model (METHOD section 3): voxel encoder, success classifier, MDN prior.

This layer imports torch, never MuJoCo.
"""

from activegrasp.models.grasp_model import (
    MODEL_FORMAT,
    MODEL_FORMAT_VERSION,
    GraspModel,
    load_model,
    save_model,
)
from activegrasp.models.networks import (
    MDNPrior,
    ShapeCompletionAE,
    SuccessClassifier,
    VoxelDecoder,
    VoxelEncoder,
)

__all__ = [
    "MODEL_FORMAT",
    "MODEL_FORMAT_VERSION",
    "GraspModel",
    "MDNPrior",
    "ShapeCompletionAE",
    "SuccessClassifier",
    "VoxelDecoder",
    "VoxelEncoder",
    "load_model",
    "save_model",
]

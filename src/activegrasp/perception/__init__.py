"""From one depth view to the object representation (METHOD section 2). numpy and SciPy only."""

from activegrasp.perception.observation import ObjectObservation, PerceptionConfig, perceive
from activegrasp.perception.table import fit_table_plane
from activegrasp.perception.voxel import GRID_SIZE, voxelize

__all__ = ["GRID_SIZE", "ObjectObservation", "PerceptionConfig", "fit_table_plane", "perceive", "voxelize"]

"""The on-disk grasp store (HDF5): schema, versioned, append-only, crash-safe, resumable."""

from activegrasp.data.store import FORMAT_NAME, FORMAT_VERSION, GraspStore, dataset_info

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "GraspStore", "dataset_info"]

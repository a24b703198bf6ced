"""Grasp datasets -> arrays for training (one or several HDF5 files of ``activegrasp collect``)."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from activegrasp.data.store import open_for_reading, read_table
from activegrasp.errors import DatasetError
from activegrasp.training.grids import SceneGrids

GRID_COLUMNS = ("voxel", "full_voxel")


@dataclass
class GraspData:
    """Scenes (S) and grasps (N) of all given datasets, concatenated."""

    voxels: np.ndarray | SceneGrids  # (S, 32, 32, 32) uint8 partial view (read on demand: ``lazy_grids``)
    full_voxels: np.ndarray | SceneGrids  # (S, 32, 32, 32) uint8 full object
    sizes: np.ndarray  # (S, 3) [m]
    scene_object: np.ndarray  # (S,) object names
    configs: np.ndarray  # (N, 14)
    labels: np.ndarray  # (N,) 0/1
    feasible: np.ndarray  # (N,) bool
    grasp_scene: np.ndarray  # (N,) index into the scenes
    grasp_type: np.ndarray  # (N,) "side" / "overhead"
    sources: list[dict]

    @property
    def grasp_object(self) -> np.ndarray:
        return self.scene_object[self.grasp_scene]

    def objects(self) -> list[str]:
        return sorted(set(self.scene_object.tolist()))


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _without_lost(scenes: dict, grasps: dict) -> tuple[dict, dict, np.ndarray]:
    """The rows that hold data: a scene or trial lost with its worker process (fault ``worker_died``)
    has nothing to learn from (unstable and over-budget trials stay: the hand failed there). Also the
    file's row numbers of the scenes kept."""
    keep_s = scenes["fault"] == ""
    keep_g = (grasps["fault"] != "worker_died") & keep_s[grasps["scene_row"].astype(np.int64)]
    kept_rows = np.flatnonzero(keep_s)
    if keep_s.all() and keep_g.all():
        return scenes, grasps, kept_rows
    new_index = np.cumsum(keep_s) - 1
    scenes = {k: v[keep_s] for k, v in scenes.items()}
    grasps = {k: v[keep_g] for k, v in grasps.items()}
    grasps["scene_row"] = new_index[grasps["scene_row"]]
    return scenes, grasps, kept_rows


def load_grasp_data(paths: list[str | Path], require_both_labels: bool = True, lazy_grids: bool = False) -> GraspData:
    """Every given dataset's scenes and grasps; with ``lazy_grids`` the voxel grids stay in their files and are
    read when used (:class:`SceneGrids`: data larger than memory), else they are loaded (the same values)."""
    if not paths:
        raise DatasetError("no dataset given (--data FILE)")
    parts, kept = [], []
    offset = 0
    for p in map(Path, paths):
        with open_for_reading(p) as f:
            s, g, rows = _without_lost(read_table(f, "scenes", GRID_COLUMNS if lazy_grids else ()), read_table(f, "grasps"))
        if len(g["label"]) == 0:
            raise DatasetError(f"{p} holds no grasps")
        parts.append((p, s, g, offset))
        kept.append((p, rows))
        offset += len(s["object"])
    cat = np.concatenate

    def grids(column: str):
        return SceneGrids(kept, column) if lazy_grids else cat([s[column] for _, s, _, _ in parts])

    data = GraspData(
        voxels=grids("voxel"),
        full_voxels=grids("full_voxel"),
        sizes=cat([s["size"] for _, s, _, _ in parts]).astype(np.float32),
        scene_object=cat([s["object"] for _, s, _, _ in parts]),
        configs=cat([g["config"] for _, _, g, _ in parts]).astype(np.float32),
        labels=cat([g["label"] for _, _, g, _ in parts]).astype(np.int64),
        feasible=cat([g["feasible"] for _, _, g, _ in parts]).astype(bool),
        grasp_scene=cat([g["scene_row"] + off for _, _, g, off in parts]).astype(np.int64),
        grasp_type=cat([g["grasp_type"] for _, _, g, _ in parts]),
        sources=[{"path": str(p.resolve()), "sha256": file_sha256(p), "n_scenes": int(len(s["object"])),
                  "n_grasps": int(len(g["label"]))} for p, s, g, _ in parts],
    )
    if require_both_labels:
        n_pos = int(data.labels.sum())
        if n_pos == 0:
            raise DatasetError("the data hold no successful grasp; a success classifier needs both labels")
        if n_pos == len(data.labels):
            raise DatasetError("the data hold no failed grasp; a success classifier needs both labels")
    return data

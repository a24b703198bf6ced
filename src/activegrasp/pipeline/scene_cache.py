"""Observations stored on disk, so that scenes seen again are not ray-cast and perceived again.

An experiment evaluates some 80 models and planners on the same test scenes, and its bandit
ablations query the same scenes as the active run of their seed. Capture and perception are half of a
scene's cost (about 0.3 s of 0.6 s on one core), and both are a pure function of the world, the
scene's seed and the code; so the first run of a scene stores its :class:`ObjectObservation` and
every later run loads it (the scene is still settled again, 7 ms, since the trial starts from it).
A loaded observation is bit for bit the computed one.

The key of a scene is a digest of the scene setup, the object's definition (its mesh data included),
the scene's seed and the source of every module that makes an observation (so an edit of the
simulator or perception never reads an old entry), with the numpy, scipy and MuJoCo versions.
Entries are written atomically (a temporary file renamed), so concurrent workers and a killed run
leave whole entries or none.
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

import numpy as np

from activegrasp.errors import InputError
from activegrasp.perception.observation import ObjectObservation

FIELDS = ("world_T_object", "size", "voxel", "points_object", "table_normal", "table_offset", "voxel_edge")
"""The stored fields of an observation; besides them: ``world_T_camera`` and the two timings."""
_SOURCES = ("sim", "perception", "geometry", "pipeline/scene.py", "pipeline/jobs.py", "rng.py", "types.py", "hand_spec.py")
"""The package's files (folders: every ``.py`` in them) whose code decides an observation."""


@functools.lru_cache(maxsize=1)
def code_digest() -> str:
    """sha256 of the observation-making source files and the numerical libraries' versions."""
    import mujoco
    import scipy

    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256(f"numpy {np.__version__} scipy {scipy.__version__} mujoco {mujoco.__version__}".encode())
    for rel in _SOURCES:
        p = root / rel
        for f in sorted(p.rglob("*.py")) if p.is_dir() else [p]:
            h.update(str(f.relative_to(root)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def object_digest(spec) -> str:
    """sha256 of an object's definition: its fields and the vertices of its meshes."""
    h = hashlib.sha256(repr(spec).encode())
    for part in spec.parts:
        for a in (part.vertices, part.faces):
            if a is not None:
                h.update(np.ascontiguousarray(a).tobytes())
    if spec.surface is not None:
        h.update(np.ascontiguousarray(spec.surface.vertices).tobytes())
        h.update(np.ascontiguousarray(spec.surface.faces).tobytes())
    return h.hexdigest()


class ObservationCache:
    """A folder of stored observations (``<key>.npz``), for one scene setup."""

    def __init__(self, folder: str | Path, setup) -> None:
        self.folder = Path(folder)
        if self.folder.exists() and not self.folder.is_dir():
            raise InputError(f"observation cache {self.folder} is a file, not a folder")
        self.folder.mkdir(parents=True, exist_ok=True)
        self._base = hashlib.sha256(f"{code_digest()} {setup!r}".encode()).hexdigest()
        self._objects: dict[str, str] = {}

    def key(self, spec, seed: int) -> str:
        if spec.name not in self._objects:
            self._objects[spec.name] = object_digest(spec)
        return hashlib.sha256(f"{self._base} {self._objects[spec.name]} {seed}".encode()).hexdigest()[:40]

    def load(self, key: str) -> tuple[ObjectObservation, np.ndarray, float] | None:
        """(observation, world_T_camera, perception time) of a stored scene, or None (not stored, or an
        entry that does not read: it is computed and stored again)."""
        path = self.folder / f"{key}.npz"
        try:
            with np.load(path, allow_pickle=False) as z:
                obs = ObjectObservation(**{k: (float(z[k]) if z[k].ndim == 0 else z[k]) for k in FIELDS})
                return obs, z["world_T_camera"], float(z["perception_time"])
        except (OSError, ValueError, KeyError):  # also a damaged file: compute it again
            return None

    def save(self, key: str, obs: ObjectObservation, world_T_camera: np.ndarray, perception_time: float) -> None:
        path = self.folder / f"{key}.npz"
        tmp = path.with_name(f".{key}.{os.getpid()}.tmp.npz")
        np.savez(tmp, world_T_camera=world_T_camera, perception_time=perception_time, **{k: getattr(obs, k) for k in FIELDS})
        os.replace(tmp, path)

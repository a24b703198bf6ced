"""Scene jobs: which object, which scene of it, its seed (no simulator needed to make or ship one)."""

from __future__ import annotations

import zlib
from dataclasses import dataclass

from activegrasp.rng import SceneStreams, child_seed


@dataclass(frozen=True)
class SceneJob:
    """Scene ``scene_in_object`` of ``object_name``; ``index`` is its place in the job list."""

    index: int
    object_name: str
    scene_in_object: int
    seed: int

    @property
    def streams(self) -> SceneStreams:
        return SceneStreams.from_seed(self.seed)


def scene_jobs(objects: tuple[str, ...] | list[str], scenes_per_object: int, seed: int) -> list[SceneJob]:
    """Jobs for ``scenes_per_object`` scenes of each object, object by object."""
    jobs: list[SceneJob] = []
    for name in objects:
        key = zlib.crc32(name.encode())
        for j in range(scenes_per_object):
            jobs.append(SceneJob(len(jobs), name, j, child_seed(seed, key, j)))
    return jobs

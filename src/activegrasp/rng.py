"""The one gateway for randomness: every random draw in the package starts here."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

Seed = int | np.random.Generator | None


def make_rng(seed: Seed) -> np.random.Generator:
    """Turn a seed (int, Generator or None) into a ``numpy.random.Generator``, once."""
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.default_rng(seed)


def child_seed(seed: int, *keys: int) -> int:
    """A 63-bit integer seed derived deterministically from ``seed`` and integer ``keys``.

    Used so that scene ``i`` of a collection gets the same seed whatever the worker count,
    the order of execution or a resume.
    """
    ss = np.random.SeedSequence([int(seed), *[int(k) for k in keys]])
    return int(ss.generate_state(2, dtype=np.uint32).astype(np.uint64) @ np.array([1, 2**32], dtype=np.uint64)) & (2**63 - 1)


@dataclass(frozen=True)
class SceneStreams:
    """The named random streams of one scene, all derived from its seed (a 63-bit integer each).

    ``placement`` places and settles the object, ``camera`` draws the depth noise, ``perception``
    seeds RANSAC, ``planner`` the planner's draws, ``surface`` the sampling of the true surface for
    the full-object grid. Each consumer gets its own stream, so adding draws to one never moves
    another.
    """

    placement: int
    camera: int
    perception: int
    planner: int
    surface: int

    @classmethod
    def from_seed(cls, seed: int) -> SceneStreams:
        # the field order is the order of the draws: it is part of the data format, never reorder it
        return cls(*(int(s) for s in np.random.SeedSequence(int(seed)).generate_state(len(fields(cls)))))

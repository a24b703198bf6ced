"""Scenes' voxel grids read from their HDF5 files on demand, so that data far larger than memory trains: a
scene's two 32^3 grids are 64 KiB (256 KiB as float32), the grasps that go with it under 2 KiB.

:class:`SceneGrids` stands where an (S, 32, 32, 32) uint8 array stood: ``len``, ``shape``, indexing by an
integer, a slice or an index array (any order, repeats allowed; the result is an in-memory array) and
iteration, one scene at a time. Each file is opened once and kept open until :meth:`close` (its rows are
stored one compressed chunk per scene, so a random batch reads only its own scenes).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import h5py
import numpy as np

from activegrasp.data.store import DAMAGE, open_for_reading
from activegrasp.errors import DatasetError

READ_BLOCK = 256
"""scenes read together when iterating one at a time"""


class SceneGrids:
    """The ``column`` grids (``voxel``: the partial view, ``full_voxel``: the whole object) of the given scene rows
    of several files, concatenated in that order."""

    def __init__(self, sources: list[tuple[Path, np.ndarray]], column: str) -> None:
        self.column = column
        self._paths = [Path(p) for p, _ in sources]
        self._rows = [np.asarray(r, dtype=np.int64) for _, r in sources]
        self._start = np.concatenate([[0], np.cumsum([len(r) for r in self._rows])]).astype(np.int64)
        self._files: dict[int, h5py.File] = {}
        self.shape = (int(self._start[-1]), 32, 32, 32)
        self.dtype = np.dtype(np.uint8)

    def __len__(self) -> int:
        return self.shape[0]

    @property
    def nbytes(self) -> int:
        """What the grids would take in memory, all loaded."""
        return int(np.prod(self.shape))

    def _dataset(self, k: int) -> h5py.Dataset:
        if k not in self._files:
            self._files[k] = open_for_reading(self._paths[k])
        return self._files[k]["scenes"][self.column]

    def __getitem__(self, index) -> np.ndarray:
        if isinstance(index, (int, np.integer)):
            return self[np.array([index])][0]
        idx = np.arange(len(self))[index] if isinstance(index, slice) else np.asarray(index, dtype=np.int64).reshape(-1)
        if idx.size and (idx.min() < -len(self) or idx.max() >= len(self)):
            raise IndexError(f"scene index out of range 0..{len(self) - 1}")
        idx = np.where(idx < 0, idx + len(self), idx)
        out = np.empty((len(idx), *self.shape[1:]), dtype=np.uint8)
        which = np.searchsorted(self._start, idx, side="right") - 1
        for k in np.unique(which):
            sel = np.flatnonzero(which == k)
            rows = self._rows[k][idx[sel] - self._start[k]]
            uniq, inverse = np.unique(rows, return_inverse=True)  # h5py reads increasing rows only
            try:
                block = self._dataset(int(k))[uniq]
            except DAMAGE as exc:
                raise DatasetError(f"{self._paths[k]} is damaged: reading its {self.column} grids failed "
                                   f"({type(exc).__name__})") from None
            out[sel] = block[inverse]
        return out

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        a = self[:]
        return a if dtype is None else a.astype(dtype)

    def __iter__(self) -> Iterator[np.ndarray]:
        for start in range(0, len(self), READ_BLOCK):
            yield from self[start:start + READ_BLOCK]

    def close(self) -> None:
        for f in self._files.values():
            f.close()
        self._files.clear()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: h5py may be gone already
            pass

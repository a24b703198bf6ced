"""Scene grids read from their files on demand (:class:`SceneGrids`): the same values as the loaded arrays, in any
order, so that training on data larger than memory is training on the same data."""

import numpy as np
import pytest

from activegrasp.errors import DatasetError
from activegrasp.training.data import load_grasp_data


def test_lazy_grids_read_the_same_values_as_loaded_ones(tiny_dataset, tmp_path):
    import shutil

    second = tmp_path / "second.h5"
    shutil.copy(tiny_dataset, second)
    eager = load_grasp_data([tiny_dataset, second])
    lazy = load_grasp_data([tiny_dataset, second], lazy_grids=True)
    try:
        for a, b in ((eager.voxels, lazy.voxels), (eager.full_voxels, lazy.full_voxels)):
            assert b.shape == a.shape and len(b) == len(a) and b.nbytes == a.nbytes
            assert np.array_equal(np.asarray(b), a)
            idx = np.array([len(a) - 1, 0, 3, 3, len(a) // 2 + 1, -1])  # both files, out of order, repeated, negative
            assert np.array_equal(b[idx], a[idx])
            assert np.array_equal(b[2:len(a) - 1:3], a[2:len(a) - 1:3])
            assert np.array_equal(b[5], a[5])
            assert np.array_equal(np.stack(list(b)), a)
        assert a.any()  # real grids, not zeros
        for k in ("sizes", "configs", "labels", "grasp_scene"):
            assert np.array_equal(getattr(eager, k), getattr(lazy, k))
        with pytest.raises(IndexError):
            lazy.voxels[[len(eager.voxels)]]
    finally:
        lazy.voxels.close()
        lazy.full_voxels.close()


def test_a_grid_file_damaged_after_loading_is_a_dataset_error(tiny_dataset, tmp_path):
    import shutil

    import h5py

    copy = tmp_path / "copy.h5"
    shutil.copy(tiny_dataset, copy)
    lazy = load_grasp_data([copy], lazy_grids=True)
    with h5py.File(copy, "r+") as f:  # the grids' column removed behind the reader's back
        del f["scenes"]["voxel"]
    with pytest.raises(DatasetError, match="copy.h5"):
        lazy.voxels[[0, 1]]
    lazy.full_voxels.close()

"""Perception on synthetic clouds: table plane, object frame rule, voxel index rule, and bad clouds."""

import numpy as np
import pytest

from activegrasp.errors import PerceptionError
from activegrasp.perception import GRID_SIZE, fit_table_plane, perceive, voxelize
from activegrasp.perception.voxel import voxel_edge


def _scene_cloud(rng, box=(0.10, 0.04, 0.15), yaw=0.3, centre=(0.05, -0.02), table_z=0.6, n_table=6000):
    t = rng.uniform(-0.4, 0.4, size=(n_table, 2))
    table = np.column_stack([t, np.full(n_table, table_z)])
    # box surface: top + two visible sides, sampled densely
    sx, sy, sz = box
    pts = []
    u = rng.uniform(-0.5, 0.5, size=(3000, 2))
    pts.append(np.column_stack([u[:, 0] * sx, u[:, 1] * sy, np.full(3000, sz)]))
    v = rng.uniform(0, 1, size=(3000,))
    pts.append(np.column_stack([np.full(3000, -sx / 2), u[:, 1] * sy, v * sz]))
    pts.append(np.column_stack([u[:, 0] * sx, np.full(3000, -sy / 2), v * sz]))
    p = np.concatenate(pts)
    c, s = np.cos(yaw), np.sin(yaw)
    p = p @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + (*centre, table_z)
    return np.concatenate([table, p])


def test_table_plane_is_found():
    cloud = _scene_cloud(np.random.default_rng(0))
    n, off, inl = fit_table_plane(cloud, seed=0)
    assert n == pytest.approx([0, 0, 1], abs=1e-3) and off == pytest.approx(0.6, abs=1e-3)
    assert inl.sum() >= 6000


def test_object_frame_size_and_grid():
    cloud = _scene_cloud(np.random.default_rng(1), yaw=0.3)
    obs = perceive(cloud)
    R = obs.world_T_object[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 2], [0, 0, 1], atol=1e-3)
    assert R[0, 0] >= 0  # sign rule: x along +x of the cloud frame
    np.testing.assert_allclose(abs(R[:, 0] @ [np.cos(0.3), np.sin(0.3), 0]), 1.0, atol=0.01)  # first axis = long side (PCA of the visible points)
    np.testing.assert_allclose(obs.size, [0.10, 0.04, 0.15], atol=2e-3)
    np.testing.assert_allclose(obs.world_T_object[:3, 3], [0.05, -0.02, 0.675], atol=2e-3)
    assert obs.voxel.shape == (GRID_SIZE,) * 3 and obs.voxel.any()
    occ = np.argwhere(obs.voxel)
    assert occ.min() >= 3 and occ.max() <= 28  # inside the central 26^3 block


def test_frame_rule_is_deterministic_under_half_turns():
    a = perceive(_scene_cloud(np.random.default_rng(2), yaw=0.3))
    b = perceive(_scene_cloud(np.random.default_rng(2), yaw=0.3 + np.pi))
    np.testing.assert_allclose(a.world_T_object[:3, :3], b.world_T_object[:3, :3], atol=5e-3)


def test_voxel_index_rule():
    ext = np.array([0.26, 0.1, 0.05])
    s = voxel_edge(ext)
    assert s == pytest.approx(0.01)
    pts = np.array([[0.0, 0.0, 0.0], [-0.13, 0.0, 0.0], [0.13, 0.0, 0.0], [0.15, 0.0, 0.0]])
    g = voxelize(pts, s)
    assert g[16, 16, 16] and g[3, 16, 16] and g[28, 16, 16]
    assert g.sum() == 3  # the point outside the block is dropped
    assert voxelize(pts, s, full_grid=True)[31, 16, 16]  # ... but kept by the full-object grid margin


@pytest.mark.parametrize(
    "cloud, message",
    [
        (np.full((100, 3), np.nan), "NaN"),
        (np.zeros((10, 2)), "shape"),
        (np.random.default_rng(0).uniform(-1, 1, size=(3000, 3)), "table"),
        (np.column_stack([np.random.default_rng(0).uniform(-0.4, 0.4, size=(3000, 2)), np.full(3000, 0.6)]), "no object"),
    ],
)
def test_bad_clouds_are_refused(cloud, message):
    with pytest.raises(PerceptionError, match=message):
        perceive(cloud)


def test_vertical_dominant_plane_is_refused():
    rng = np.random.default_rng(0)
    wall = np.column_stack([np.zeros(4000), rng.uniform(-0.4, 0.4, size=(4000, 2))])
    with pytest.raises(PerceptionError, match="horizontal"):
        perceive(wall)


def test_object_too_large_for_the_hand_is_refused():
    cloud = _scene_cloud(np.random.default_rng(3), box=(0.6, 0.2, 0.1), n_table=20000)
    with pytest.raises(PerceptionError, match="fits the hand"):
        perceive(cloud)

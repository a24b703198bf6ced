"""Every registered object: sane sizes and masses, settles stably, is seen, and perceived to within 1 cm."""

import numpy as np
import pytest

from activegrasp.perception.observation import full_object_grid, perceive
from activegrasp.sim.camera import CameraConfig, DepthCamera
from activegrasp.sim.catalogue import ObjectRegistry
from activegrasp.sim.objects import (
    builtin_novel_objects,
    builtin_test_objects,
    builtin_train_objects,
)
from activegrasp.sim.scene import SimWorld

FAMILIES = {"box", "can", "bottle", "jar", "sphere", "ellipsoid", "bowl", "mug", "convex"}
# YCB extents (OBB of the google_16k scans, SOURCES.md) and masses of the paper's test objects
YCB_TEST = {
    "pringles_can": ((0.0754, 0.0754, 0.2444), 0.205),
    "sugar_box": ((0.0921, 0.0452, 0.1762), 0.514),
    "soft_scrub": ((0.0983, 0.0677, 0.2506), 1.131),
    "mustard_bottle": ((0.0958, 0.0577, 0.1914), 0.603),
    "pitcher": ((0.1491, 0.1448, 0.2424), 0.178),
    "lego": ((0.0640, 0.0322, 0.0239), 0.0372),
    "soccer_ball": ((0.1264, 0.1264, 0.1256), 0.123),
    "mug": ((0.1170, 0.0931, 0.0813), 0.118),
}


EXTRA_FAMILIES = {"plate", "disc", "block", "tray", "bar", "pan", "tshape", "channel", "compound"}


def test_training_set_is_large_varied_and_deterministic():
    objs = builtin_train_objects()
    assert len(objs) >= 200
    assert {o.category for o in objs} == FAMILIES | EXTRA_FAMILIES
    assert len({o.name for o in objs}) == len(objs) and all(o.set == "train" for o in objs)
    first = objs[:44]  # the first 44 keep their definitions (and the bounds they were drawn in)
    assert {o.category for o in first} == FAMILIES
    for o in first:
        assert 0.04 - 1e-6 <= o.extents.max() <= 0.25 + 1e-6 and o.extents.min() >= 0.02, o.name
        assert 0.05 <= o.mass <= 1.0 and 0.5 <= o.friction <= 1.0
    assert first[0].name == "box_00" and first[0].extents == pytest.approx([0.0734, 0.0734, 0.0734], abs=5e-4)
    for o in objs:  # 2-30 cm, 0.03-1.5 kg, friction 0.3-1.0
        assert 0.012 <= o.extents.min() and o.extents.max() <= 0.30, o.name
        assert 0.03 <= o.mass <= 1.5 and 0.3 <= o.friction <= 1.0, o.name
    again = builtin_train_objects()
    assert [tuple(o.extents) for o in objs] == [tuple(o.extents) for o in again]
    assert [o.mass for o in objs] == [o.mass for o in again]


def test_training_catalogue_covers_low_flat_and_large_objects():
    """The world the models learn from: at least 10 % of the catalogue under 40 mm tall, some of the
    Lego's 15-25 mm, thin plates and bars, sizes across 2-30 cm."""
    objs = builtin_train_objects()
    h = np.array([o.extents[2] for o in objs])
    assert (h < 0.04).mean() >= 0.10
    assert ((h >= 0.015) & (h <= 0.025)).sum() >= 10
    longest = np.array([o.extents.max() for o in objs])
    assert longest.min() < 0.05 and longest.max() > 0.24
    thin = [o for o in objs if o.category in ("plate", "bar") and o.extents[2] < 0.036]
    assert len(thin) >= 15


def test_no_test_object_is_in_training():
    """No object of any test set (the paper's 8, the novel set) is in training, by name or as a copy
    (same family, every extent within 3 mm)."""
    train = builtin_train_objects()
    tests = builtin_test_objects() + builtin_novel_objects()
    assert not {o.name for o in train} & {o.name for o in tests}
    for o in tests:
        twins = [t.name for t in train if t.category == o.category and np.abs(np.sort(o.extents) - np.sort(t.extents)).max() < 0.003]
        assert not twins, (o.name, twins)


def test_test_set_has_the_papers_objects_with_real_dimensions():
    objs = {o.name: o for o in builtin_test_objects()}
    assert set(objs) == set(YCB_TEST)
    for name, (ext, mass) in YCB_TEST.items():
        o = objs[name]
        assert o.mass == pytest.approx(mass)
        assert sorted(o.extents) == pytest.approx(sorted(ext), abs=0.006), name


NEW_KINDS = {"capsule", "prism", "frustum", "lblock", "dumbbell", "plunger"}
"""The novel set's families that training lacks (its plates and bars have training kin since issue 17)."""


def test_novel_set_is_large_not_in_training_and_has_the_kinds_training_lacks():
    novel, train = builtin_novel_objects(), builtin_train_objects()
    assert len(novel) >= 40 and len({o.name for o in novel}) == len(novel)
    assert all(o.set == "novel" and o.name.startswith("novel_") for o in novel)
    assert not {o.name for o in novel} & {o.name for o in train + builtin_test_objects()}
    kinds = {o.category for o in novel}
    train_kinds = {o.category for o in train}
    assert kinds >= FAMILIES and kinds - train_kinds == NEW_KINDS  # other instances of every family, and new families
    for o in novel:  # no novel object is a copy of a training object: same family, extents within 3 mm
        twins = [t.name for t in train if t.category == o.category and np.abs(np.sort(o.extents) - np.sort(t.extents)).max() < 0.003]
        assert not twins, (o.name, twins)
        assert 0.015 <= o.extents.min() and o.extents.max() <= 0.25, o.name
        assert 0.03 <= o.mass <= 1.0 and 0.3 <= o.friction <= 1.0, o.name
    heights = np.array([o.extents[2] for o in novel])
    assert (heights < 0.04).sum() >= 4 and heights.min() < 0.025  # low objects
    assert [tuple(o.extents) for o in novel] == [tuple(o.extents) for o in builtin_novel_objects()]
    reg = ObjectRegistry.default()
    assert [o.name for o in reg.select("novel")] == [o.name for o in novel]


def _visible_extents(world, img, obs):
    """Extents, in the perceived frame, of what the camera can see of the object (noise-free), above the
    height where perception cannot tell object from table (PerceptionConfig.min_height)."""
    from activegrasp.geometry.transforms import invert_transform, transform_points

    clean = DepthCamera(CameraConfig(noise_std=0.0, noise_quadratic=0.0)).capture(world, 0)
    on_obj = world.object_geom_mask[clean.geom_ids]
    p = transform_points(invert_transform(obs.world_T_object), clean.points[on_obj])
    p = p[p[:, 2] > -obs.size[2] / 2 + 0.008]
    lo, hi = p.min(0), p.max(0)
    lo[2] = -obs.size[2] / 2  # the object stands on the table
    return hi - lo


def check_object(obj, seed=3):
    world = SimWorld(obj)
    scene = world.settle(seed)
    assert scene.settled, f"{obj.name} did not come to rest"
    T = scene.world_T_object
    assert abs(T[2, 3] - 0.6) < 0.25 and np.linalg.norm(T[:2, 3]) < 0.3, f"{obj.name} left the table"
    img = DepthCamera().capture(world, seed)
    obs = perceive(img.points, img.world_T_camera[:3, 3])
    assert obs.voxel.any() and obs.voxel.sum() > 20
    vis = _visible_extents(world, img, obs)
    err = obs.size - vis
    surf = obj.sample_surface(obs.voxel_edge / 3)
    full = full_object_grid(surf @ T[:3, :3].T + T[:3, 3], obs)
    assert full.sum() >= obs.voxel.sum() * 0.8
    # the full grid spans the true extents, measured in voxels
    from activegrasp.geometry.transforms import invert_transform, transform_points

    true_local = transform_points(invert_transform(obs.world_T_object), surf @ T[:3, :3].T + T[:3, 3])
    true_ext = true_local.max(0) - true_local.min(0)
    occ = np.argwhere(full)
    span = (occ.max(0) - occ.min(0) + 1) * obs.voxel_edge
    inside = np.all(np.abs(true_local) < 16 * obs.voxel_edge, axis=1).all()
    if inside:
        np.testing.assert_allclose(span, true_ext, atol=2.01 * obs.voxel_edge)
    return err, obs.size - true_ext


def _default_run_objects():
    """The first 44 training objects, the test and novel sets, and a seeded fifth of the catalogue's
    extension (every one of them under ``make test-all``)."""
    train = builtin_train_objects()
    rng = np.random.default_rng(17)
    extra = [train[44 + int(i)] for i in sorted(rng.choice(len(train) - 44, size=(len(train) - 44) // 5, replace=False))]
    picked = {o.name for o in extra}
    slow = [pytest.param(o, marks=pytest.mark.slow) for o in train[44:] if o.name not in picked]
    return train[:44] + extra + builtin_test_objects() + builtin_novel_objects() + slow


@pytest.mark.parametrize("obj", _default_run_objects(), ids=lambda o: getattr(o, "name", None))
def test_builtin_object_settles_and_is_perceived(obj):
    err_visible, _ = check_object(obj)
    assert np.all(np.abs(err_visible) < 0.01), f"{obj.name}: size error vs visible extents {err_visible}"

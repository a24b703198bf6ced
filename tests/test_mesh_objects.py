"""Objects from mesh folders: YCB layout, plain folders, CoACD with its cache, and bad input."""

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from activegrasp.errors import MeshError
from activegrasp.sim.mesh_objects import load_objects_dir
from test_objects import check_object


def _l_shape() -> trimesh.Trimesh:
    a = trimesh.creation.box(extents=(0.08, 0.03, 0.03))
    a.apply_translation((0, 0, 0.015))
    b = trimesh.creation.box(extents=(0.03, 0.03, 0.07))
    b.apply_translation((0.025, 0, 0.035 + 0.015))
    return trimesh.boolean.union([a, b], engine="manifold") if trimesh.boolean.engines_available else trimesh.util.concatenate([a, b])


@pytest.fixture
def plain_dir(tmp_path):
    d = tmp_path / "meshes"
    d.mkdir()
    box = trimesh.creation.box(extents=(0.05, 0.04, 0.10))
    box.export(d / "tall_box.obj")
    sub = d / "bracket"
    sub.mkdir()
    trimesh.creation.cylinder(radius=0.03, height=0.11, sections=24).export(sub / "model.stl")  # like no test object (resemblance)
    (sub / "model.urdf").write_text('<robot><link name="l"><inertial><mass value="0.321"/></inertial></link></robot>')
    return d


def test_plain_folder_loads_with_coacd_and_caches(plain_dir, tmp_path):
    cache = tmp_path / "cache"
    objs = {o.name: o for o in load_objects_dir(plain_dir, cache_dir=cache)}
    assert set(objs) == {"tall_box", "bracket"}
    assert objs["bracket"].mass == pytest.approx(0.321)  # from the URDF
    assert objs["tall_box"].mass == pytest.approx(400 * 0.05 * 0.04 * 0.10, rel=1e-3)  # density
    np.testing.assert_allclose(sorted(objs["tall_box"].extents), [0.04, 0.05, 0.10], atol=1e-6)
    cached = list((cache / "coacd").glob("*.npz"))
    assert len(cached) == 2
    mtimes = [p.stat().st_mtime_ns for p in cached]
    again = {o.name: o for o in load_objects_dir(plain_dir, cache_dir=cache)}
    assert [p.stat().st_mtime_ns for p in cached] == mtimes  # served from the cache
    assert len(again["tall_box"].parts) == len(objs["tall_box"].parts)
    for o in objs.values():
        check_object(o)


def test_manifest_overrides_mass_and_mesh(plain_dir, tmp_path):
    (plain_dir / "objects.json").write_text(json.dumps({"objects": {"tall_box": {"mass_kg": 0.5, "friction": 0.9}}}))
    objs = {o.name: o for o in load_objects_dir(plain_dir, cache_dir=tmp_path / "c")}
    assert objs["tall_box"].mass == 0.5 and objs["tall_box"].friction == 0.9


def test_non_convex_mesh_is_decomposed(tmp_path):
    d = tmp_path / "l"
    d.mkdir()
    _l_shape().export(d / "bracket.obj")
    (o,) = load_objects_dir(d, cache_dir=tmp_path / "c")
    assert len(o.parts) >= 2
    check_object(o)


def test_unstable_mesh_is_turned_onto_a_stable_face(tmp_path):
    d = tmp_path / "u"
    d.mkdir()
    m = trimesh.creation.box(extents=(0.02, 0.08, 0.12))
    m.apply_transform(trimesh.transformations.rotation_matrix(np.deg2rad(35), (1, 0, 0)))
    m.export(d / "leaning.obj")
    (o,) = load_objects_dir(d, cache_dir=tmp_path / "c")
    assert o.extents[2] == pytest.approx(0.02, abs=1e-3)  # lying on its largest face, the most stable pose
    check_object(o)


def test_empty_folder_is_refused(tmp_path):
    with pytest.raises(MeshError, match="no meshes"):
        load_objects_dir(tmp_path)


def test_missing_folder_is_refused(tmp_path):
    with pytest.raises(MeshError, match="not a folder"):
        load_objects_dir(tmp_path / "nope")


def test_unreadable_mesh_is_refused(tmp_path):
    (tmp_path / "broken.obj").write_bytes(b"\x00\x01garbage\xff" * 10)
    with pytest.raises(MeshError, match="broken.obj"):
        load_objects_dir(tmp_path)


def test_millimetre_mesh_is_refused(tmp_path):
    trimesh.creation.box(extents=(50, 40, 100)).export(tmp_path / "mm.stl")
    with pytest.raises(MeshError, match="metres"):
        load_objects_dir(tmp_path)


def test_every_ycb_object_loads_settles_and_is_seen(ycb_objects):
    names = {o.name for o in ycb_objects}
    assert {"001_chips_can", "025_mug", "004_sugar_box", "053_mini_soccer_ball"} <= names
    assert len(ycb_objects) == 34
    chips = next(o for o in ycb_objects if o.name == "001_chips_can")
    assert Path(chips.source).name == "convex_hull.obj" and len(chips.parts) == 16 and chips.mass == pytest.approx(0.205)
    mug = next(o for o in ycb_objects if o.name == "025_mug")
    assert Path(mug.source).name == "nontextured.obj" and mug.mass == pytest.approx(0.118)
    errors = {}
    for o in ycb_objects:
        err_vis, _ = check_object(o)
        errors[o.name] = err_vis
    bad = {k: np.round(v * 100, 1) for k, v in errors.items() if np.any(np.abs(v) >= 0.01)}
    assert not bad, f"size error vs visible extents >= 1 cm [cm]: {bad}"


def test_a_mesh_folder_is_the_experiments_training_set(plain_dir, tmp_path):
    """--train-objects-dir: the folder's objects replace the built-in catalogue in the heuristic sets and
    the active queries (their simulations load the folder); a scan named like a test object, or the test
    folder itself, is refused."""
    from activegrasp.errors import InputError, ParameterError
    from activegrasp.experiment.config import ExperimentConfig
    from activegrasp.experiment.runner import _Experiment
    from activegrasp.runtime import Runtime

    rt = Runtime(1, "local", "cpu", str(tmp_path / "cache"), True)
    exp = _Experiment(ExperimentConfig(scale="tiny", train_objects_dir=str(plain_dir)), tmp_path / "exp", rt)
    assert exp.train_objects == ("bracket", "tall_box") and exp.set_objects(0) == ("bracket", "tall_box")
    acfg = exp.active_config(0)
    assert acfg.objects == ("bracket", "tall_box") and acfg.objects_dir == str(plain_dir)
    from activegrasp.pipeline.scene import SceneJob, SceneRunner

    runner = SceneRunner(acfg.setup, str(tmp_path / "cache"))
    assert runner.observe(SceneJob(0, "tall_box", 0, 1)).obs.voxel.any()  # the oracle's world has the scans
    trimesh.creation.box(extents=(0.05, 0.05, 0.05)).export(plain_dir / "mug.obj")
    with pytest.raises(InputError, match="mug"):
        _Experiment(ExperimentConfig(scale="tiny", train_objects_dir=str(plain_dir)), tmp_path / "exp2", rt)
    with pytest.raises(ParameterError, match="train_objects_dir"):
        ExperimentConfig(scale="tiny", objects_dir=str(plain_dir), train_objects_dir=str(plain_dir))


def test_shape_resemblance_is_the_box_extents_and_the_hull_fill():
    """Resemblance by shape: every sorted oriented-box extent within 10 % and the hull's fill of the box within 0.06,
    whatever the orientation; a cylinder in a box's bounding box does not resemble the box (fill 0.785 against 1)."""
    from activegrasp.sim.resemblance import resembles, shape_of_mesh

    box = shape_of_mesh("box", trimesh.creation.box(extents=(0.06, 0.09, 0.18)))
    turned = trimesh.creation.box(extents=(0.18, 0.063, 0.085))
    turned.apply_transform(trimesh.transformations.rotation_matrix(0.7, (1, 2, 3)))
    assert box.extents == pytest.approx((0.18, 0.09, 0.06), abs=1e-6) and box.fill == pytest.approx(1.0, abs=1e-6)
    assert resembles(box, shape_of_mesh("turned", turned))
    assert not resembles(box, shape_of_mesh("longer", trimesh.creation.box(extents=(0.06, 0.09, 0.21))))
    can = shape_of_mesh("can", trimesh.creation.cylinder(radius=0.045, height=0.18, sections=64))
    assert can.fill == pytest.approx(np.pi / 4, abs=0.01) and not resembles(can, shape_of_mesh(
        "box", trimesh.creation.box(extents=(0.09, 0.09, 0.18))))


def test_a_training_scan_shaped_like_a_test_object_is_left_out(plain_dir, tmp_path):
    """A scan under another name with a test object's shape (here the tiny scale's sugar box) stays out of training,
    and the heuristic sets' records say which and why."""
    from activegrasp.experiment.config import ExperimentConfig
    from activegrasp.experiment.runner import _Experiment
    from activegrasp.runtime import Runtime
    from activegrasp.sim.catalogue import ObjectRegistry

    ObjectRegistry.default(None).get("sugar_box").surface_mesh().export(plain_dir / "breakfast_box.obj")
    rt = Runtime(1, "local", "cpu", str(tmp_path / "cache"), True)
    exp = _Experiment(ExperimentConfig(scale="tiny", train_objects_dir=str(plain_dir)), tmp_path / "exp", rt)
    assert exp.left_out == {"breakfast_box": ["sugar_box"]}
    assert exp.train_objects == ("bracket", "tall_box")

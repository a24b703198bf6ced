"""Every command end to end on tiny budgets, and bad input: one line, exit 2, nothing lost."""


import numpy as np
import pytest

from conftest import YCB_DIR, last_json
from conftest import run_cli as run


def test_objects_json():
    r = last_json(run("objects", "--json"))
    sets = {o["set"] for o in r["objects"]}
    assert sets == {"train", "test", "novel"}
    for o in r["objects"]:
        assert {"name", "set", "extents_m", "mass_kg"} <= set(o)
    assert sum(o["set"] == "test" for o in r["objects"]) == 8
    novel = last_json(run("objects", "--set", "novel", "--json"))["objects"]
    assert len(novel) == sum(o["set"] == "novel" for o in r["objects"]) >= 40


@pytest.mark.skipif(not YCB_DIR.is_dir(), reason="../shared/objects/ycb is not here")
def test_objects_dir_json(tmp_path):
    r = last_json(run("objects", "--set", "dir", "--objects-dir", str(YCB_DIR), "--cache-dir", str(tmp_path), "--json"))
    assert r["n_objects"] == 34 and {o["set"] for o in r["objects"]} == {"dir"}


def test_collect_then_info(tmp_path):
    out = tmp_path / "d.h5"
    r = last_json(run("collect", "--objects", "can_02,mug", "--scenes-per-object", "1", "--grasps-per-scene", "2",
                      "--out", str(out), "--seed", "3", "--workers", "1", "--json"))
    assert r["n_scenes"] == 2 and r["n_grasps"] == 4
    info = last_json(run("info", str(out), "--json"))
    for k in ("format_version", "n_scenes", "n_grasps", "n_success", "n_infeasible", "objects"):
        assert k in info
    assert info["format_version"] == 4 and set(info["objects"]) == {"can_02", "mug"}
    human = run("info", str(out)).stdout
    assert "2 scenes, 4 grasps" in human


def test_render_writes_pictures(tmp_path):
    r = last_json(run("render", "--object", "can_01", "--scene-seed", "1", "--grasps", "1", "--out", str(tmp_path), "--json"))
    assert (tmp_path / "scene_cloud.png").stat().st_size > 1000
    assert (tmp_path / "scene_camera.png").exists()
    if r["mujoco_pictures"] == "written":
        assert (tmp_path / "grasp_0.png").stat().st_size > 1000
    else:
        assert r["mujoco_pictures"].startswith("skipped")


def _bad(args, expect):
    p = run(*args, check=False)
    assert p.returncode == 2, (p.returncode, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert expect in lines[0], lines[0]


@pytest.mark.parametrize(
    "args, expect",
    [
        (["collect", "--objects", "mug2", "--out", "x.h5"], "unknown object 'mug2'"),
        (["collect", "--scenes-per-object", "0", "--out", "x.h5"], "out of range"),
        (["collect", "--grasps-per-scene", "-3", "--out", "x.h5"], "out of range"),
        (["collect", "--workers", "0", "--out", "x.h5"], "out of range"),
        (["collect", "--planner", "magic", "--objects", "mug", "--out", "x.h5"], "--planner must be one of heuristic"),
        (["collect", "--objects", "mug", "--out", "x.txt"], ".h5"),
        (["info", "missing.h5"], "does not exist"),
        (["render", "--object", "nope", "--out", "pics"], "unknown object"),
        (["objects", "--set", "everything"], "invalid choice"),
        (["collect", "--seed", "-1", "--out", "x.h5"], "[0, 2^63)"),
        (["evaluate", "--planner", "heuristic", "--prior-weight", "nan"], "not a finite number"),
        (["train", "--data", "x.h5", "--out", "m.pt", "--lr", "inf"], "not a finite number"),
        (["active", "--model", "m.pt", "--data", "x.h5", "--out", "run", "--rounds", "0"], "out of range"),
        (["active", "--model", "m.pt", "--data", "x.h5", "--out", "run", "--strategy", "best"], "invalid choice"),
        (["entropy", "--data", "missing.h5"], "does not exist"),
    ],
)
def test_bad_input_one_line_exit_2(args, expect, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _bad(args, expect)


def test_bad_mesh_folders(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    _bad(["objects", "--objects-dir", str(empty)], "no meshes")
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "cup.obj").write_bytes(b"\xff\xfe garbage")
    _bad(["objects", "--objects-dir", str(broken)], "cup.obj")


def test_existing_file_of_another_format_is_not_touched(tmp_path):
    f = tmp_path / "mine.h5"
    f.write_bytes(b"precious bytes")
    _bad(["collect", "--objects", "mug", "--out", str(f)], "not an HDF5 file")
    assert f.read_bytes() == b"precious bytes"


def test_entropy_of_a_dataset_and_against_a_reference(tiny_dataset):
    r = last_json(run("entropy", "--data", str(tiny_dataset), "--reference", str(tiny_dataset), "--subsets", "2", "--json"))
    assert set(r["data"]) == {"config", "palm_pose", "joints"} and all(np.isfinite(v) for v in r["data"].values())
    assert len(r["data_marginal"]) == 14 and len(r["reference"]["config"]["subsets"]) == 2
    # the subsets of a set as its own reference are the set (the check of the protocol; the value: below)
    assert r["reference"]["config"]["mean"] == pytest.approx(r["data"]["config"])


def test_entropy_refuses_too_few_grasps(tmp_path):
    from activegrasp.collect import CollectConfig, collect

    out = tmp_path / "few.h5"
    collect(CollectConfig(objects=("can_01",), scenes_per_object=1, grasps_per_scene=4, seed=0), out, quiet=True)
    _bad(["entropy", "--data", str(out)], "too few")


def test_gaussian_entropy_against_the_closed_form():
    """A standard normal in 14-D has 7 log(2 pi e) nats; scaling one axis by s adds log s; halves of a
    14-D set in the palm-pose and joint blocks add up for independent blocks."""
    import math

    from activegrasp.evaluation.entropy import gaussian_entropy

    x = np.random.default_rng(0).standard_normal((200_000, 14))
    assert gaussian_entropy(x) == pytest.approx(7 * math.log(2 * math.pi * math.e), abs=0.02)
    y = x.copy()
    y[:, 3] *= 0.1
    assert gaussian_entropy(y) - gaussian_entropy(x) == pytest.approx(math.log(0.1), abs=1e-9)
    assert gaussian_entropy(x[:, :6]) + gaussian_entropy(x[:, 6:]) == pytest.approx(gaussian_entropy(x), abs=0.02)


def test_a_model_is_planned_with_the_settings_its_recipe_recorded(finished_tiny_experiment):
    """The experiment's checkpoints record its planner (tiny scale: 4 starts, 10 iterations, kappa 1); plan and
    evaluate default to them, an option given wins, and the output says where each setting came from."""
    import json

    from activegrasp.models.grasp_model import read_checkpoint

    model = finished_tiny_experiment / "models" / "initial_s0.pt"
    active = finished_tiny_experiment / "active_s0" / "final.pt"
    for m in (model, active):  # the active run's checkpoints inherit the initial model's
        planner = json.loads(read_checkpoint(m, need_encoder=False)["config"])["planner"]
        assert planner["pessimism"] == 1.0 and planner["n_starts"] == 4 and planner["max_iter"] == 10
    r = last_json(run("plan", "--model", str(model), "--object", "pringles_can", "--json"))
    assert r["planner_from"]["pessimism"] == {"value": 1.0, "from": "checkpoint"}
    assert r["planner_from"]["n_starts"] == {"value": 4, "from": "checkpoint"}
    p = run("plan", "--model", str(model), "--object", "pringles_can", "--pessimism", "0")
    assert "pessimism 0 (option)" in p.stdout and "n_starts 4 (checkpoint)" in p.stdout
    e = last_json(run("evaluate", "--model", str(model), "--objects", "pringles_can", "--poses-per-object", "1", "--json"))
    assert e["config"]["map"]["pessimism"] == 1.0 and e["planner_from"]["pessimism"]["from"] == "checkpoint"


def test_a_trained_ensemble_records_the_default_recipes_planner(tiny_model):
    import json

    from activegrasp.models.grasp_model import read_checkpoint

    cfg = json.loads(read_checkpoint(tiny_model[0], need_encoder=False)["config"])
    assert cfg["ensemble"] > 1 and cfg["planner"] == {"pessimism": 1.0}


def test_entropy_against_a_wider_reference_measures_the_difference():
    """Reference subsets of the data's size drawn from a set twice as wide in every dimension: their entropy is the
    data's + 14 log 2 (a Gaussian's entropy grows by log of the scale per dimension), each subset as drawn."""
    import math

    from activegrasp.evaluation.entropy import BLOCKS, entropy_table, gaussian_entropy

    rng = np.random.default_rng(3)
    data, reference = rng.normal(size=(400, 14)), 2.0 * rng.normal(size=(4000, 14))
    t = entropy_table(data, reference, subsets=3, seed=5)
    assert t["reference"]["config"]["mean"] - t["data"]["config"] == pytest.approx(14 * math.log(2), abs=0.6)
    draw = np.random.default_rng(5)
    subs = [reference[draw.choice(len(reference), len(data), replace=False)] for _ in range(3)]
    assert t["reference"]["config"]["subsets"] == [gaussian_entropy(x[:, BLOCKS["config"]]) for x in subs]

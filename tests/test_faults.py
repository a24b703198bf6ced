"""Simulation faults: a scene, a pose or a query whose worker process dies (twice: the second time it
runs alone) is recorded as lost, never as a success, and the run goes on; everything else is what a
run without the fault stores. The deaths are injected by ``tests/faults/sitecustomize.py``."""

import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import last_json

FAULTS = str(Path(__file__).parent / "faults")


def _run(*args, die_on: str = ""):
    env = dict(os.environ)
    if die_on:
        env["ACTIVEGRASP_TEST_DIE_ON"] = die_on
        env["PYTHONPATH"] = FAULTS + os.pathsep + env.get("PYTHONPATH", "")
    p = subprocess.run([sys.executable, "-m", "activegrasp", *args], capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    return p


COLLECT = ["collect", "--objects", "can_01,box_02", "--scenes-per-object", "2", "--grasps-per-scene", "2", "--seed", "4", "--quiet"]


def test_a_scene_that_kills_its_worker_is_recorded_as_lost_and_the_rest_is_unchanged(tmp_path):
    from activegrasp.data.store import open_for_reading, read_table
    from activegrasp.training.data import load_grasp_data

    ref, out = tmp_path / "ref.h5", tmp_path / "lost.h5"
    _run(*COLLECT, "--out", str(ref), "--workers", "2")
    r = last_json(_run(*COLLECT, "--out", str(out), "--workers", "2", "--json", die_on="scene:2"))
    assert r["scenes_lost_this_run"] == 1 and r["n_scenes"] == 4 and r["n_scene_faults"] == 1
    with open_for_reading(out) as f:
        s, g = read_table(f, "scenes"), read_table(f, "grasps")
    with open_for_reading(ref) as f:
        s0, g0 = read_table(f, "scenes"), read_table(f, "grasps")
    assert list(s["fault"]) == ["", "", "worker_died", ""] and s["grasp_count"][2] == 0 and not s["settled"][2]
    keep = s0["scene_index"][g0["scene_row"]] != 2
    for k in ("config", "label", "lift_height", "fault"):  # every other scene's trials as without the fault
        np.testing.assert_array_equal(g[k], g0[k][keep])
    assert not g["label"][g0["scene_row"][keep] == 2].any()
    data = load_grasp_data([out], require_both_labels=False)  # the lost scene is not learnt from
    assert len(data.sizes) == 3 and np.isfinite(data.sizes).all() and data.grasp_scene.max() == 2
    again = last_json(_run(*COLLECT, "--out", str(out), "--workers", "2", "--json"))
    assert again["scenes_this_run"] == 0  # recorded: a resumed run does not try it again
    with h5py.File(ref, "r") as a:
        assert a.attrs["format_version"] == 4


@pytest.mark.slow  # 40 s; the scene-level kill below runs by default (the same pool recovery, one level up)
def test_a_pose_that_kills_its_worker_is_a_failed_attempt(tmp_path):
    args = ["evaluate", "--planner", "heuristic", "--objects", "can_01", "--poses-per-object", "3", "--workers", "2", "--quiet"]
    _run(*args, "--out", str(tmp_path / "ref.json"))
    _run(*args, "--out", str(tmp_path / "lost.json"), die_on="scene:1")
    ref, lost = (json.loads((tmp_path / f).read_text()) for f in ("ref.json", "lost.json"))
    assert lost["scenes"][1]["fault"] == "worker_died" and lost["scenes"][1]["success"] is False
    assert lost["overall"]["faults"] == {"worker_died": 1} and lost["overall"]["n"] == 3
    for i in (0, 2):
        assert lost["scenes"][i]["success"] == ref["scenes"][i]["success"]
        assert lost["scenes"][i]["config"] == ref["scenes"][i]["config"]


@pytest.mark.slow
def test_active_queries_whose_worker_dies_are_recorded_and_the_run_goes_on(tiny_model, tiny_dataset, tmp_path):
    from activegrasp.data.store import open_for_reading, read_table
    from test_active import ACTIVE_ARGS

    base = ["active", "--model", str(tiny_model[0]), "--data", str(tiny_dataset), *ACTIVE_ARGS, "--workers", "2"]
    _run(*base, "--out", str(tmp_path / "ref"))
    r = last_json(_run(*base, "--out", str(tmp_path / "lost"), "--json", die_on="label:4,observe:6"))
    assert r["n_queries"] == 9
    rows = {}
    for name in ("ref", "lost"):
        with open_for_reading(tmp_path / name / "active.h5") as f:
            rows[name] = read_table(f, "grasps")
    g, g0 = rows["lost"], rows["ref"]
    assert list(g["fault"][[4, 6]]) == ["worker_died", "worker_died"] and not g["label"][[4, 6]].any()
    assert g["arm"][6] == "" and g["arm"][4] != ""  # the lost scene pulled no arm; the lost trial did
    for k in ("config", "label", "arm"):  # before the first fault, the queries are those of the run without it
        np.testing.assert_array_equal(g[k][:4], g0[k][:4])
    again = last_json(_run(*base, "--out", str(tmp_path / "lost"), "--json"))  # resumes to the same finished run
    assert again["n_queries"] == 9 and again["arms"] == r["arms"]

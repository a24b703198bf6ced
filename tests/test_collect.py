"""Collection: worker-count independence, resume after SIGKILL, bad output files, the stored schema."""

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from activegrasp.collect import CollectConfig, collect
from activegrasp.data.store import GRASP_COLUMNS, SCENE_COLUMNS, TIMING_COLUMNS, dataset_info
from activegrasp.errors import DatasetError

SMALL = dict(objects=("can_01", "box_02", "lego"), scenes_per_object=2, grasps_per_scene=2, seed=7)


def _same_data(a_path, b_path):
    with h5py.File(a_path, "r") as a, h5py.File(b_path, "r") as b:
        assert a.attrs["config"] == b.attrs["config"]
        for group, cols in (("scenes", SCENE_COLUMNS), ("grasps", GRASP_COLUMNS)):
            for c in cols:
                if c.name in TIMING_COLUMNS:
                    continue
                x, y = a[group][c.name][:], b[group][c.name][:]
                nan_ok = x.dtype.kind == "f"
                assert x.shape == y.shape and np.array_equal(x, y, equal_nan=nan_ok), f"{group}/{c.name} differs"


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory):
    out = tmp_path_factory.mktemp("c") / "one.h5"
    summary = collect(CollectConfig(**SMALL), out, workers=1, quiet=True)
    return out, summary


def test_dataset_schema_and_summary(one_worker):
    out, summary = one_worker
    assert summary["n_scenes"] == 6 and summary["n_grasps"] == 12
    # the counts are those of the stored rows
    with h5py.File(out, "r") as f:
        assert summary["n_success"] == int(f["grasps"]["label"][:].sum())
        assert summary["n_infeasible"] == int((f["grasps"]["feasible"][:] == 0).sum())
    assert set(summary["objects"]) == set(SMALL["objects"])
    with h5py.File(out, "r") as f:
        assert f.attrs["format"] == "activegrasp.grasps" and f.attrs["format_version"] == 4
        cfg = json.loads(f.attrs["config"])
        assert cfg["seed"] == 7 and cfg["objects_resolved"] == list(SMALL["objects"])
        s, g = f["scenes"], f["grasps"]
        assert s["voxel"].shape == (6, 32, 32, 32) and s["full_voxel"].shape == (6, 32, 32, 32)
        assert g["config"].shape == (12, 14) and g["joints"].shape == (12, 16) and g["world_T_palm"].shape == (12, 4, 4)
        assert np.all(s["voxel"][:].reshape(6, -1).sum(1) > 0)
        # the floating hand has no arm: its columns say so
        assert np.all(g["reachable"][:] == -1) and np.isnan(g["arm_joints"][:]).all() and not any(g["arm_contacts"][:])
        # grasp rows point at their scene; the per-scene seed is stored
        assert np.array_equal(g["scene_row"][:], np.repeat(np.arange(6), 2))
        assert len(set(s["seed"][:].tolist())) == 6
        lbl, feas = g["label"][:], g["feasible"][:]
        assert np.all(lbl[feas == 0] == 0)  # infeasible is never a success


def test_same_dataset_with_two_workers(one_worker, tmp_path):
    out1, _ = one_worker
    out2 = tmp_path / "two.h5"
    collect(CollectConfig(**SMALL), out2, workers=2, quiet=True)
    _same_data(out1, out2)


def test_rerun_of_a_finished_collection_adds_nothing(one_worker):
    out, _ = one_worker
    before = hashlib.sha256(out.read_bytes()).hexdigest()
    summary = collect(CollectConfig(**SMALL), out, workers=1, quiet=True)
    assert summary["scenes_this_run"] == 0 and summary["n_scenes"] == 6
    assert hashlib.sha256(out.read_bytes()).hexdigest() == before


def test_a_different_request_never_touches_the_file(one_worker):
    out, _ = one_worker
    before = hashlib.sha256(out.read_bytes()).hexdigest()
    with pytest.raises(DatasetError, match="different request"):
        collect(CollectConfig(**{**SMALL, "seed": 8}), out, workers=1, quiet=True)
    assert hashlib.sha256(out.read_bytes()).hexdigest() == before


def test_files_of_another_format_or_version_are_refused(tmp_path):
    txt = tmp_path / "notes.h5"
    txt.write_text("not a dataset")
    with pytest.raises(DatasetError, match="not an HDF5"):
        collect(CollectConfig(**SMALL), txt, quiet=True)
    assert txt.read_text() == "not a dataset"
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.attrs["format"] = "something.else"
    with pytest.raises(DatasetError, match="not an activegrasp"):
        dataset_info(other)
    newer = tmp_path / "newer.h5"
    with h5py.File(newer, "w") as f:
        f.attrs["format"] = "activegrasp.grasps"
        f.attrs["format_version"] = 99
    with pytest.raises(DatasetError, match="version 99"):
        dataset_info(newer)


def test_killed_collection_resumes_to_the_same_dataset(one_worker, tmp_path):
    ref, _ = one_worker
    out = tmp_path / "killed.h5"
    args = [sys.executable, "-m", "activegrasp", "collect", "--objects", ",".join(SMALL["objects"]),
            "--scenes-per-object", "2", "--grasps-per-scene", "2", "--seed", "7", "--out", str(out), "--quiet"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    committed = 0
    while time.time() < deadline and proc.poll() is None:
        try:
            with h5py.File(out, "r", libver="latest", swmr=True) as f:
                committed = int(f["commit"][0])
        except (OSError, KeyError):
            committed = 0
        if committed >= 2:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the collection finished before it could be killed: the resume was not tested"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    with h5py.File(out, "r", libver="latest", swmr=True) as f:
        committed = int(f["commit"][0])
    assert 1 <= committed < 6
    rc = subprocess.run(args, capture_output=True, text=True)
    assert rc.returncode == 0, rc.stderr
    _same_data(ref, out)


def test_version_1_datasets_are_read_in_todays_conventions(one_worker, tmp_path):
    """A version-1 file (palm-frame Euler angles in ``config``, no active-learning columns) reads as
    today's: the configurations are recomputed from the stored palm poses; it is never extended."""
    from activegrasp.data.store import GraspStore, open_for_reading, read_table
    from activegrasp.geometry.transforms import invert_transform, matrix_to_euler_xyz

    ref, _ = one_worker
    old = tmp_path / "v1.h5"
    old.write_bytes(ref.read_bytes())
    with h5py.File(old, "a") as f:
        f.attrs["format_version"] = 1
        wto = f["scenes"]["world_T_object"][:]
        g = f["grasps"]
        for k in ("arm", "round", "query", "reward", "objective", "log_p_success", "log_prior", "p_success", "model_hash", "fault"):
            del g[k]
        del f["scenes"]["fault"]
        obj_T = [invert_transform(wto[s]) @ T for s, T in zip(g["scene_row"][:], g["world_T_palm"][:], strict=True)]
        cfg = g["config"][:]
        cfg[:, 3:6] = [matrix_to_euler_xyz(T[:3, :3]) for T in obj_T]  # the old convention
        g["config"][:] = cfg
    with open_for_reading(ref) as f:
        want = read_table(f, "grasps")
    with open_for_reading(old) as f:
        got = read_table(f, "grasps")
    np.testing.assert_allclose(got["config"], want["config"], atol=1e-9)
    assert list(got["arm"]) == [""] * len(got["arm"]) and np.all(got["round"] == -1)
    with pytest.raises(DatasetError, match="version 1"):
        GraspStore.open(old, json.loads(h5py.File(ref, "r").attrs["config"]))


def test_version_3_datasets_read_with_no_arm(one_worker, tmp_path):
    """A version-3 file (before the arm columns) reads as a floating hand's; it is never extended."""
    from activegrasp.data.store import ARM_DEFAULTS, GraspStore, open_for_reading, read_table

    ref, _ = one_worker
    old = tmp_path / "v3.h5"
    old.write_bytes(ref.read_bytes())
    with h5py.File(old, "a") as f:
        f.attrs["format_version"] = 3
        for k in ARM_DEFAULTS:
            del f["grasps"][k]
    with open_for_reading(ref) as f:
        want = read_table(f, "grasps")
    with open_for_reading(old) as f:
        got = read_table(f, "grasps")
    assert set(got) == set(want) and np.array_equal(got["label"], want["label"])
    assert np.all(got["reachable"] == -1) and got["arm_joints"].shape == (len(got["label"]), 7)
    assert np.isnan(got["arm_joints"]).all() and list(got["arm_contacts"]) == [""] * len(got["label"])
    with pytest.raises(DatasetError, match="version 3"):
        GraspStore.open(old, json.loads(h5py.File(ref, "r").attrs["config"]))


@pytest.mark.parametrize("workers", [pytest.param(1, marks=pytest.mark.slow), 2])
def test_ctrl_c_stops_cleanly_says_how_to_resume_and_resumes(one_worker, tmp_path, workers):
    """SIGINT (Ctrl-C) mid collection: exit 130, one line saying how to resume, every committed scene
    readable; the same command again ends with the uninterrupted run's data."""
    ref, _ = one_worker
    out = tmp_path / "interrupted.h5"
    args = [sys.executable, "-m", "activegrasp", "collect", "--objects", ",".join(SMALL["objects"]),
            "--scenes-per-object", "2", "--grasps-per-scene", "2", "--seed", "7", "--out", str(out), "--quiet",
            "--workers", str(workers)]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while time.time() < deadline and proc.poll() is None:
        try:
            with h5py.File(out, "r", libver="latest", swmr=True) as f:
                if int(f["commit"][0]) >= 1:
                    break
        except (OSError, KeyError):
            pass
        time.sleep(0.05)
    assert proc.poll() is None, "the collection finished before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1].endswith("run the same command again to resume (exit 130)")
    assert dataset_info(out)["n_scenes"] >= 1  # what was committed is readable
    rc = subprocess.run(args, capture_output=True, text=True)
    assert rc.returncode == 0, rc.stderr
    _same_data(ref, out)


def test_rows_past_the_commit_are_truncated_on_resume(one_worker, tmp_path):
    """A writer killed between writing a scene's rows and advancing /commit leaves rows past the commit:
    the next open drops them, and the collection goes on to the dataset of an uninterrupted run."""
    from activegrasp.collect import CollectConfig, collect

    ref, _ = one_worker
    out = tmp_path / "partial.h5"
    # the first two scenes, committed; then a third scene's rows written but never committed
    with h5py.File(ref, "r") as src, h5py.File(out, "w", libver="latest") as dst:
        for k, v in src.attrs.items():
            dst.attrs[k] = v
        for group in ("scenes", "grasps"):
            g = dst.create_group(group)
            for name, ds in src[group].items():
                n = 3 if group == "scenes" else 6  # one scene (2 grasps) past the commit
                data = ds[:n].copy()
                if data.dtype.kind == "f":
                    data[-1 if group == "scenes" else slice(-2, None)] = 99.0  # garbage in the uncommitted rows
                g.create_dataset(name, data=data, maxshape=(None, *ds.shape[1:]), chunks=ds.chunks,
                                 **({"compression": ds.compression} if ds.compression else {}))
        dst.create_dataset("commit", data=np.array([2, 4], dtype="i8"))
    with h5py.File(out, "r") as f:
        assert f["scenes"]["size"].shape[0] == 3 and int(f["commit"][0]) == 2
        stored = json.loads(f.attrs["config"])
    from activegrasp.data.store import GraspStore

    with GraspStore.open(out, stored):  # right after the open, before any append could resize: cut to the commit
        pass
    with h5py.File(out, "r") as f:
        assert {ds.shape[0] for ds in f["scenes"].values()} == {2} and {ds.shape[0] for ds in f["grasps"].values()} == {4}
    collect(CollectConfig(**SMALL), out, workers=1, quiet=True)
    _same_data(ref, out)


def test_recover_copies_the_committed_rows_of_a_file_whose_writer_died(one_worker, tmp_path):
    """A writer killed while the file was open in SWMR write mode leaves its consistency flags set: h5py refuses
    to open it for writing; GraspStore.open recovers it (the committed rows, nothing past them) and appends on."""
    ref, _ = one_worker
    out = tmp_path / "died.h5"
    shutil.copy(ref, out)
    with h5py.File(out, "a") as f:  # one scene past the commit, as a writer killed before its commit leaves it
        n_s, n_g = (int(x) for x in f["commit"][:])
        commit = (n_s - 1, n_g - int(f["scenes"]["grasp_count"][n_s - 1]))
        f["commit"][:] = commit
        stored = json.loads(f.attrs["config"])
    code = ("import h5py, os, sys; f = h5py.File(sys.argv[1], 'a', libver='latest'); f.swmr_mode = True; f.flush(); "
            "os._exit(0)")  # dies holding the file open for writing
    subprocess.run([sys.executable, "-c", code, str(out)], check=True)
    with pytest.raises(OSError):
        h5py.File(out, "a", libver="latest")
    from activegrasp.data.store import GraspStore

    with GraspStore.open(out, stored) as store:
        assert (store.n_scenes, store.n_grasps) == commit
    with h5py.File(ref, "r") as a, h5py.File(out, "r") as b:
        k_s, k_g = commit
        assert {ds.shape[0] for ds in b["scenes"].values()} == {k_s}
        assert {ds.shape[0] for ds in b["grasps"].values()} == {k_g}
        for group, n in (("scenes", k_s), ("grasps", k_g)):
            for name in a[group]:
                assert np.array_equal(a[group][name][:n], b[group][name][:], equal_nan=a[group][name].dtype.kind == "f"), name


LIFT_ATOL = 5e-3
"""Pinned lift heights [m] agree to this across CPUs and kernels (measured: at most 1e-3 apart, 3-digit rounding)."""
PINNED = {"objects": ("can_01", "box_02", "pringles_can"), "scenes_per_object": 1, "grasps_per_scene": 3, "seed": 11}
"""A small fixed collection whose outcomes are pinned: a change of the world, the heuristic or the trial that
alters data fails here, and the pinned values are updated in the same commit that says so."""


def test_pinned_heuristic_outcomes_do_not_drift(tmp_path):
    from pathlib import Path

    out = tmp_path / "pinned.h5"
    collect(CollectConfig(**PINNED), out, workers=1, quiet=True)
    with h5py.File(out, "r") as f:
        got = {"label": f["grasps"]["label"][:].astype(int).tolist(), "feasible": f["grasps"]["feasible"][:].astype(int).tolist(),
               "grasp_type": [x.decode() for x in f["grasps"]["grasp_type"][:]],
               "config": np.round(f["grasps"]["config"][:].astype(float), 4).tolist(),
               "lift_height": np.round(f["grasps"]["lift_height"][:].astype(float), 3).tolist()}
    pinned_file = Path(__file__).parent / "data" / "pinned_heuristic.json"
    if os.environ.get("ACTIVEGRASP_REPIN"):  # after a change that alters data on purpose
        pinned_file.write_text(json.dumps(got, indent=1))
    pinned = json.loads(pinned_file.read_text())
    assert got["label"] == pinned["label"] and got["feasible"] == pinned["feasible"] and got["grasp_type"] == pinned["grasp_type"]
    assert np.allclose(got["config"], pinned["config"], atol=2e-4), "the heuristic's grasps drifted"
    # lift heights come out of contact simulation, whose last bits differ by CPU: 1e-3 apart between the Intel machine
    # that pinned them and an AMD EPYC (the same under ATEN_CPU_CAPABILITY=default|avx2, OPENBLAS_CORETYPE=
    # Sandybridge|Prescott); a change of the trial moves them by centimetres (a dropped object: 0.15 m)
    assert np.allclose(got["lift_height"], pinned["lift_height"], atol=LIFT_ATOL), "the trial's lift heights drifted"


PINNED_LOW = {"objects": ("plate_00", "box_10", "convex_03"), "scenes_per_object": 1, "grasps_per_scene": 4, "seed": 11}
"""Low objects (under 4 cm): the heuristic's fingertip pinch, whose fingertips come down to the table and slide
along it; their outcomes and contacts pinned the same way."""


def test_pinned_low_object_pinch_outcomes_do_not_drift(tmp_path):
    from pathlib import Path

    out = tmp_path / "pinned_low.h5"
    collect(CollectConfig(**PINNED_LOW), out, workers=1, quiet=True)
    with h5py.File(out, "r") as f:
        g = f["grasps"]
        got = {"label": g["label"][:].astype(int).tolist(), "feasible": g["feasible"][:].astype(int).tolist(),
               "grasp_type": [x.decode() for x in g["grasp_type"][:]], "config": np.round(g["config"][:].astype(float), 4).tolist(),
               "lift_height": np.round(g["lift_height"][:].astype(float), 3).tolist(),
               "n_contacts": g["n_contacts"][:].astype(int).tolist(), "contact_links": g["contact_links"][:].astype(int).tolist()}
    pinned_file = Path(__file__).parent / "data" / "pinned_low_pinch.json"
    if os.environ.get("ACTIVEGRASP_REPIN"):
        pinned_file.write_text(json.dumps(got, indent=1))
    pinned = json.loads(pinned_file.read_text())
    assert "overhead" in pinned["grasp_type"] and any(pinned["label"])  # pinches, and some lift the low object
    for k in ("label", "feasible", "grasp_type"):
        assert got[k] == pinned[k], k
    assert np.allclose(got["config"], pinned["config"], atol=2e-4), "the pinch grasps drifted"
    assert np.allclose(got["lift_height"], pinned["lift_height"], atol=LIFT_ATOL), "the pinch trials' lift heights drifted"
    assert np.allclose(got["n_contacts"], pinned["n_contacts"], atol=2), "the pinch trials' contacts drifted"


def test_a_subset_holds_whole_scenes_and_their_rows(one_worker, tmp_path):
    """The label-efficiency curve's passive data: whole scenes drawn from the sources, written in one
    commit, rows as in the source; again with the same request it adds nothing."""
    from activegrasp.data.store import open_for_reading, read_table
    from activegrasp.experiment.runner import _subset_dataset

    src, _ = one_worker
    out = tmp_path / "subset.h5"
    _subset_dataset([src], 5, seed=3, out=out)
    _subset_dataset([src], 5, seed=3, out=out)
    with open_for_reading(src) as f:
        s_sc, s_g = read_table(f, "scenes"), read_table(f, "grasps")
    with open_for_reading(out) as f:
        sc, g = read_table(f, "scenes"), read_table(f, "grasps")
    assert len(g["label"]) >= 5 and len(g["label"]) - sc["grasp_count"][-1] < 5  # stops at the first scene that reaches 5
    assert len(set(sc["seed"].tolist())) == len(sc["seed"]) == 3  # 2 grasps a scene
    for r in range(len(sc["seed"])):
        (j,) = np.flatnonzero(s_sc["seed"] == sc["seed"][r])
        a, n = int(sc["grasp_start"][r]), int(sc["grasp_count"][r])
        b = int(s_sc["grasp_start"][j])
        assert n == s_sc["grasp_count"][j] and np.all(g["scene_row"][a : a + n] == r)
        for c in ("label", "joints", "world_T_palm", "config"):
            assert np.array_equal(g[c][a : a + n], s_g[c][b : b + n], equal_nan=True), c
        assert np.array_equal(sc["voxel"][r], s_sc["voxel"][j])


def test_a_batch_commit_writes_what_scene_by_scene_commits_write(one_worker, tmp_path):
    from activegrasp.data.store import GraspStore, open_for_reading, read_table

    src, _ = one_worker
    with open_for_reading(src) as f:
        sc, g = read_table(f, "scenes"), read_table(f, "grasps")
    rows = [{c: sc[c][s] for c in sc} for s in range(len(sc["seed"]))]
    grasps = [[{c: g[c][j] for c in g} for j in range(int(sc["grasp_start"][s]), int(sc["grasp_start"][s] + sc["grasp_count"][s]))]
              for s in range(len(rows))]
    config = {"copy_of": str(src)}
    with GraspStore.open(tmp_path / "one_by_one.h5", config) as store:
        for r, gs in zip(rows, grasps, strict=True):
            store.append_scene(r, gs)
    with GraspStore.open(tmp_path / "batch.h5", config) as store:
        store.append_scenes(rows[:2], grasps[:2])
        store.append_scenes(rows[2:], grasps[2:])
    _same_data(tmp_path / "one_by_one.h5", tmp_path / "batch.h5")


def test_redraw_takes_the_first_reachable_draws_in_order_and_checks_no_more_than_it_needs():
    from activegrasp.collect import _first_reachable

    checked = []

    def reachable(p):
        checked.append(p)
        return p % 3 != 0  # 0, 3, 6, ... out of reach

    assert _first_reachable(list(range(12)), 4, reachable) == [1, 2, 4, 5]
    assert checked == [0, 1, 2, 3, 4, 5]  # stops at the fourth reachable draw
    # too few reachable: all of them, then the unreachable in order to make up n
    assert _first_reachable([0, 3, 4, 6, 9], 3, reachable) == [4, 0, 3]

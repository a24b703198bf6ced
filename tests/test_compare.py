"""``activegrasp report --compare A B``: two experiments on the same scenes, paired per scene. B is a copy of a
finished tiny experiment with one planned grasp's outcome turned round, so every row but that model's is the same
outcomes, and that row is one scene's worth of one object's rate."""

import json
import shutil

import pytest

from activegrasp.errors import InputError
from activegrasp.experiment.compare import compare, write_comparison
from activegrasp.experiment.layout import Layout, records
from conftest import run_cli


def _copy_with_one_outcome_changed(src, dst):
    """dst: src with the first scene of the active model's first evaluation given the other outcome; returns
    (test set, poses of that scene's object, +1 when A won that scene, -1 when it lost it)."""
    shutil.copytree(src, dst)
    L = Layout(dst)
    rec = next(r for r in records(json.loads(L.stages.read_text()), "eval") if r["method"] == "active")
    f = L.eval_file(rec["test_set"], "active", rec["seed_index"])
    r = json.loads(f.read_text())
    s = r["scenes"][0]
    s["success"] = not s["success"]
    f.write_text(json.dumps(r))
    poses = sum(x["object"] == s["object"] for x in r["scenes"])
    return rec["test_set"], poses, -1 if s["success"] else 1


def test_one_changed_outcome_is_the_only_difference(finished_tiny_experiment, tmp_path):
    b = tmp_path / "b"
    test_set, poses, sign = _copy_with_one_outcome_changed(finished_tiny_experiment, b)
    res = compare(finished_tiny_experiment, b)
    assert res["kind"] == "comparison" and res["n_scenes_checked"] > 0
    assert {"heuristic", "initial", "passive", "active", "control"} <= set(res["rows"])
    for name, row in res["rows"].items():
        p = row["pooled"]
        if name == "active":
            assert (p["wins"], p["losses"]) == ((1, 0) if sign > 0 else (0, 1))
            d = row["per_set"][test_set]
            assert d["difference"] == pytest.approx(sign / poses / d["n_objects"])
            assert p["difference"] == pytest.approx(sign / poses / p["n_objects"])
            assert (row["a"]["success_rate"] - row["b"]["success_rate"]) * sign > 0
        else:
            assert (p["wins"], p["losses"], p["difference"]) == (0, 0, 0.0), name
            assert p["verdict"] == "the same outcomes on every scene"


def test_the_command_writes_its_files_and_replaces_only_its_own(finished_tiny_experiment, tmp_path):
    b = tmp_path / "b"
    _copy_with_one_outcome_changed(finished_tiny_experiment, b)
    out = tmp_path / "cmp"
    for _ in range(2):  # a second run replaces its own files
        r = run_cli("report", "--compare", str(finished_tiny_experiment), str(b), "--out", str(out), "--json")
        assert r.returncode == 0, r.stderr
    md = (out / "compare.md").read_text()
    assert md.startswith("# activegrasp comparison") and "| active |" in md
    assert json.loads((out / "compare.json").read_text())["rows"]["active"]["pooled"]["n_pairs"] > 0
    (out / "compare.md").write_text("my notes\n")
    r = run_cli("report", "--compare", str(finished_tiny_experiment), str(b), "--out", str(out), check=False)
    assert r.returncode != 0 and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert (out / "compare.md").read_text() == "my notes\n"


def test_other_scenes_are_refused(finished_tiny_experiment, tmp_path):
    b = tmp_path / "b"
    shutil.copytree(finished_tiny_experiment, b)
    L = Layout(b)
    stages = json.loads(L.stages.read_text())
    evals = [L.eval_file(r["test_set"], r["method"], r["seed_index"]) for r in records(stages, "eval")]
    evals += [L.label_file(r["method"], r["seed_index"], int(r["extra_grasps"]), r["test_set"]) for r in records(stages, "label")]
    first = json.loads(evals[0].read_text())["scenes"][0]
    for i, f in enumerate(evals):  # one file first (B disagrees with itself), then all of them (B with A)
        r = json.loads(f.read_text())
        for s in r["scenes"]:
            if (s["object"], s["pose"]) == (first["object"], first["pose"]):
                s["scene_seed"] += 1
        f.write_text(json.dumps(r))
        if i == 0:
            with pytest.raises(InputError, match="other scenes than the rest of"):
                write_comparison(finished_tiny_experiment, b, tmp_path / "cmp")
    with pytest.raises(InputError, match="were evaluated on other scenes"):
        write_comparison(finished_tiny_experiment, b, tmp_path / "cmp")
    assert not (tmp_path / "cmp").exists()
    with pytest.raises(InputError, match="two different"):
        compare(finished_tiny_experiment, finished_tiny_experiment)
    r = run_cli("report", "--compare", str(finished_tiny_experiment), str(tmp_path / "nothing"), "--out", str(tmp_path / "c"),
                check=False)
    assert r.returncode != 0 and "not an experiment folder" in r.stderr and "Traceback" not in r.stderr

"""The data-scale study (``benchmarks/data_scale.py``, issue 49 levers 1 and 2) at the tiny scale: the heuristic
curve and the on-policy curve trained, evaluated on the same held-out objects for every seed, pooled into one
table and figure; run again, it redoes nothing."""

import json
import subprocess
import sys
from pathlib import Path

import h5py
import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "data_scale.py"


def _bench(*args):
    return subprocess.run([sys.executable, str(BENCH), *args], capture_output=True, text=True, check=True)


@pytest.mark.slow
def test_the_data_scale_study_pools_both_curves(tmp_path):
    run = tmp_path / "ds"
    _bench("run", "--out", str(run), "--scale", "tiny", "--sizes", "2,4", "--on-policy", "3", "--seeds", "0,1", "--workers", "1")
    stages = json.loads((run / "stages.json").read_text())
    for name in ("passive_n2_s0", "passive_n4_s1", "onpolicy_n3_s0", "onpolicy_n3_s1"):
        assert f"learn_{name}" in stages and (run / "models" / f"{name}.pt").is_file()
        assert stages[f"learn_{name}"]["peak_rss_mb"] > 100  # measured in the child that trained it
    held = {json.loads((run / "eval" / "heldout" / f"passive_n2_s{k}.json").read_text())["scenes"][0]["object"] for k in (0, 1)}
    assert len(held) == 1  # every seed holds out the same objects: the held-out evaluations pair
    with h5py.File(run / "onpolicy" / "first_3_s0.h5", "r") as f:  # one set's worth of the model's own queries
        assert int(f["commit"][1]) == 12 and set(f["grasps"]["arm"][:].astype(str)) == {"max_success"}
    again = subprocess.run([sys.executable, str(BENCH), "run", "--out", str(run), "--scale", "tiny", "--sizes", "2,4",
                            "--on-policy", "3", "--seeds", "0,1", "--workers", "1"], capture_output=True, text=True, check=True)
    assert " ..." not in again.stderr  # every stage was done: nothing ran again
    out = tmp_path / "report"
    _bench("pool", str(run), "--out", str(out))
    report = json.loads((out / "report.json").read_text())
    assert report["points"] == ["2", "4", "3 on-policy"] and report["reference"] == "2"
    rows = report["table"]["all tests"]
    assert "minus_reference" not in rows["2"] and rows["3 on-policy"]["minus_reference"]["n_pairs"] > 0
    assert (out / "data_scale.png").stat().st_size > 10_000 and "on-policy" in (out / "report.md").read_text()

    # the planner-budget study (lever 4) on two of these models: each variant on the same scenes, paired with default
    budget = tmp_path / "pb"
    pb = Path(__file__).resolve().parents[1] / "benchmarks" / "planner_budget.py"
    models = f"0={run / 'models' / 'passive_n4_s0.pt'},1={run / 'models' / 'passive_n4_s1.pt'}"
    for what in (["run", "--out", str(budget), "--scale", "tiny", "--models", models, "--variants", "default,pool-256",
                  "--workers", "1"], ["pool", str(budget), "--out", str(tmp_path / "pb_report")]):
        subprocess.run([sys.executable, str(pb), *what], capture_output=True, text=True, check=True)
    rep = json.loads((tmp_path / "pb_report" / "report.json").read_text())
    assert rep["variants"] == ["default", "pool-256"] and rep["seeds"] == [0, 1]
    for t in ("heldout", "builtin", "all tests"):
        assert rep["table"][t]["pool-256"]["minus_reference"]["n_pairs"] == rep["table"][t]["default"]["success"]["n"]


@pytest.mark.slow
def test_the_training_objects_study_leaves_test_lookalikes_out(tmp_path):
    """Real training objects (``benchmarks/training_objects.py``, lever 3) on fake scans made here: a scan named as a
    test object and one shaped like one are left out, every arm is evaluated on both held-out sets, and the pooled
    table pairs each arm with ``generated``."""
    import trimesh

    from activegrasp.sim.catalogue import ObjectRegistry

    def put(folder, name, mesh):
        (tmp_path / folder / name).mkdir(parents=True)
        mesh.export(tmp_path / folder / name / "nontextured.obj")

    put("a", "tall_box", trimesh.creation.box(extents=(0.05, 0.04, 0.12)))
    put("a", "fat_can", trimesh.creation.cylinder(radius=0.04, height=0.13, sections=32))
    put("b", "mug", trimesh.creation.cylinder(radius=0.04, height=0.09, sections=32))  # named as a test object
    put("b", "cereal", ObjectRegistry.default(None).get("sugar_box").surface_mesh())  # shaped as one
    put("b", "wedge", trimesh.creation.box(extents=(0.07, 0.03, 0.09)))
    bench = Path(__file__).resolve().parents[1] / "benchmarks" / "training_objects.py"
    run, out = tmp_path / "to", tmp_path / "report"
    for what in (["run", "--out", str(run), "--scans", f"{tmp_path / 'a'},{tmp_path / 'b'}", "--scale", "tiny", "--seeds", "0",
                  "--sets", "4", "--workers", "1"], ["pool", str(run), "--out", str(out)]):
        subprocess.run([sys.executable, str(bench), *what], capture_output=True, text=True, check=True)
    study = json.loads((run / "study.json").read_text())
    assert study["scans"]["left_out_by_name"] == ["mug"] and study["left_out_resembling_test"] == {"cereal": ["sugar_box"]}
    rep = json.loads((out / "report.json").read_text())
    for t in ("heldout_generated", "heldout_scans", "all tests"):
        assert set(rep["table"][t]) == {"generated", "scans", "mixed"}
        assert rep["table"][t]["mixed"]["minus_reference"]["n_pairs"] == rep["table"][t]["generated"]["success"]["n"]

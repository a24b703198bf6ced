"""An experiment in parts (``experiment --part``), merged by ``report --merge``: the parts' shared stages
reproduce each other, the merge refuses parts of other settings or code (naming them), and the merged
records folder holds records only, with a report and report.json that show the same numbers. Also the
checkpoints that name their encoder instead of holding it."""

from __future__ import annotations

import json
import re
import shutil

import pytest

from conftest import last_json, run_cli

pytestmark = pytest.mark.xdist_group("parts")  # one worker builds the parts once


@pytest.fixture(scope="module")
def parts(tmp_path_factory):
    root = tmp_path_factory.mktemp("parts")
    out = {}
    for p in ("seed-0", "seed-1"):
        out[p] = last_json(run_cli("experiment", "--scale", "tiny", "--seeds", "2", "--part", p, "--out", str(root / p),
                                   "--quiet", "--json"))
    return root, out


def test_a_seed_part_runs_its_own_chain_and_nothing_of_the_others(parts):
    root, out = parts
    s1 = out["seed-1"]["stages"]
    for name in ("heuristic_set_00", "initial_s0", "initial_s1", "passive_s1", "active_s1", "control_s1", "eval_builtin_heuristic",
                 "eval_novel_active_s1", "label_passive_s1_n18", "entropy"):
        assert name in s1, name
    # of seed 0 only the initial model, whose frozen encoder every seed shares (rebuilt here from its seed)
    assert not any((k.endswith("_s0") and k != "initial_s0") or k.startswith(("ablation", "variance", "sweep")) for k in s1), sorted(s1)
    assert s1["initial_s0"]["encoder"] == out["seed-0"]["stages"]["initial_s0"]["encoder"] == s1["initial_s1"]["encoder"]
    assert s1["initial_s1"]["autoencoder_time_s"] == 0.0
    assert "pictures" in out["seed-0"]["stages"] and "sweep_novel_active_s0_w0" in out["seed-0"]["stages"]
    assert s1["initial_s1"]["kind"] == "learn" and s1["initial_s1"]["model_kind"] == "ensemble"
    for name in ("heuristic_set_03", "eval_novel_heuristic"):  # the same stage in two parts: the same outcome
        a, b = out["seed-0"]["stages"][name], s1[name]
        assert {k: a[k] for k in a if k in ("n_grasps", "n_success", "successes", "n")} == \
            {k: b[k] for k in b if k in ("n_grasps", "n_success", "successes", "n")}
    assert s1["active_s1"]["time_parts_s"].keys() >= {"perception", "planning", "simulation", "training", "saving"}


def test_the_checkpoints_name_their_encoder_stored_once(parts, tmp_path):
    from activegrasp.errors import ModelError
    from activegrasp.models import load_model

    root, _ = parts
    part = root / "seed-1"
    encoders = sorted((part / "encoders").glob("encoder_*.pt"))
    assert len(encoders) == 1  # the initial model's; passive, active, control and label-efficiency models share it
    ckpts = sorted(part.rglob("*.pt"))
    ckpts = [c for c in ckpts if c.parent.name != "encoders"]
    assert len(ckpts) >= 10 and all(c.stat().st_size < encoders[0].stat().st_size / 20 for c in ckpts)
    model, info = load_model(part / "active_s1" / "checkpoints" / "round_0002.pt")
    assert info["encoder"] == encoders[0].stem.removeprefix("encoder_") and info["format_version"] == 4
    alone = tmp_path / "alone.pt"  # a checkpoint carried away from its folder: a clear error, not a crash
    shutil.copy(part / "active_s1" / "final.pt", alone)
    with pytest.raises(ModelError, match="names its frozen encoder .* copy the whole run or experiment folder"):
        load_model(alone)
    p = run_cli("plan", "--model", str(alone), "--object", "mug", check=False)
    assert p.returncode == 2 and "names its frozen encoder" in p.stderr and "Traceback" not in p.stderr
    (tmp_path / "encoders").mkdir()  # a damaged encoder file of the right name is refused, not loaded
    (tmp_path / "encoders" / encoders[0].name).write_bytes(encoders[0].read_bytes()[:-4096])
    with pytest.raises(ModelError):
        load_model(alone)


def test_merged_parts_give_one_report_with_both_seeds(parts, tmp_path):
    root, _ = parts
    out = tmp_path / "merged"
    r = last_json(run_cli("report", "--merge", str(root / "seed-0"), str(root / "seed-1"), "--out", str(out), "--json"))
    assert [p["part"] for p in r["merged"]["parts"]] == ["seed-0", "seed-1"]
    assert not list(out.rglob("*.pt")) and not list(out.rglob("*.h5")) and not (out / "observations").exists()
    stages = json.loads((out / "stages.json").read_text())
    assert {"initial_s0", "initial_s1", "eval_builtin_active_s0", "eval_builtin_active_s1"} <= set(stages)
    assert stages["initial_s1"]["part"] == "seed-1" and stages["heuristic_set_00"]["part"] == "seed-0"
    md = (out / "report.md").read_text()
    rep = json.loads((out / "report.json").read_text())
    assert "### Which differences survive (builtin, 2 learning seed(s))" in md and "Merged from 2 parts" in md
    assert len(rep["success"]["builtin"]["active"]["per_seed"]) == 2
    # every pooled number of the markdown is report.json's
    for line in md.splitlines():
        m = re.match(r"\| (\w+) − (\w+) \| ([+-]\d+\.\d) ", line)
        if m and line.count("|") == 7:  # the pooled table's rows
            d = rep["differences"]["pooled"][f"{m[1]} - {m[2]}"]
            assert f"{100 * d['difference']:+.1f}" == m[3], line
    rows = [x for x in md.splitlines() if x.startswith("| active | ")]
    pooled = rep["success"]["pooled"]["active"]
    assert any(f"{100 * pooled['success_rate']:.1f} %" in x for x in rows)
    assert rep["stage_times"]["parts"][1]["part"] == "seed-1" and rep["stage_times"]["total_s"] > 0
    again = last_json(run_cli("report", "--merge", str(root / "seed-0"), str(root / "seed-1"), "--out", str(out), "--json"))
    assert again["merged"]["stages"] == r["merged"]["stages"]  # merging again into the same folder is allowed


def test_a_merged_records_folder_merges_again_with_parts_run_later(parts, tmp_path):
    """A split run across sessions: the committed records folder of the parts run so far, merged with a
    part run later, gives what merging all the parts at once gives."""
    root, _ = parts
    first = tmp_path / "first"
    run_cli("report", "--merge", str(root / "seed-0"), "--out", str(first))
    both = tmp_path / "both"
    r = last_json(run_cli("report", "--merge", str(first), str(root / "seed-1"), "--out", str(both), "--json"))
    direct = tmp_path / "direct"
    run_cli("report", "--merge", str(root / "seed-0"), str(root / "seed-1"), "--out", str(direct))
    assert [p["part"] for p in r["merged"]["parts"]] == ["seed-0", "seed-1"]
    sa, sb = json.loads((both / "stages.json").read_text()), json.loads((direct / "stages.json").read_text())
    assert sa == sb
    ja, jb = json.loads((both / "report.json").read_text()), json.loads((direct / "report.json").read_text())
    assert ja["success"] == jb["success"] and ja["differences"] == jb["differences"]
    p = run_cli("report", "--merge", str(first), str(root / "seed-0"), "--out", str(tmp_path / "again"), check=False)
    assert p.returncode == 2 and "two inputs hold the same part (seed-0)" in p.stderr


def _copy(src, dst, edit):
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("*.pt", "*.h5", "observations"))
    edit(dst)
    return dst


def test_parts_of_other_settings_or_code_or_disagreeing_stages_are_refused(parts, tmp_path):
    root, _ = parts
    s0 = root / "seed-0"

    def meta_edit(fn):
        def edit(d):
            meta = json.loads((d / "experiment.json").read_text())
            fn(meta)
            (d / "experiment.json").write_text(json.dumps(meta))
        return edit

    other_poses = _copy(root / "seed-1", tmp_path / "poses", meta_edit(lambda m: m["config"].update(poses=3)))
    other_code = _copy(root / "seed-1", tmp_path / "code", meta_edit(lambda m: m["provenance"].update(src_tree="0" * 40)))

    def damage(d):
        st = json.loads((d / "stages.json").read_text())
        st["heuristic_set_01"]["n_success"] += 1
        (d / "stages.json").write_text(json.dumps(st))

    disagreeing = _copy(root / "seed-1", tmp_path / "disagree", damage)
    cases = [((other_poses,), "run with other settings .* poses"), ((other_code,), "came from other code"),
             ((disagreeing,), "heuristic_set_01 came out differently"), ((s0,), "names a part folder twice")]
    for extra, msg in cases:
        p = run_cli("report", "--merge", str(s0), *map(str, extra), "--out", str(tmp_path / "m"), check=False)
        assert p.returncode == 2 and re.search(msg, p.stderr) and "Traceback" not in p.stderr, (msg, p.stderr)
        assert str(extra[0].name) in p.stderr or msg.startswith("names")
    assert not (tmp_path / "m").exists()  # nothing written on a refusal
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    p = run_cli("report", "--merge", str(s0), "--out", str(mine), check=False)
    assert p.returncode == 2 and "did not write" in p.stderr and (mine / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize(("args", "msg"), [
    (("--part", "seed-2"), "seed-2 names a seed past the experiment's 2"),
    (("--part", "both"), "--part must be seed-K"),
    (("--part", "seed-01"), "--part must be seed-K"),
])
def test_bad_parts_are_refused_in_one_line(tmp_path, args, msg):
    p = run_cli("experiment", "--scale", "tiny", "--seeds", "2", *args, "--out", str(tmp_path / "x"), check=False)
    assert p.returncode == 2 and msg in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not (tmp_path / "x").exists()
    p = run_cli("experiment", "--scale", "tiny", "--seeds", "1", "--part", "variance", "--out", str(tmp_path / "y"), check=False)
    assert p.returncode == 2 and "needs 2 seeds or more" in p.stderr

"""An experiment in parts (``experiment --part``), merged by ``report --merge``: the parts' shared stages
reproduce each other, the merge refuses parts of other settings or code, unfinished or dirty parts, overlapping
inputs and a target holding what it did not write (naming them), accepts parts from machines of other arithmetic,
and the merged records folder holds records only, with a report and report.json that show the same numbers. A
part run after another on one machine reuses its shared stages (``--reuse``). Also the checkpoints that name their
encoder instead of holding it."""

from __future__ import annotations

import json
import re
import shutil

import pytest

from conftest import TINY_PARTS as TINY
from conftest import last_json, run_cli

pytestmark = pytest.mark.xdist_group("parts")  # one worker builds the parts once


def merge(*folders, out, check=True):
    """``report --merge`` of test parts (made from this checkout, which may hold uncommitted changes)."""
    return run_cli("report", "--merge", *map(str, folders), "--out", str(out), "--allow-dirty", "--json", check=check)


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
    import torch  # an encoder file of the right name and format holding other weights: refused by its digest

    blob = torch.load(encoders[0], weights_only=True)
    k = next(iter(blob["state_dict"]))
    blob["state_dict"][k] = blob["state_dict"][k] + 1e-3
    torch.save(blob, tmp_path / "encoders" / encoders[0].name)
    with pytest.raises(ModelError, match="weights do not have the digest"):
        load_model(alone)


def test_merged_parts_give_one_report_with_both_seeds(parts, tmp_path):
    root, _ = parts
    out = tmp_path / "merged"
    r = last_json(merge(root / "seed-0", root / "seed-1", out=out))
    assert [p["part"] for p in r["merged"]["parts"]] == ["seed-0", "seed-1"] and not r["merged"]["differ_by_machine"]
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
    again = last_json(merge(root / "seed-0", root / "seed-1", out=out))
    assert again["merged"]["stages"] == r["merged"]["stages"]  # merging again into the same folder is allowed
    merge(root / "seed-0", out=out)  # and leaves nothing of the earlier merge
    assert not [f for f in out.rglob("*") if "_s1" in f.name] and "initial_s1" not in json.loads((out / "stages.json").read_text())
    (out / "eval" / "notes.txt").write_text("mine")
    p = merge(root / "seed-0", root / "seed-1", out=out, check=False)
    assert p.returncode == 2 and "holds eval/notes.txt, which no merge wrote" in p.stderr
    assert (out / "eval" / "notes.txt").read_text() == "mine" and (out / "report.md").is_file()


def test_a_merged_records_folder_merges_again_with_parts_run_later(parts, tmp_path):
    """A split run across sessions: the committed records folder of the parts run so far, merged with a
    part run later, gives what merging all the parts at once gives."""
    root, _ = parts
    first = tmp_path / "first"
    merge(root / "seed-0", out=first)
    both = tmp_path / "both"
    r = last_json(merge(first, root / "seed-1", out=both))
    direct = tmp_path / "direct"
    merge(root / "seed-0", root / "seed-1", out=direct)
    assert [p["part"] for p in r["merged"]["parts"]] == ["seed-0", "seed-1"]
    sa, sb = json.loads((both / "stages.json").read_text()), json.loads((direct / "stages.json").read_text())
    assert sa == sb
    ja, jb = json.loads((both / "report.json").read_text()), json.loads((direct / "report.json").read_text())
    assert ja["success"] == jb["success"] and ja["differences"] == jb["differences"]
    p = merge(first, root / "seed-0", out=tmp_path / "again", check=False)
    assert p.returncode == 2 and "both hold seed-0" in p.stderr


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

    def unfinish(d):  # a part stopped before its label-efficiency stages
        st = json.loads((d / "stages.json").read_text())
        st = {k: v for k, v in st.items() if k != "finished" and not k.startswith("label_")}
        (d / "stages.json").write_text(json.dumps(st))

    def whole(d):  # the whole experiment in one folder: it holds seed 0 too
        meta_edit(lambda m: m["config"].update(part=None))(d)

    disagreeing = _copy(root / "seed-1", tmp_path / "disagree", damage)
    unfinished = _copy(root / "seed-1", tmp_path / "unfinished", unfinish)
    overlapping = _copy(root / "seed-1", tmp_path / "whole", whole)
    cases = [((other_poses,), "run with other settings .* poses"), ((other_code,), "came from other code"),
             ((disagreeing,), "heuristic_set_01 came out differently .* on machines of the same arithmetic"),
             ((s0,), "names a part folder twice"), ((unfinished,), "unfinished .* run its activegrasp experiment command again"),
             ((overlapping,), "both hold seed-0")]
    for extra, msg in cases:
        p = merge(s0, *extra, out=tmp_path / "m", check=False)
        assert p.returncode == 2 and re.search(msg, p.stderr) and "Traceback" not in p.stderr, (msg, p.stderr)
        assert str(extra[0].name) in p.stderr or msg.startswith("names")
    assert not (tmp_path / "m").exists()  # nothing written on a refusal
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    p = merge(s0, out=mine, check=False)
    assert p.returncode == 2 and "did not write" in p.stderr and (mine / "notes.txt").read_text() == "mine"


def test_a_part_from_a_dirty_tree_is_refused(parts, tmp_path):
    """A part whose stages ran from uncommitted changes is refused (a merge of work in progress needs --allow-dirty,
    and the report then marks the part dirty), and so is a merge that holds one."""
    root, _ = parts

    def said(dirty):  # what a part's records say of its tree
        def edit(d):
            meta = json.loads((d / "experiment.json").read_text())
            meta["provenance"]["git_dirty"] = dirty
            (d / "experiment.json").write_text(json.dumps(meta))
            st = json.loads((d / "stages.json").read_text())
            for rec in st.values():
                if "code" in rec:
                    rec["code"]["dirty"] = dirty
            (d / "stages.json").write_text(json.dumps(st))
        return edit

    # this checkout may be dirty itself: the copies say clean
    clean0, clean1 = (_copy(root / p, tmp_path / f"clean{p}", said(False)) for p in ("seed-0", "seed-1"))
    d1 = _copy(clean1, tmp_path / "dirty1", said(True))
    p = run_cli("report", "--merge", str(clean0), str(d1), "--out", str(tmp_path / "m"), check=False)
    assert p.returncode == 2 and "uncommitted changes" in p.stderr and "dirty1" in p.stderr
    run_cli("report", "--merge", str(clean0), str(clean1), "--out", str(tmp_path / "ok"))  # clean parts merge without the flag
    wip = tmp_path / "wip"
    merge(clean0, d1, out=wip)
    assert "(dirty)" in (wip / "report.md").read_text()
    p = run_cli("report", "--merge", str(wip), "--out", str(tmp_path / "m2"), check=False)
    assert p.returncode == 2 and "uncommitted changes" in p.stderr


def test_a_part_reuses_the_shared_stages_of_an_earlier_part(parts):
    """A second part on the same machine copies the heuristic data, the heuristic evaluations and the seed-0 initial
    model of the first instead of rebuilding them, and gives what the part that rebuilt them gave."""
    root, out = parts
    reused, own = out["reused"]["stages"], out["seed-1"]["stages"]
    shared = [k for k in reused if k.startswith("heuristic_set_") or k.startswith("eval_") and k.endswith("_heuristic")] + ["initial_s0"]
    # the records name the folder they came from and their files relative to their own folder (they travel)
    assert len(shared) > 5 and all(reused[k]["reused_from"] == "../seed-0" for k in shared)
    assert all("reused_from" not in v for k, v in reused.items() if k not in shared)
    assert reused["heuristic_set_00"]["path"] == "heuristic/set_00.h5"
    for k, v in own.items():
        if v.get("kind") == "eval":
            assert (reused[k]["successes"], reused[k]["n"]) == (v["successes"], v["n"]), k
    assert reused["initial_s1"]["encoder"] == own["initial_s1"]["encoder"]
    p = run_cli(*TINY, "--part", "seed-1", "--reuse", str(root / "seed-0"), "--poses", "2", "--out", str(root / "x"), check=False)
    assert p.returncode == 2 and "--reuse" in p.stderr and "poses" in p.stderr and not (root / "x").exists()


def test_parts_from_machines_of_other_arithmetic_merge(parts, tmp_path):
    """seed-1 run with torch's portable kernels rebuilds seed 0's encoder with other last bits: the merge takes it
    (seed 0's own model stands, the difference is named); where the heuristic evaluations differ too, each part's
    is paired with its own seed and the report says so."""
    root, out = parts
    assert out["other"]["stages"]["initial_s0"]["machine"] != out["seed-0"]["stages"]["initial_s0"]["machine"]
    m = last_json(merge(root / "seed-0", root / "other", out=tmp_path / "m"))["merged"]
    if out["other"]["stages"]["initial_s0"]["encoder"] != out["seed-0"]["stages"]["initial_s0"]["encoder"]:
        assert "initial_s0" in m["differ_by_machine"]
    st = json.loads((tmp_path / "m" / "stages.json").read_text())
    assert st["initial_s0"]["encoder"] == out["seed-0"]["stages"]["initial_s0"]["encoder"]

    def other_heuristic(d):  # another machine whose simulation gave one more heuristic success on the novel set
        st = json.loads((d / "stages.json").read_text())
        st["eval_novel_heuristic"]["successes"] += 1
        (d / "stages.json").write_text(json.dumps(st))
        f = d / "eval" / "novel" / "heuristic.json"
        r = json.loads(f.read_text())
        r["scenes"][0]["success"] = not r["scenes"][0]["success"]
        f.write_text(json.dumps(r))

    moved = _copy(root / "other", tmp_path / "moved", other_heuristic)
    m = last_json(merge(root / "seed-0", moved, out=tmp_path / "m2"))["merged"]
    assert m["heuristic_per_seed"] and "eval_novel_heuristic" in m["differ_by_machine"]
    st = json.loads((tmp_path / "m2" / "stages.json").read_text())
    assert {"eval_novel_heuristic_s0", "eval_novel_heuristic_s1", "eval_builtin_heuristic_s1"} <= set(st)
    assert "eval_novel_heuristic" not in st
    h1 = json.loads((tmp_path / "m2" / "eval" / "novel" / "heuristic_s1.json").read_text())
    assert h1["scenes"][0]["success"] != json.loads((root / "seed-0" / "eval" / "novel" / "heuristic.json").read_text())["scenes"][0]["success"]
    md = (tmp_path / "m2" / "report.md").read_text()
    assert "The heuristic has one run per part" in md and "came out differently on the parts' machines" in md
    rep = json.loads((tmp_path / "m2" / "report.json").read_text())
    assert len(rep["success"]["novel"]["heuristic"]["per_seed"]) == 2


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


@pytest.mark.slow  # 2.5 minutes (four tiny parts and a Ray cluster): `make test-all`
def test_ray_runs_the_parts_side_by_side_on_two_nodes(tmp_path):
    """`experiment --parts seed-0,seed-1 --backend ray` on a local Ray cluster of two one-CPU nodes started here: the
    parts run at once, one on each node, and their merge gives the report.json of the same parts run one after the
    other in this process."""
    import socket

    pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    args = ("experiment", "--scale", "tiny", "--seeds", "2", "--quiet", "--json", "--parts", "seed-0,seed-1")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "gcs_server_port": port, "include_dashboard": False})
    try:
        cluster.add_node(num_cpus=1)
        side = last_json(run_cli(*args, "--backend", "ray", "--ray-address", cluster.address, "--out", str(tmp_path / "ray")))
    finally:
        cluster.shutdown()
    seq = last_json(run_cli(*args, "--out", str(tmp_path / "local")))
    a, b = side["parts"]
    assert len({a["node"], b["node"]}) == 2 and a["pid"] != b["pid"]
    assert abs(a["finished_at"] - b["finished_at"]) < min(a["wall_time_s"], b["wall_time_s"])  # at once, not in turn
    assert seq["parts"][0]["node"] is None and not side["merged"]["differ_by_machine"]
    ja = json.loads((tmp_path / "ray" / "merged" / "report.json").read_text())
    jb = json.loads((tmp_path / "local" / "merged" / "report.json").read_text())
    assert ja["success"] == jb["success"] and ja["differences"] == jb["differences"]
    st = json.loads((tmp_path / "local" / "seed-1" / "stages.json").read_text())
    assert "reused_from" in st["heuristic_set_00"] and "reused_from" not in st["initial_s1"]  # in turn: seed-0's shared stages reused

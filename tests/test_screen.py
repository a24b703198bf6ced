"""The screen (``activegrasp screen``): a variant's active run, fresh fit and evaluations over the seed parts of a
tiny experiment, its table against the parts' passive models, a resume that redoes nothing, and inputs refused in
one line with nothing written."""

from __future__ import annotations

import json
import shutil

import pytest

from conftest import last_json, run_cli

pytestmark = pytest.mark.xdist_group("parts")  # beside test_parts: the same worker builds the tiny parts once


@pytest.fixture(scope="module")
def seed_parts(parts):
    """seed-0 and seed-1 (run after it, reusing its shared stages) of the tiny experiment of conftest."""
    root, _ = parts
    return root


@pytest.fixture(scope="module")
def screen(seed_parts, tmp_path_factory):
    out = tmp_path_factory.mktemp("screen") / "s"
    r = last_json(run_cli("screen", str(seed_parts / "seed-0"), str(seed_parts / "reused"), "--variants", "uncertainty",
                          "--out", str(out), "--workers", "2", "--quiet", "--json"))
    return out, r


def test_a_variant_is_screened_on_every_seed_against_the_parts_passive_models(screen, seed_parts):
    out, r = screen
    rows = r["summary"]["variants"]
    assert rows["default"]["seeds"] == rows["uncertainty"]["seeds"] == [0, 1]
    assert rows["bald"]["seeds"] == []  # not asked for
    stages = json.loads((out / "stages.json").read_text())
    for k in (0, 1):
        assert f"s{k}/default/fresh" in stages and f"s{k}/default/active" not in stages  # the part's own run, fitted afresh
        for name in ("active", "fresh", "eval/novel/online", "eval/builtin/fresh", "eval/novel/online_n6"):
            assert f"s{k}/uncertainty/{name}" in stages, name
        assert f"s{k}/uncertainty/control" not in stages  # the updates are the default's: so is the control
        for name in ("default/fresh_n6", "default/fresh_n12", "uncertainty/fresh_n12", "default/eval/novel/fresh_n6"):
            assert f"s{k}/{name}" in stages, name
        assert all(v["code"]["src_tree"] and v["machine"] for key, v in stages.items() if key.startswith(f"s{k}/"))
    arms = stages["s0/uncertainty/active"]["arms"]
    n = sum(a["pulls"] for a in arms.values())
    assert n and arms["max_uncertainty"]["pulls"] == n  # max uncertainty alone, in place of the recipe's mixture
    row = rows["uncertainty"]
    counts = r["summary"]["label_counts"]
    assert counts == [6, 12, 18]
    for name in ("online - passive_n6", "online - passive_n18", "fresh - passive_n6", "fresh - passive_n12", "fresh - passive_n18",
                 "online - control", "control - initial",
                 "online - default", "fresh - default fresh"):
        d = row["differences"][name]
        assert d["n_seeds"] == 2 and d["n_objects"] > 2 and d["ci95"][0] <= d["difference"] <= d["ci95"][1], name
    # the default's control is the part's, and so this variant's (its updates are the default's)
    assert row["differences"]["control - initial"] == rows["default"]["differences"]["control - initial"]
    assert set(row["per_seed"]) == {"0", "1"} and all(v["initial"]["n_scenes"] > 0 for v in row["per_seed"].values())
    cal = row["calibration"]
    assert 0 <= cal["online"]["predicted"] <= 1 and cal["online"]["gap"] == pytest.approx(cal["online"]["predicted"] - cal["online"]["achieved"])
    md = (out / "summary.md").read_text()
    assert "| uncertainty | 0,1 |" in md and "| bald | not run |" in md and "| ensemble | not run |" in md
    assert "| fallback |" not in md and "| uncertainty+success |" not in md  # the recipe's own: no change, no row
    goals = r["summary"]["targets"]
    assert len(goals) == 7 and "n18 >= +5, above 0" in goals
    for m in ("online", "fresh"):
        assert set(row["targets"][m]) == set(goals) and all(v in (True, False, None) for v in row["targets"][m].values())
        assert f"| uncertainty | {m} |" in md
    assert row["targets"]["fresh"]["control - initial above -3"] is True  # a fresh fit's control is the initial model
    # the fit after n queries: what the run had asked by then, in query order
    from activegrasp.training import load_grasp_data

    first = load_grasp_data([str(out / "s1" / "uncertainty" / "queries_n6.h5")])
    run = load_grasp_data([str(out / "s1" / "uncertainty" / "active" / "active.h5")])
    assert len(first.labels) == 6 and (first.configs == run.configs[:6]).all() and (first.labels == run.labels[:6]).all()


def test_the_screen_run_again_redoes_nothing(screen, seed_parts, tmp_path):
    out, r = screen
    before = (out / "stages.json").read_text()
    again = last_json(run_cli("screen", str(seed_parts / "seed-0"), str(seed_parts / "reused"), "--variants", "uncertainty",
                              "--out", str(out), "--quiet", "--json"))
    assert (out / "stages.json").read_text() == before
    assert again["summary"]["variants"] == json.loads(json.dumps(r["summary"]["variants"]))
    only = last_json(run_cli("screen", str(seed_parts / "seed-0"), str(seed_parts / "reused"), "--out", str(out), "--summary-only",
                             "--quiet", "--json"))
    assert only["summary"]["variants"] == again["summary"]["variants"]
    p = run_cli("screen", str(seed_parts / "seed-0"), "--out", str(out), "--summary-only", check=False)
    assert p.returncode == 2 and "seeds 1 too" in p.stderr
    # records only: the screen's outcomes (not its evaluations, models or datasets) and the parts merged into a
    # records folder, as both are checked in, give the same table
    kept = tmp_path / "records"
    shutil.copytree(out, kept, ignore=lambda d, names: [n for n in names if n.endswith((".pt", ".h5")) or
                                                        (n.endswith(".json") and not n.endswith(".outcomes.json") and "/eval/" in f"{d}/")])
    assert not list(kept.rglob("eval/*/online.json")) and list(kept.rglob("eval/*/online.outcomes.json"))
    merged = tmp_path / "merged"
    run_cli("report", "--merge", str(seed_parts / "seed-0"), str(seed_parts / "reused"), "--out", str(merged), "--allow-dirty")
    records = last_json(run_cli("screen", str(merged), "--out", str(kept), "--summary-only", "--quiet", "--json"))
    assert records["summary"]["variants"] == only["summary"]["variants"]


def test_a_seeds_records_are_read_from_the_part_the_screen_ran_it_on(screen, seed_parts, tmp_path):
    """Records of another part of the same seed (another machine's run, say) are not the screen's: where several
    folders hold a seed, the one with the screen's encoder is read, whatever their order; another part's alone is refused."""
    out, r = screen
    other = tmp_path / "other"
    shutil.copytree(seed_parts / "reused", other, ignore=shutil.ignore_patterns("*.h5", "*.pt", "observations*"))
    stages = json.loads((other / "stages.json").read_text())
    stages["initial_s1"]["encoder"] = "0" * 32
    (other / "stages.json").write_text(json.dumps(stages))
    want = json.loads(json.dumps(r["summary"]["variants"]))
    for order in ((other, seed_parts / "reused"), (seed_parts / "reused", other)):
        got = last_json(run_cli("screen", str(seed_parts / "seed-0"), *map(str, order), "--out", str(out), "--summary-only",
                                "--quiet", "--json"))
        assert got["summary"]["variants"] == want
    before = (out / "summary.json").read_text()
    p = run_cli("screen", str(seed_parts / "seed-0"), str(other), "--out", str(out), "--summary-only", check=False)
    assert p.returncode == 2 and "of another part than the screen ran seed 1 on" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and (out / "summary.json").read_text() == before


def test_fresh_fits_on_fewer_seeds_than_the_parts_are_pooled_over_those_seeds(screen, seed_parts, tmp_path):
    """The default's row reads every part's own run; a screen that has fitted afresh only some of those seeds so far
    pools the fresh fit's comparisons over those, and says on how many."""
    out, _ = screen
    part = tmp_path / "s"
    shutil.copytree(out, part)
    for f in (part / "s1" / "default" / "eval").rglob("fresh.*"):
        f.unlink()
    r = last_json(run_cli("screen", str(seed_parts / "seed-0"), str(seed_parts / "reused"), "--out", str(part),
                          "--summary-only", "--quiet", "--json"))
    row = r["summary"]["variants"]["default"]
    assert row["seeds"] == [0, 1] and row["differences"]["online - passive_n18"]["n_seeds"] == 2
    assert row["differences"]["fresh - passive_n18"]["n_seeds"] == row["differences"]["fresh - initial"]["n_seeds"] == 1
    assert row["success"]["fresh"]["n_scenes"] < row["success"]["online"]["n_scenes"] and row["calibration"]["fresh"]
    assert r["summary"]["variants"]["uncertainty"]["differences"]["fresh - default fresh"]["n_seeds"] == 1
    assert "(1 seed)" in (part / "summary.md").read_text().split("| default |")[1].splitlines()[0]


def test_a_seed_whose_part_is_gone_is_read_from_the_records_given(screen, seed_parts, tmp_path):
    """A later session runs one seed; the folders the other seeds ran from are gone: refused before anything runs,
    then accepted with those seeds' records (a part's records copied, as checked in) given beside the part it runs."""
    out, r = screen
    moved = tmp_path / "s"
    shutil.copytree(out, moved)
    meta = json.loads((moved / "screen.json").read_text())
    meta["parts"]["1"] = str(tmp_path / "gone")
    (moved / "screen.json").write_text(json.dumps(meta))
    before = (moved / "stages.json").read_text()
    args = ("--variants", "uncertainty", "--seeds", "0", "--out", str(moved), "--quiet")
    p = run_cli("screen", str(seed_parts / "seed-0"), *args, check=False)
    assert p.returncode == 2 and "seed 1, whose part was read from" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert (moved / "stages.json").read_text() == before
    records = tmp_path / "records_s1"
    shutil.copytree(seed_parts / "reused", records, ignore=shutil.ignore_patterns("*.h5", "*.pt", "observations*"))
    again = last_json(run_cli("screen", str(seed_parts / "seed-0"), str(records), *args, "--json"))
    assert (moved / "stages.json").read_text() == before
    assert again["summary"]["variants"] == json.loads(json.dumps(r["summary"]["variants"]))


def test_bad_screens_are_refused_in_one_line_and_write_nothing(seed_parts, tmp_path):
    p0, p1 = str(seed_parts / "seed-0"), str(seed_parts / "reused")
    unfinished = tmp_path / "unfinished"
    shutil.copytree(seed_parts / "reused", unfinished, ignore=shutil.ignore_patterns("*.h5", "*.pt", "observations*"))
    st = json.loads((unfinished / "stages.json").read_text())
    st.pop("finished")
    (unfinished / "stages.json").write_text(json.dumps(st))
    other = tmp_path / "other"
    shutil.copytree(seed_parts / "reused", other, ignore=shutil.ignore_patterns("*.h5", "*.pt", "observations*"))
    meta = json.loads((other / "experiment.json").read_text())
    meta["config"]["seed"] = 9
    (other / "experiment.json").write_text(json.dumps(meta))
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    cases = [
        ((p0, "--variants", "bald,nope"), "--variants names nope"),
        ((p0, "--seeds", "0,0"), "--seeds"),
        ((p0, "--seeds", "3"), "no part of that seed"),
        ((p0, p0), "both seed 0"),
        ((p0, str(unfinished)), "unfinished"),
        ((p0, str(other)), "another experiment (differs in: seed)"),
        ((str(seed_parts),), "experiment.json"),
    ]
    for args, msg in cases:
        out = tmp_path / "s"
        p = run_cli("screen", *args, "--out", str(out), check=False)
        assert p.returncode == 2 and msg in p.stderr and len(p.stderr.strip().splitlines()) == 1, (args, p.stderr)
        assert not out.exists(), args
    p = run_cli("screen", p0, p1, "--out", str(foreign), check=False)
    assert p.returncode == 2 and "did not write" in p.stderr and sorted(x.name for x in foreign.iterdir()) == ["notes.txt"]


def test_a_variant_far_under_the_default_after_two_seeds_stops(tmp_path, monkeypatch):
    """More than 5 points under the default over two finished seeds: not run on the next (a seed begun is finished)."""
    from activegrasp.experiment import screen, screen_summary

    monkeypatch.setattr(screen_summary, "variant_seeds", lambda out, name, parts=None: [0, 1])
    monkeypatch.setattr(screen_summary, "online_minus_default", lambda out, name, seeds, parts=None: -0.06)
    assert screen._stopped(tmp_path, "bald", 2) == [0, 1]
    assert screen._stopped(tmp_path, "bald", 1) is None  # one other seed only
    monkeypatch.setattr(screen_summary, "online_minus_default", lambda out, name, seeds, parts=None: -0.04)
    assert screen._stopped(tmp_path, "bald", 2) is None
    monkeypatch.setattr(screen_summary, "online_minus_default", lambda out, name, seeds, parts=None: -0.06)
    (tmp_path / "stages.json").write_text(json.dumps({"s2/bald/active": {}}))
    assert screen._stopped(tmp_path, "bald", 2) is None


def test_the_targets_read_the_lower_bounds_and_name_the_rows_on_fewer_seeds():
    from activegrasp.experiment.screen_summary import _targets

    def d(diff, lo, n_seeds=2):
        return {"difference": diff, "ci95": [lo, lo + 0.1], "n_seeds": n_seeds}

    row = {"seeds": [0, 1], "per_seed": {"0": {"queries": {"infeasible_share": 0.01}}, "1": {"queries": {"infeasible_share": 0.03}}},
           "calibration": {"online": {"gap": 0.10}, "fresh": {"gap": -0.02}, "initial": {"gap": -0.03}},
           "differences": {"online - passive_n8": d(0.06, 0.01), "online - passive_n2": d(0.03, -0.01), "online - passive_n4": d(0.02, 0.001),
                           "fresh - passive_n8": d(0.04, 0.01), "fresh - passive_n2": d(0.05, 0.02, n_seeds=1),
                           "control - initial": d(-0.01, -0.04), "online - control": d(0.05, 0.01), "fresh - initial": None}}
    t = _targets(row, [2, 4, 6, 8])
    assert list(t["online"].values()) == [True, False, True, False, True, False, True]
    assert list(t["fresh"].values()) == [False, True, None, True, None, True, True]  # +4 is under +5; no n4 fit
    assert t["on_fewer_seeds"] == {"online": [], "fresh": ["n2 above 0"]}


def test_a_judged_variant_queries_every_training_object_but_the_judges(seed_parts):
    from activegrasp.experiment.runner import _Experiment
    from activegrasp.experiment.screen import Part, _query_objects
    from activegrasp.experiment.screen_variants import VARIANTS
    from activegrasp.models import load_model
    from activegrasp.runtime import Runtime

    part = Part(seed_parts / "seed-0")
    exp = _Experiment(part.config(), part.root, Runtime(1).resolved())
    initial = exp.layout.model("initial", 0)
    held = set(load_model(initial)[1]["config"]["heldout_objects_resolved"])
    objects = _query_objects(exp, initial, VARIANTS["judged"])["objects"]
    assert held and set(objects) == set(exp.train_objects) - held
    assert _query_objects(exp, initial, VARIANTS["uncertainty"]) == {}
    acfg = exp.active_config(0, recipe_changes={"judge_scenes": 16}, objects=objects)
    assert acfg.objects == objects and acfg.recipe_settings.judge_scenes == 16


def test_a_judged_runs_curve_is_in_the_table(screen, seed_parts, tmp_path):
    """The judge's per-round success (updates.jsonl of a judged run) reaches summary.json and summary.md."""
    from activegrasp.experiment.screen_summary import write_summary

    out = tmp_path / "s"
    shutil.copytree(screen[0], out)
    f = out / "s0" / "uncertainty" / "active" / "updates.jsonl"
    lines = [json.loads(x) for x in f.read_text().splitlines()]
    full = [x for x in lines if x["update"] == "full"]
    assert full
    for i, x in enumerate(full):
        x.update({"judge_success": 0.25 * (i % 2), "clf_kept_epoch": -1 if i == 0 else 3})
    f.write_text("".join(json.dumps(x) + "\n" for x in lines))
    res = write_summary(out, {0: seed_parts / "seed-0", 1: seed_parts / "reused"})  # (the copy's parts are not beside it)
    facts = res["variants"]["uncertainty"]["per_seed"]["0"]["queries"]
    assert facts["judge_success"] == [0.25 * (i % 2) for i in range(len(full))]
    assert "judge_success" not in res["variants"]["uncertainty"]["per_seed"]["1"]["queries"]
    assert "- uncertainty, seed 0:" in (out / "summary.md").read_text()
    assert f"1 of {len(full)} full updates kept their start" in (out / "summary.md").read_text()


@pytest.mark.slow  # 34 s of the default run's 685 (over its 10 minutes); random priors' own tests are in test_ensemble.py
def test_a_variant_with_training_changes_starts_from_an_initial_model_of_its_own(screen, seed_parts, tmp_path):
    """random-prior: the part's initial model refitted with random prior networks (the part's encoder, data and
    settings), its active run and control from it, its initial model evaluated and compared with the part's."""
    import torch

    from activegrasp.experiment.screen_variants import RANDOM_PRIOR_SCALE
    from activegrasp.models import load_model

    out = tmp_path / "s"
    shutil.copytree(screen[0], out)
    r = last_json(run_cli("screen", str(seed_parts / "seed-0"), str(seed_parts / "reused"), "--variants", "random-prior",
                          "--seeds", "0", "--out", str(out), "--workers", "2", "--quiet", "--json"))
    stages = json.loads((out / "stages.json").read_text())
    for name in ("initial", "active", "control", "fresh", "eval/novel/initial", "eval/builtin/control"):
        assert f"s0/random-prior/{name}" in stages, name
    assert not any(k.startswith("s1/random-prior/") for k in stages)
    own, info = load_model(out / "s0" / "random-prior" / "initial.pt")
    part, part_info = load_model(seed_parts / "seed-0" / "models" / "initial_s0.pt")
    assert own.random_prior_scale == RANDOM_PRIOR_SCALE and part.random_prior_scale == 0.0
    assert info["encoder"] == part_info["encoder"]  # refitted on the part's frozen encoder
    for run in ("active", "control"):  # both carry the prior networks through their updates, unchanged
        final, _ = load_model(out / "s0" / "random-prior" / run / "final.pt")
        assert final.random_prior_scale == RANDOM_PRIOR_SCALE
        assert all(torch.equal(v, own.state_dict()[k]) for k, v in final.state_dict().items() if "random_prior" in k)
    row = r["summary"]["variants"]["random-prior"]
    assert row["seeds"] == [0]
    d = row["differences"]
    assert d["initial - part initial"]["n_seeds"] == 1 and d["control - initial"] != \
        r["summary"]["variants"]["default"]["differences"]["control - initial"]
    assert "Variants from an initial model of their own" in (out / "summary.md").read_text()


def test_a_variant_is_a_change_of_the_parts_recipe():
    """On parts of ensemble the former default is no variant; on parts of ensemble-uncertainty (the screen's choice)
    the variants it already holds are none, the ensemble recipe is one; naming a variant that changes nothing is refused."""
    from activegrasp.errors import InputError
    from activegrasp.experiment.screen_variants import VARIANTS, changing

    on_ensemble = changing("ensemble", None)
    assert on_ensemble[0] == "default" and "ensemble" not in on_ensemble and "uncertainty+success+fallback" in on_ensemble
    assert set(on_ensemble) == set(VARIANTS) - {"ensemble"}
    on_chosen = changing("ensemble-uncertainty", None)
    assert {"ensemble", "uncertainty", "bald", "random-prior", "judged"} <= set(on_chosen)
    assert not {"fallback", "uncertainty+success", "uncertainty+success+fallback"} & set(on_chosen)
    assert "uncertainty+success+fallback+random-prior" in on_chosen  # its random priors are a change
    assert changing("ensemble-uncertainty", ("default", "ensemble")) == ("default", "ensemble")
    with pytest.raises(InputError, match="fallback change nothing of the parts' recipe ensemble-uncertainty"):
        changing("ensemble-uncertainty", ("default", "fallback"))

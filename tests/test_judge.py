"""Full updates judged on the planner's own grasps in held-out scenes (the recipe's ``judge_scenes``): which rounds
are judged and on what, the model selection the judge drives, a resume, the refusals. Fake oracle: no physics."""

import json

import numpy as np
import pytest

import activegrasp.active.journal as journal
from activegrasp.active import run_active
from activegrasp.active.recipes import recipe
from activegrasp.errors import ParameterError
from test_active import FakeOracle, _same_run
from test_active_recipes import _cfg, _updates


def _judge_lines(run_dir):
    return [json.loads(x) for x in (run_dir / "judge.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def judged_run(tiny_model, tiny_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("judge") / "run"
    oracle = FakeOracle()
    run_active(_cfg(recipe_changes={"judge_scenes": 3}), tiny_model[0], [str(tiny_dataset)], out, oracle, quiet=True)
    return out, oracle


def test_the_planner_is_judged_on_held_out_scenes_before_each_full_update(judged_run):
    out, oracle = judged_run
    lines = _judge_lines(out)
    assert [(x["round"], x["scene"]) for x in lines] == [(1, 0), (1, 1), (1, 2), (3, 0), (3, 1), (3, 2)]
    assert {x["object"] for x in lines} == {"jar_00"}  # the tiny model's held-out object, never queried
    assert oracle.observed == 4 * 4 + 6  # the queries' scenes and the judge's
    executed = [x for x in lines if x["feasible"]]
    assert executed and all(len(x["q"]) == 14 and len(x["obj"]) == 103 and 0 <= x["p_success"] <= 1 for x in executed)
    ups = _updates(out)
    for u in ups:
        if u["update"] == "full":
            n = sum(1 for x in lines if x["round"] <= u["round"] and x["feasible"])
            assert u["judge_set"] == n and u["judge_scenes"] == 3
            assert u["judge_success"] == pytest.approx(np.mean([x["label"] for x in lines if x["round"] == u["round"]]))
            if n:  # the kept classifier is the best the judge saw, the start included
                assert u["judge_loss_after"] <= u["judge_loss_before"] + 1e-6
                assert -1 <= u["clf_kept_epoch"] < 30
        else:
            assert "judge_set" not in u and "judge_loss_before" not in u


@pytest.mark.parametrize("agrees", [False, True])
def test_the_full_update_keeps_the_classifier_the_judge_prefers(agrees, tiny_model, tiny_dataset):
    """Judged on the training grasps with every label flipped, the update keeps the weights it started from (each
    epoch fits the labels better, so the judge worse); judged on the labels themselves, a later epoch. The prior is
    not judged: it trains either way."""
    import torch

    from activegrasp.active.updates import _Features, _probe, _splits, _update_round
    from activegrasp.models import load_model
    from activegrasp.training.data import load_grasp_data

    model, info = load_model(tiny_model[0])
    heur, held = _splits(load_grasp_data([str(tiny_dataset)]), info, _Features(model))
    cfg = _cfg(recipe_changes={"judge_scenes": 3})
    empty = (heur[0][:0], heur[1][:0], heur[2][:0])
    judge = (heur[0], heur[1] if agrees else 1 - heur[1], heur[2])
    start = {k: v.clone() for k, v in model.state_dict().items()}
    entry = _update_round(model, 1, True, cfg, "success", torch.device("cpu"), _probe(cfg, heur[0], heur[2]), empty, empty,
                          heur, held, judge)
    clf = [k for k in start if k.startswith("classifier.")]
    if agrees:
        assert entry["clf_kept_epoch"] >= 0 and entry["judge_loss_after"] < entry["judge_loss_before"]
        assert not all(torch.equal(start[k], model.state_dict()[k]) for k in clf)
    else:
        assert entry["clf_kept_epoch"] == -1 and entry["judge_loss_after"] == entry["judge_loss_before"]
        assert all(torch.equal(start[k], model.state_dict()[k]) for k in clf)
    assert entry["prior_kept_epoch"] == -1 and not torch.equal(start["prior.mean.weight"], model.state_dict()["prior.mean.weight"])


def test_a_judged_run_killed_after_its_judge_resumes_to_the_same_run(judged_run, tiny_model, tiny_dataset, tmp_path, monkeypatch):
    """Killed between the judge's labels and the full update: the judged round is kept, not judged again."""
    ref, _ = judged_run
    real = journal._update_round
    calls = {"n": 0}

    def dies(*a, **kw):
        calls["n"] += 1
        if calls["n"] == 2:  # round 1's, the first full update: its judge has written its lines
            raise KeyboardInterrupt
        return real(*a, **kw)

    cut = tmp_path / "cut"
    monkeypatch.setattr(journal, "_update_round", dies)
    with pytest.raises(KeyboardInterrupt):
        run_active(_cfg(recipe_changes={"judge_scenes": 3}), tiny_model[0], [str(tiny_dataset)], cut, FakeOracle(), quiet=True)
    assert len(_judge_lines(cut)) == 3
    monkeypatch.setattr(journal, "_update_round", real)
    oracle = FakeOracle()
    run_active(_cfg(recipe_changes={"judge_scenes": 3}), tiny_model[0], [str(tiny_dataset)], cut, oracle, quiet=True)
    assert oracle.observed == 2 * 4 + 3  # rounds 2-3's queries and round 3's judge only
    _same_run(ref, cut)
    assert _judge_lines(ref) == _judge_lines(cut) and _updates(ref) == _updates(cut)


def test_a_torn_judge_round_is_judged_again(judged_run, tiny_model, tiny_dataset, tmp_path):
    import shutil

    ref, _ = judged_run
    cut = tmp_path / "cut"
    shutil.copytree(ref, cut)
    lines = (cut / "judge.jsonl").read_text().splitlines()
    (cut / "judge.jsonl").write_text("\n".join(lines[:4]) + "\n" + lines[4][:20])  # round 3's judge cut after one scene
    for f in ("final.pt",):
        (cut / f).unlink()
    (cut / "checkpoints" / "round_0004.pt").unlink()
    run_active(_cfg(recipe_changes={"judge_scenes": 3}), tiny_model[0], [str(tiny_dataset)], cut, FakeOracle(), quiet=True)
    assert _judge_lines(cut) == _judge_lines(ref)
    _same_run(ref, cut)


def test_the_judge_refuses_what_it_cannot_judge(tiny_model, tiny_dataset, tmp_path):
    with pytest.raises(ParameterError, match="judge_scenes"):
        recipe("paper", {"judge_scenes": 4})  # constant full updates: no epochs to choose from
    with pytest.raises(ParameterError, match="judge_scenes"):
        recipe("ensemble", {"judge_scenes": -1})
    with pytest.raises(ParameterError, match="held-out objects"):  # the queries would visit the judge's objects
        run_active(_cfg(objects=("a", "jar_00"), recipe_changes={"judge_scenes": 2}), tiny_model[0], [str(tiny_dataset)],
                   tmp_path / "x", FakeOracle(), quiet=True)
    assert not (tmp_path / "x").exists()  # refused before the run folder is made

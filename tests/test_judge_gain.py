"""The bandit paid by each label's first-order gain on the judge set (the recipe's ``reward = "judge-gain"``): the gain's
sign, the ranks, the rewards a run pays checked against the gains recomputed from its checkpoints, a resume from a
round half stored. Fake oracle: no physics."""

import json

import numpy as np
import pytest
import torch

from activegrasp.active import run_active
from activegrasp.active.judge_gain import label_gains, rank_rewards
from activegrasp.active.recipes import recipe
from activegrasp.data.store import GraspStore
from activegrasp.errors import ParameterError
from activegrasp.models import load_model
from test_active import FakeOracle, _same_run
from test_active_recipes import _cfg, _rows

GAIN = {"judge_scenes": 3, "reward": "judge-gain"}


@pytest.fixture(scope="module")
def gain_run(tiny_model, tiny_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("gain") / "run"
    run_active(_cfg(recipe_changes=GAIN), tiny_model[0], [str(tiny_dataset)], out, FakeOracle(), quiet=True)
    return out


def _grasps(model, n=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    obj = torch.randn(1, 103, generator=g)
    return model.sample_prior(obj, n, g).reshape(n, -1).double().numpy(), obj.expand(n, -1).clone()


def test_a_label_the_judge_agrees_with_gains_and_its_opposite_loses(tiny_model):
    """Judged on one grasp, that grasp with the judge's label lowers the judge loss to first order and with the flipped
    label raises it, whatever the weights: the gradient of a grasp's log-loss is (p - y) times its logit's."""
    model, _ = load_model(tiny_model[0])
    q, obj = _grasps(model)
    for y in (0, 1):
        gains = label_gains(model, (q[:1], np.array([y]), obj[:1]), (q[[0, 0]], np.array([y, 1 - y]), obj[:2]))
        assert gains.shape == (2,) and gains[0] > 0 > gains[1]
    assert all(p.requires_grad for p in model.classifier.parameters())  # left as it was found
    assert label_gains(model, (q, np.ones(4), obj), (q[:0], np.ones(0), obj[:0])).shape == (0,)


def test_rewards_are_ranks_among_the_rounds_labels():
    s = np.array([0.3, -2.0, 5.0, 0.3, 9.0])
    assert rank_rewards(s, np.array([1, 1, 1, 1, 0], bool)).tolist() == [0.5, 0.0, 1.0, 0.5, 0.0]
    assert rank_rewards(s, np.array([0, 0, 1, 0, 0], bool)).tolist() == [0, 0, 0.5, 0, 0]
    assert rank_rewards(s, np.zeros(5, bool)).tolist() == [0.0] * 5


def test_a_run_pays_each_label_its_rank_by_the_gain_on_the_judge_set(gain_run, tiny_model):
    """Recomputed from the run's records: the model that planned each round (its checkpoint), the judge set of the
    rounds judged so far and the round's labels; before the first judge, the ranks of the surprise."""
    from activegrasp.active.updates import _Features

    rows = _rows(gain_run)
    with __import__("h5py").File(gain_run / "active.h5", "r") as f:
        vox, size, srow = f["scenes"]["voxel"][:], f["scenes"]["size"][:], f["grasps"]["scene_row"][:]
        p_success = f["grasps"]["p_success"][:]
    judge = [json.loads(x) for x in (gain_run / "judge.jsonl").read_text().splitlines()]
    M, judged_rounds = 4, sorted({x["round"] for x in judge})
    assert judged_rounds == [1, 3]
    by_gain = 0
    for r in range(4):
        sel = np.flatnonzero(rows["round"] == r)
        ok = (rows["feasible"][sel] == 1) & (rows["arm"][sel] != b"")
        model = load_model(gain_run / "checkpoints" / f"round_{r:04d}.pt")[0] if r else load_model(tiny_model[0])[0]
        seen = [x for x in judge if x["round"] <= r and x["feasible"]]
        if seen:
            obj = _Features(model).of(vox[srow[sel]], size[srow[sel]])
            score = np.zeros(len(sel))
            score[ok] = label_gains(model, (np.array([x["q"] for x in seen]), np.array([x["label"] for x in seen]),
                                            torch.tensor([x["obj"] for x in seen], dtype=torch.float32)),
                                    (rows["config"][sel][ok], rows["label"][sel][ok], obj[torch.from_numpy(ok)]))
        else:
            score = np.where(ok, np.abs(rows["label"][sel] - p_success[sel]), 0.0)
        assert rows["reward"][sel] == pytest.approx(rank_rewards(score, ok), abs=1e-9), r
        assert sel.size == M
        by_gain += bool(seen) and int(ok.sum()) > 1
    assert by_gain >= 2  # rounds 1-3 after the first judge, each with labels to rank


def test_a_judge_gain_run_killed_in_the_middle_of_storing_a_round_resumes_to_the_same_run(gain_run, tiny_model, tiny_dataset,
                                                                                          tmp_path, monkeypatch):
    """Two of round 2's queries stored before the kill: the rest are ranked with them, as in a run never stopped."""
    real, calls = GraspStore.append_scene, {"n": 0}

    def dies(self, *a, **kw):
        calls["n"] += 1
        if calls["n"] == 2 * 4 + 3:
            raise KeyboardInterrupt
        return real(self, *a, **kw)

    cut = tmp_path / "cut"
    monkeypatch.setattr(GraspStore, "append_scene", dies)
    with pytest.raises(KeyboardInterrupt):
        run_active(_cfg(recipe_changes=GAIN), tiny_model[0], [str(tiny_dataset)], cut, FakeOracle(), quiet=True)
    monkeypatch.setattr(GraspStore, "append_scene", real)
    assert len(_rows(cut)["round"]) == 2 * 4 + 2
    run_active(_cfg(recipe_changes=GAIN), tiny_model[0], [str(tiny_dataset)], cut, FakeOracle(), quiet=True)
    _same_run(gain_run, cut)


def test_judge_gain_needs_a_judge_set():
    with pytest.raises(ParameterError, match="judge_scenes"):
        recipe("ensemble", {"reward": "judge-gain"})
    with pytest.raises(ParameterError, match="reward"):
        recipe("ensemble", {"reward": "luck", "judge_scenes": 2})


def test_a_watching_judge_leaves_the_full_update_as_it_is_and_logs_its_loss(tiny_model, tiny_dataset):
    """``judge_selects`` off: the full update is the unjudged one weight for weight; the judge's loss before and after it
    is logged. On: the judge (every label flipped) picks another classifier."""
    from activegrasp.active.updates import _Features, _probe, _splits, _update_round
    from activegrasp.training.data import load_grasp_data

    def full_update(changes, judge):
        model, info = load_model(tiny_model[0])
        heur, held = _splits(load_grasp_data([str(tiny_dataset)]), info, _Features(model))
        cfg = _cfg(recipe_changes=changes)
        empty = (heur[0][:0], heur[1][:0], heur[2][:0])
        entry = _update_round(model, 1, True, cfg, "success", torch.device("cpu"), _probe(cfg, heur[0], heur[2]), empty, empty,
                              heur, held, (heur[0], 1 - heur[1], heur[2]) if judge else None)
        return model.state_dict(), entry

    plain, e0 = full_update({}, False)
    watched, e1 = full_update({"judge_scenes": 3, "judge_selects": False}, True)
    selected, e2 = full_update({"judge_scenes": 3}, True)
    assert all(torch.equal(plain[k], watched[k]) for k in plain)
    assert "judge_loss_before" not in e0 and e1["judge_loss_after"] > e1["judge_loss_before"]  # fitting the labels: worse
    assert e2["judge_loss_after"] == e2["judge_loss_before"] and not all(torch.equal(plain[k], selected[k]) for k in plain)

"""The teach recipe (issue 25): early-stopped fine-tuning on held-out objects, queries that keep their
weight, re-plans when no alternative is free, colliding queries learnt as failures, the planner's order
for on-policy arms, and bootstrap resamples of the heuristic grasps shared with the no-query control.
Fake oracle: no physics."""

import json

import numpy as np
import pytest
import torch

from activegrasp.active import run_active, run_control
from activegrasp.active.arms import Query
from activegrasp.active.loop import _candidate_order
from activegrasp.active.recipes import recipe
from activegrasp.active.updates import _Features, _splits, query_weight
from activegrasp.errors import ParameterError
from activegrasp.models import load_model
from activegrasp.training.data import load_grasp_data
from activegrasp.training.heads import HeadData, HeadUpdateConfig, member_draws, update_heads
from test_active import FakeOracle, FakeOutcome, _same_run
from test_active_recipes import _cfg, _rows, _updates


def _heads_data(tiny_model, tiny_dataset):
    model, info = load_model(tiny_model[0])
    train, held = _splits(load_grasp_data([str(tiny_dataset)]), info, _Features(model))

    def data(split, flip=False):
        y = torch.from_numpy(np.asarray(split[1], dtype=np.int64))
        y = 1 - y if flip else y
        return HeadData(torch.from_numpy(split[0].astype(np.float32)), split[2], y, y == 1)

    return model, data(train), data


def test_early_stopping_keeps_the_start_when_no_epoch_is_better(tiny_model, tiny_dataset):
    """Held-out labels that are the training labels flipped: every step that fits the one hurts the other."""
    model, train, data = _heads_data(tiny_model, tiny_dataset)
    start = {k: v.clone() for k, v in model.state_dict().items()}
    curve = update_heads(model, train, HeadUpdateConfig(epochs=6, lr=1e-2, prior_lr=1e-2, patience=2), heldout=data(
        (train.q.numpy(), train.y.numpy(), train.obj), flip=True))
    assert not any(row.get("clf_kept") for row in curve)
    assert sum("clf_train_loss" in row for row in curve) == 2  # stopped after `patience` epochs without a better loss
    for k, v in model.classifier.state_dict().items():
        assert torch.equal(v, start[f"classifier.{k}"]), k


def test_the_prior_stops_early_too(tiny_model, tiny_dataset):
    """Held-out grasps far from every training grasp (each coordinate moved by 5): each epoch that fits the prior to
    the training grasps takes density away from them, so the prior the fit started from is kept, bit for bit."""
    model, train, _ = _heads_data(tiny_model, tiny_dataset)
    far = HeadData(train.q + 5.0, train.obj, train.y, torch.ones_like(train.prior))
    start = {k: v.clone() for k, v in model.prior.state_dict().items()}
    with torch.no_grad():
        start_nll = float(-model.log_prior(far.q, far.obj).mean())
    curve = update_heads(model, train, HeadUpdateConfig(epochs=6, lr=1e-2, prior_lr=1e-2, patience=2), heldout=far)
    nll = [row["prior_heldout_nll"] for row in curve if "prior_heldout_nll" in row]
    assert len(nll) == 2 and min(nll) > start_nll and not any(row.get("prior_kept") for row in curve)
    for k, v in model.prior.state_dict().items():
        assert torch.equal(v, start[k]), k


def test_early_stopping_keeps_the_best_epoch(tiny_model, tiny_dataset):
    """Held-out grasps that are the training grasps: the loss falls, and the kept weights are the best epoch's."""
    model, train, data = _heads_data(tiny_model, tiny_dataset)
    held = data((train.q.numpy(), train.y.numpy(), train.obj))
    curve = update_heads(model, train, HeadUpdateConfig(epochs=5, lr=1e-3, prior_lr=1e-3, patience=2), heldout=held)
    losses = [row["clf_heldout_loss"] for row in curve if "clf_heldout_loss" in row]
    kept = [row["epoch"] for row in curve if row.get("clf_kept")]
    assert len(kept) == 1 and losses[kept[0]] == min(losses)
    with torch.no_grad():
        now = float(torch.nn.functional.binary_cross_entropy_with_logits(model.logit_success(held.q, held.obj), held.y.float()))
    assert now == pytest.approx(min(losses), rel=1e-5)


def test_early_stopping_needs_held_out_grasps(tiny_model, tiny_dataset):
    model, train, _ = _heads_data(tiny_model, tiny_dataset)
    with pytest.raises(ParameterError, match="held-out"):
        update_heads(model, train, HeadUpdateConfig(epochs=2, patience=1))


def test_the_heuristic_resample_does_not_depend_on_the_queries():
    """Common random numbers: the first `common` grasps are resampled alike with or without the rest."""
    alone = member_draws(50, 3, seed=7, bootstrap=True)
    with_rest = member_draws(80, 3, seed=7, bootstrap=True, common=50)
    for a, b in zip(alone, with_rest, strict=True):
        assert torch.equal(a, b[:50]) and bool((b[50:] >= 50).all()) and bool((b[:50] < 50).all())
    assert not torch.equal(member_draws(80, 3, seed=7, bootstrap=True)[0][:50], alone[0])  # the old draws did depend


def test_query_weight_gives_the_queries_their_share():
    rec = recipe("teach")  # a quarter, each query at most 4 times
    assert query_weight(3000, 0, rec) == 1
    assert query_weight(3000, 100, rec) == 4  # would need 10: capped
    assert query_weight(3000, 500, rec) == 2  # 1000 of 4000 = a quarter
    assert query_weight(3000, 2000, rec) == 1  # already 40 %
    assert query_weight(3000, 100, recipe("ensemble")) == 1


def test_on_policy_arms_keep_the_planners_order():
    class M:
        q_mean, q_std = torch.zeros(14), torch.ones(14)

    cands = np.zeros((4, 14))
    cands[:2] = 1.0  # the two best next to the earlier query: the diversity order would send them last
    q = Query("max_success", cands[0], 0.0, 0.0, 0.0, 0.0, 0.0, cands, np.zeros(4), np.zeros(4), np.zeros(4))
    assert _candidate_order(q, [np.ones(14)], M(), recipe("teach"), 0) == [0, 1, 2, 3]
    assert _candidate_order(q, [np.ones(14)], M(), recipe("ensemble"), 0) == [2, 3, 0, 1]
    q.arm = "max_uncertainty"
    assert _candidate_order(q, [np.ones(14)], M(), recipe("teach"), 0) == [2, 3, 0, 1]


def test_recipe_changes_are_checked():
    assert recipe("teach", {"replans": 0}).replans == 0 and recipe("teach").replans == 2
    with pytest.raises(ParameterError, match="changeable"):
        recipe("teach", {"collision_check": False})
    with pytest.raises(ParameterError, match="patience"):
        recipe("teach", {"patience": 0})


class CollidesFirst(FakeOracle):
    """Besides the fixed rule, every alternative of a list collides when its first palm position says so (a
    stateless rule of the candidates, about half of the lists): many plans collide whole, re-plans find others."""

    def label_first_free(self, jobs, candidates):
        out = super().label_first_free(jobs, candidates)
        for k, cands in enumerate(candidates):
            if int(abs(cands[0][0][1, 3]) * 1e5) % 2 == 0:
                out[k] = (-1, FakeOutcome(label=False, feasible=False, infeasible_reason="the whole list"))
        return out


@pytest.fixture(scope="module")
def teach_run(tiny_model, tiny_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("teach") / "run"
    oracle = CollidesFirst()
    run_active(_cfg(recipe="teach"), tiny_model[0], [str(tiny_dataset)], out, oracle, quiet=True)
    return out, oracle


def test_queries_without_a_free_grasp_are_planned_again_and_learnt(teach_run):
    out, _ = teach_run
    rows, ups = _rows(out), _updates(out)
    assert sum(u["replanned"] for u in ups) >= 4  # whole lists collided: those queries were planned again
    feasible = rows["feasible"].reshape(4, 4)
    assert [u["no_free_grasp"] for u in ups] == [int((f == 0).sum()) for f in feasible]
    assert (rows["feasible"] == 1).any()  # re-plans found free grasps
    # every query is a label, colliding ones as failures: the round updates train on all 4
    assert [u["n_new"] for u in ups] == [4, 4, 4, 4]
    assert all(rows["label"][rows["feasible"] == 0] == 0)


def test_full_updates_do_no_harm_on_the_held_out_objects(teach_run):
    ups = _updates(teach_run[0])
    full = [u for u in ups if u["update"] == "full"]
    assert len(full) == 2
    for u in full:
        assert u["heldout_loss_after"] <= u["heldout_loss_before"] + 1e-5
        assert u["query_weight"] >= 1 and 1 <= u["epochs_run"] <= recipe("teach").full_epochs


def test_a_killed_teach_run_resumes_to_the_same_run(tiny_model, tiny_dataset, teach_run, tmp_path):
    class Dies(CollidesFirst):
        def label_first_free(self, jobs, candidates):
            if self.labelled >= 12:
                raise KeyboardInterrupt
            return super().label_first_free(jobs, candidates)

    cut = tmp_path / "cut"
    with pytest.raises(KeyboardInterrupt):
        run_active(_cfg(recipe="teach"), tiny_model[0], [str(tiny_dataset)], cut, Dies(), quiet=True)
    assert len((cut / "bandit.jsonl").read_text().splitlines()) < 16  # killed before the end
    run_active(_cfg(recipe="teach"), tiny_model[0], [str(tiny_dataset)], cut, CollidesFirst(), quiet=True)
    _same_run(teach_run[0], cut)


def test_the_teach_control_keeps_the_start_where_no_update_helps(tiny_model, tiny_dataset, tmp_path):
    out = tmp_path / "control"
    run_control(_cfg(recipe="teach"), tiny_model[0], [str(tiny_dataset)], out, quiet=True)
    ups = [json.loads(x) for x in (out / "updates.jsonl").read_text().splitlines()]
    full = [u for u in ups if u["update"] == "full"]
    assert full and all(u["heldout_loss_after"] <= u["heldout_loss_before"] + 1e-5 for u in full)
    assert all(u["query_weight"] == 1 for u in full)  # no queries


def test_the_low_data_setting_is_an_experiment_option():
    from activegrasp.experiment.config import ExperimentConfig

    assert ExperimentConfig(scale="paper", initial_sets=1).sizes.initial_sets == 1
    assert ExperimentConfig(scale="paper").sizes.initial_sets == 5
    assert ExperimentConfig(scale="paper", initial_sets=1).resolved()["sizes"]["initial_sets"] == 1
    with pytest.raises(ParameterError, match="initial_sets"):
        ExperimentConfig(scale="tiny", initial_sets=4)  # tiny has 4 sets: passive would have no more data


class OnlyPriorSamplesAreFree(FakeOracle):
    """Every optimised alternative collides; of a fallback's 12 prior samples the third is free."""

    def label_first_free(self, jobs, candidates):
        self.labelled += len(jobs)
        return [(2, FakeOutcome(label=True)) if len(c) == 12 else
                (-1, FakeOutcome(label=False, feasible=False, infeasible_reason="in the object")) for c in candidates]


def test_the_fallback_labels_a_free_prior_sample_when_every_plan_collides(tiny_model, tiny_dataset, tmp_path):
    out = tmp_path / "fb"
    cfg = _cfg(recipe="teach", recipe_changes={"fallback_samples": 12})
    run_active(cfg, tiny_model[0], [str(tiny_dataset)], out, OnlyPriorSamplesAreFree(), quiet=True)
    rows, ups = _rows(out), _updates(out)
    assert [u["replanned"] for u in ups] == [4] * 4 and [u["fallback"] for u in ups] == [4] * 4
    assert (rows["feasible"] == 1).all() and (rows["label"] == 1).all() and [u["no_free_grasp"] for u in ups] == [0] * 4
    off = tmp_path / "off"  # without the fallback every query is a colliding failure
    run_active(_cfg(recipe="teach"), tiny_model[0], [str(tiny_dataset)], off, OnlyPriorSamplesAreFree(), quiet=True)
    assert (_rows(off)["feasible"] == 0).all() and [u["fallback"] for u in _updates(off)] == [0] * 4


def test_a_round_killed_while_it_learns_counts_its_replans_and_fallbacks_when_resumed(tiny_model, tiny_dataset, tmp_path,
                                                                                    monkeypatch):
    """Interrupted in the last round's update (every query of the round stored, its update line not written), then
    resumed: the update's line counts the round's re-plans and fallbacks as the uninterrupted run's does, from
    tries.jsonl (the resumed round plans and labels nothing)."""
    from activegrasp.active import journal

    cfg = _cfg(recipe="teach", recipe_changes={"fallback_samples": 12})
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    run_active(cfg, tiny_model[0], [str(tiny_dataset)], ref, OnlyPriorSamplesAreFree(), quiet=True)
    real = journal._update_round

    def dies_in_the_last_update(model, r, *args, **kw):
        if r == cfg.rounds - 1:
            raise KeyboardInterrupt
        return real(model, r, *args, **kw)

    monkeypatch.setattr(journal, "_update_round", dies_in_the_last_update)
    with pytest.raises(KeyboardInterrupt):
        run_active(cfg, tiny_model[0], [str(tiny_dataset)], cut, OnlyPriorSamplesAreFree(), quiet=True)
    monkeypatch.setattr(journal, "_update_round", real)
    assert len(_updates(cut)) == cfg.rounds - 1 and len(_rows(cut)["label"]) == cfg.rounds * cfg.queries_per_round
    resumed = OnlyPriorSamplesAreFree()
    run_active(cfg, tiny_model[0], [str(tiny_dataset)], cut, resumed, quiet=True)
    assert resumed.labelled == 0

    def counts(run_dir):
        return [(u["round"], u["replanned"], u["fallback"], u["no_free_grasp"]) for u in _updates(run_dir)]

    assert counts(cut) == counts(ref) == [(r, 4, 4, 0) for r in range(cfg.rounds)]
    _same_run(ref, cut)

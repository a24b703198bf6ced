"""The two recipes of the active learner (issue 19): Algorithm 1's update rule, updates that move the
model, the prior's update, collision-checked and diverse queries, rewards on one scale, the arm
registry, and a resume with delayed rewards. Fake oracle: no physics."""

import json
import time

import h5py
import numpy as np
import pytest
import torch

from activegrasp.active import ActiveConfig, registry, run_active, run_control
from activegrasp.active.arms import Query
from activegrasp.active.loop import _candidate_order
from activegrasp.active.recipes import recipe
from activegrasp.errors import ParameterError
from activegrasp.models import load_model
from activegrasp.planning.map_inference import MapConfig
from test_active import COLLIDE_X, FakeOracle, _same_run


def _cfg(**kw):
    base = {"objects": ("a", "b", "c"), "rounds": 4, "queries_per_round": 4, "full_update_every": 2, "epochs": 1, "seed": 1,
            "map": MapConfig(n_starts=3, max_iter=5), "recipe": "ensemble"}
    return ActiveConfig(**{**base, **kw})


def _rows(run_dir):
    with h5py.File(run_dir / "active.h5", "r") as f:
        g = f["grasps"]
        return {k: g[k][:] for k in ("arm", "label", "feasible", "reward", "round", "world_T_palm", "config")}


def _updates(run_dir):
    return [json.loads(x) for x in (run_dir / "updates.jsonl").read_text().splitlines()]


def _n_split(tiny_model, tiny_dataset):
    from activegrasp.active.updates import _Features, _splits
    from activegrasp.training.data import load_grasp_data

    model, info = load_model(tiny_model[0])
    return len(_splits(load_grasp_data([str(tiny_dataset)]), info, _Features(model))[0][1])


@pytest.fixture(scope="module")
def ensemble_run(tiny_model, tiny_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("recipes") / "ens"
    oracle = FakeOracle()
    r = run_active(_cfg(), tiny_model[0], [str(tiny_dataset)], out, oracle, quiet=True)
    return out, {**r, "alternatives_that_collided": oracle.skipped}


@pytest.mark.parametrize("name", ["paper", "ensemble"])
def test_algorithm_1_update_rule(name, tiny_model, tiny_dataset, tmp_path):
    """Which rounds train on what, and on how many grasps: round updates on the round's labels (ensemble:
    plus 4 replayed per label), every K-th round on the training split and every label so far."""
    out = tmp_path / name
    run_active(_cfg(recipe=name), tiny_model[0], [str(tiny_dataset)], out, FakeOracle(), quiet=True)
    n_split = _n_split(tiny_model, tiny_dataset)
    rows = _rows(out)
    usable = rows["feasible"] == 1 if name == "ensemble" else np.ones(len(rows["arm"]), dtype=bool)
    ups = _updates(out)
    assert [u["update"] for u in ups] == ["round", "full", "round", "full"] and [u["round"] for u in ups] == [0, 1, 2, 3]
    for u in ups:
        r = u["round"]
        labels_now = int(usable[r * 4 : (r + 1) * 4].sum())
        labels_so_far = int(usable[: (r + 1) * 4].sum())
        assert u["n_new"] == labels_now
        if u["update"] == "full":
            assert u["n_grasps"] == n_split + labels_so_far and u["n_replay"] == 0
        elif name == "paper":
            assert u["n_grasps"] == labels_now and u["n_replay"] == 0
        else:
            assert u["n_replay"] == min(4 * labels_now, n_split + int(usable[: r * 4].sum()))
            assert u["n_grasps"] == labels_now + u["n_replay"]
        ckpt = torch.load(out / "checkpoints" / f"round_{r + 1:04d}.pt", weights_only=True)
        assert json.loads(ckpt["metrics"])["n_update_grasps"] == u["n_grasps"]


def test_updates_move_the_model_where_the_new_labels_are(ensemble_run):
    out, r = ensemble_run
    ups = _updates(out)
    assert all(u["probe_abs_dp_mean"] > 0.02 for u in ups)  # the paper's updates: below 0.002 (the next test)
    rounds = [u for u in ups if u["update"] == "round" and u["n_new"]]
    assert rounds and all(u["new_abs_dp_mean"] > 0.005 for u in rounds)
    assert np.mean([u["new_abs_error_after"] for u in rounds]) < np.mean([u["new_abs_error_before"] for u in rounds])
    assert r["updates"]["round"]["n"] == 2 and r["updates"]["full"]["n"] == 2


def test_the_paper_updates_barely_move_the_model(tiny_model, tiny_dataset, tmp_path):
    """What issue 19 found, now logged: lr 1e-5 moves the predictions a hundred times less."""
    out = tmp_path / "paper"
    run_active(_cfg(recipe="paper"), tiny_model[0], [str(tiny_dataset)], out, FakeOracle(), quiet=True)
    paper = np.mean([u["probe_abs_dp_mean"] for u in _updates(out)])
    assert paper < 0.002  # the ensemble's: above 0.02 (the test before): the bounds do not meet


def test_the_prior_update_changes_the_prior(ensemble_run, tiny_model):
    out, _ = ensemble_run
    init, _ = load_model(tiny_model[0])
    final, _ = load_model(out / "final.pt")
    q = init.q_mean + torch.randn(32, 14, generator=torch.Generator().manual_seed(0)) * init.q_std
    obj = torch.randn(1, 103, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        assert (init.log_prior(q, obj) - final.log_prior(q, obj)).abs().mean() > 1e-3
    for k in ("prior.mean.weight", "classifier.fuse1.weight"):
        assert not torch.equal(init.state_dict()[k], final.state_dict()[k]), k


def test_queries_are_collision_checked_and_labels_match_arms_json(ensemble_run):
    out, r = ensemble_run
    rows = _rows(out)
    free = rows["feasible"] == 1
    assert r["alternatives_that_collided"] > 0  # collisions happened: the check had something to skip
    assert np.all(rows["world_T_palm"][free][:, 0, 3] <= COLLIDE_X)  # the fake oracle's collision rule
    assert np.all(rows["reward"][~free] == 0)  # no free grasp: no label, no reward
    arms = json.loads((out / "arms.json").read_text())
    arm = rows["arm"].astype(str)
    for a, s in arms.items():
        sel = arm == a
        assert s["pulls"] == int(sel.sum())
        if sel.any():
            assert s["query_success_rate"] == pytest.approx(rows["label"][sel].mean())
            assert s["infeasible"] == int((~free[sel]).sum())


def test_rewards_of_every_arm_share_one_scale(ensemble_run):
    out, r = ensemble_run
    rows = _rows(out)
    assert set(rows["arm"].astype(str)) <= set(registry.names())
    assert np.all((rows["reward"] >= 0) & (rows["reward"] <= 1))
    free = rows["feasible"] == 1
    log = [json.loads(x) for x in (out / "bandit.jsonl").read_text().splitlines()]
    p = np.array([x["p_success"] for x in log])
    np.testing.assert_allclose(rows["reward"][free], np.abs(rows["label"][free] - p[free]), atol=1e-6)  # the label's surprise


def test_near_duplicates_go_last():
    class M:
        q_mean, q_std = torch.zeros(14), torch.ones(14)

    cands = np.zeros((4, 14))
    cands[1] += 0.1  # near the first
    cands[2] += 2.0
    cands[3] += 3.0
    q = Query("max_success", cands[0], 0.0, 0.0, 0.0, 0.0, 0.0, cands, np.zeros(4), np.zeros(4), np.zeros(4))
    earlier = [np.zeros(14)]  # an earlier query of the round on this object sat at the first candidate
    assert _candidate_order(q, earlier, M(), recipe("ensemble"), 0) == [2, 3, 0, 1]
    assert np.allclose(earlier[-1], cands[2])
    assert _candidate_order(q, [], M(), recipe("paper"), 0) == [0]


def test_delayed_rewards_resume_mid_round_to_the_same_run(tiny_model, tiny_dataset, tmp_path):
    cfg = _cfg(rounds=3)
    ref = tmp_path / "ref"
    run_active(cfg, tiny_model[0], [str(tiny_dataset)], ref, FakeOracle(), quiet=True)

    class Dies(FakeOracle):
        def label_first_free(self, jobs, candidates):
            if self.labelled >= 4:
                raise KeyboardInterrupt
            return super().label_first_free(jobs, candidates)

    cut = tmp_path / "cut"
    with pytest.raises(KeyboardInterrupt):
        run_active(cfg, tiny_model[0], [str(tiny_dataset)], cut, Dies(), quiet=True)
    run_active(cfg, tiny_model[0], [str(tiny_dataset)], cut, FakeOracle(), quiet=True)
    _same_run(ref, cut)
    assert _updates(ref) == _updates(cut)


def test_delayed_rewards_resume_after_a_round_stored_but_not_updated(tiny_model, tiny_dataset, tmp_path, monkeypatch):
    """Killed between a round's last stored query and its checkpoint: its rewards are paid once."""
    import activegrasp.active.journal as loop  # where the journal calls the update

    cfg = _cfg(rounds=3)
    ref = tmp_path / "ref"
    run_active(cfg, tiny_model[0], [str(tiny_dataset)], ref, FakeOracle(), quiet=True)
    real = loop._update_round
    calls = {"n": 0}

    def dies(*a, **kw):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(*a, **kw)

    monkeypatch.setattr(loop, "_update_round", dies)
    cut = tmp_path / "cut"
    with pytest.raises(KeyboardInterrupt):
        run_active(cfg, tiny_model[0], [str(tiny_dataset)], cut, FakeOracle(), quiet=True)
    monkeypatch.setattr(loop, "_update_round", real)
    run_active(cfg, tiny_model[0], [str(tiny_dataset)], cut, FakeOracle(), quiet=True)
    _same_run(ref, cut)


class ConstantArm:
    """A registered test arm: the mean of the prior (no optimisation)."""

    name = "const_test_arm"

    def __init__(self, arms):
        self.arms = arms

    def query(self, obj, size, seed):
        t0 = time.perf_counter()
        q = self.arms.model.q_mean.cpu().double().numpy().copy()
        lo, hi = self.arms.map.bounds(size)
        q = np.clip(q, lo, hi)
        with torch.no_grad():
            v = self.arms.success_objective(torch.from_numpy(q)[None], obj.detach().double())
        return Query(self.name, q, 0.5, float(v.value[0]), float(v.terms["log_p_success"][0]), float(v.terms["log_prior"][0]),
                     time.perf_counter() - t0)


def test_a_new_arm_in_the_registry_is_played_and_reported(tiny_model, tiny_dataset, tmp_path):
    from activegrasp.errors import ParameterError
    from activegrasp.experiment.report import arm_table

    registry.register(registry.ArmSpec("const_test_arm", "constant", "test_active_recipes:ConstantArm", False, "a test arm"))
    try:
        cfg = _cfg(rounds=2)
        assert "const_test_arm" in cfg.arm_names and "constant" in registry.strategies()
        out = tmp_path / "run"
        r = run_active(cfg, tiny_model[0], [str(tiny_dataset)], out, FakeOracle(), quiet=True)
        assert r["arms"]["const_test_arm"]["pulls"] >= 1  # UCB plays every arm once
        table = "\n".join(arm_table(json.loads((out / "arms.json").read_text())))
        assert "const_test_arm" in table
        alone = run_active(_cfg(rounds=1, strategy="constant"), tiny_model[0], [str(tiny_dataset)], tmp_path / "alone",
                           FakeOracle(), quiet=True)
        assert alone["arms"]["const_test_arm"]["pulls"] == 4
        with pytest.raises(ParameterError, match="bytes"):
            registry.register(registry.ArmSpec("a_name_longer_than_16", "long", "x:Y", False, ""))
    finally:
        registry.unregister("const_test_arm")


def test_ensemble_arms_need_an_ensemble(tiny_dataset, tmp_path):
    from activegrasp.errors import ParameterError
    from activegrasp.models import GraspModel, save_model

    torch.manual_seed(0)
    m = GraspModel(1)
    m.set_normalisation(torch.randn(30, 14), torch.rand(4, 3))
    save_model(tmp_path / "one.pt", m, {}, [], {})
    with pytest.raises(ParameterError, match="need an ensemble"):
        run_active(_cfg(), tmp_path / "one.pt", [str(tiny_dataset)], tmp_path / "run", FakeOracle(), quiet=True)
    assert not (tmp_path / "run").exists()


def test_the_control_follows_the_ensemble_schedule(tiny_model, tiny_dataset, tmp_path):
    run_control(_cfg(), tiny_model[0], [str(tiny_dataset)], tmp_path / "ctl", quiet=True)
    ups = _updates(tmp_path / "ctl")
    n_split = _n_split(tiny_model, tiny_dataset)
    assert [u["update"] for u in ups] == ["round", "full", "round", "full"]
    assert all(u["n_grasps"] == n_split for u in ups if u["update"] == "full")
    assert all(u["n_new"] == 4 and u["n_replay"] == min(16, n_split) for u in ups if u["update"] == "round")


class FakeWorkersOracle(FakeOracle):
    """The fake oracle with workers of its own: ``plan`` runs each request through the worker's planner on heads
    that went through pickle, as to a worker process (a fake of SimOracle.plan)."""

    parallel = True

    def __init__(self):
        super().__init__()
        self.planned = 0
        from activegrasp.active.worker_planning import WorkerPlanner

        self.worker = WorkerPlanner()

    def plan(self, heads, requests):
        import pickle

        self.planned += len(requests)
        return [self.worker.plan(*pickle.loads(pickle.dumps((heads, r)))) for r in requests]


def test_queries_planned_in_the_workers_are_the_drivers(tiny_model, tiny_dataset, tmp_path):
    """With rewards paid with the labels, the round's queries planned by the workers give the same rows, log and
    model as planned one after another in the driver; the paper recipe (rewards at once) plans in the driver."""
    here, there = tmp_path / "here", tmp_path / "there"
    run_active(_cfg(), tiny_model[0], [str(tiny_dataset)], here, FakeWorkersOracle(), quiet=True, plan_in_workers=False)
    oracle = FakeWorkersOracle()
    run_active(_cfg(), tiny_model[0], [str(tiny_dataset)], there, oracle, quiet=True)
    assert oracle.planned == 16
    _same_run(here, there)
    paper = FakeWorkersOracle()
    run_active(_cfg(recipe="paper"), tiny_model[0], [str(tiny_dataset)], tmp_path / "paper", paper, quiet=True)
    assert paper.planned == 0


def test_full_updates_start_warm_shrunk_or_fresh(tiny_model):
    """The recipe's ``full_start``: warm keeps the heads; shrink makes each weight 0.5 w + 0.01 e; fresh draws new
    heads from the seed (the same seed, the same heads) and keeps the encoder and the standardisation."""
    from activegrasp.active.recipes import PERTURB, SHRINK
    from activegrasp.active.updates import restart_heads
    from activegrasp.errors import ParameterError

    model, _ = load_model(tiny_model[0])
    before = {k: v.clone() for k, v in model.state_dict().items()}
    restart_heads(model, "warm", 3)
    assert all(torch.equal(before[k], v) for k, v in model.state_dict().items())
    restart_heads(model, "shrink", 3)
    w = [k for k in before if k.startswith(("classifier.", "prior.")) and before[k].is_floating_point() and before[k].numel() > 100]
    noise = torch.cat([(model.state_dict()[k] - SHRINK * before[k]).flatten() for k in w])
    assert 0.8 * PERTURB < float(noise.std()) < 1.2 * PERTURB and abs(float(noise.mean())) < 0.1 * PERTURB
    fresh = []
    for _ in range(2):
        m, _ = load_model(tiny_model[0])
        restart_heads(m, "fresh", 5)
        fresh.append(m.state_dict())
    assert all(torch.equal(fresh[0][k], fresh[1][k]) for k in fresh[0])
    assert all(torch.equal(fresh[0][k], before[k]) for k in before if k.startswith("encoder.") or k in ("q_mean", "q_std"))
    assert not any(torch.equal(fresh[0][k], before[k]) for k in w)
    with pytest.raises(ParameterError, match="full_start"):
        recipe("paper", {"full_start": "fresh"})  # the paper's constant full updates have no start of their own
    with pytest.raises(ParameterError, match="full_start"):
        recipe("ensemble", {"full_start": "cold"})


def test_a_run_whose_full_updates_start_fresh_learns_from_its_queries(tiny_model, tiny_dataset, tmp_path):
    """Fresh heads at every full update: the run ends (resumable like any other) with heads that are not the warm run's."""
    warm, fresh = tmp_path / "warm", tmp_path / "fresh"
    run_active(_cfg(), tiny_model[0], [str(tiny_dataset)], warm, FakeOracle(), quiet=True)
    run_active(_cfg(recipe_changes={"full_start": "fresh"}), tiny_model[0], [str(tiny_dataset)], fresh, FakeOracle(), quiet=True)
    a, b = (torch.load(d / "final.pt", weights_only=True)["state_dict"] for d in (warm, fresh))
    assert not torch.equal(a["classifier.obj1.weight"], b["classifier.obj1.weight"])
    assert torch.equal(a["q_mean"], b["q_mean"])
    assert [u["update"] for u in _updates(fresh)] == ["round", "full", "round", "full"]


def test_softrank_draws_the_alternatives_in_proportion_to_rank():
    """The order is a permutation fixed by its seed; its first pick follows rank^-beta (beta 1 over 8: the best
    first 37 % of the time, the eighth 5 %); a large beta keeps the arm's ranking."""
    from activegrasp.active.loop import softrank_order

    orders = [softrank_order(8, 1.0, s) for s in range(20000)]
    assert all(sorted(o) == list(range(8)) for o in orders[:100])
    assert softrank_order(8, 1.0, 7) == softrank_order(8, 1.0, 7) and softrank_order(8, 1.0, 7) != softrank_order(8, 1.0, 8)
    first = np.bincount([o[0] for o in orders], minlength=8) / len(orders)
    want = 1.0 / np.arange(1, 9) / (1.0 / np.arange(1, 9)).sum()
    np.testing.assert_allclose(first, want, atol=0.012)  # 20,000 draws: the binomial sd is at most 0.0035
    second = np.bincount([o[1] for o in orders if o[0] == 0], minlength=8)[1:]  # after the best: rank^-1 among the rest
    np.testing.assert_allclose(second / second.sum(), want[1:] / want[1:].sum(), atol=0.025)
    assert all(softrank_order(8, 60.0, s) == list(range(8)) for s in range(50))


def test_softrank_orders_the_alternatives_before_the_diversity_rule():
    class M:
        q_mean, q_std = torch.zeros(14), torch.ones(14)

    cands = np.arange(8)[:, None] * np.ones((8, 14))  # far apart
    q = Query("max_uncertainty", cands[0], 0.0, 0.0, 0.0, 0.0, 0.0, cands, np.zeros(8), np.zeros(8), np.zeros(8))
    soft = recipe("ensemble", {"softrank": 1.0})
    orders = {tuple(_candidate_order(q, [], M(), soft, s)) for s in range(40)}
    assert len(orders) > 20 and all(sorted(o) == list(range(8)) for o in orders)
    assert _candidate_order(q, [], M(), soft, 3) == _candidate_order(q, [], M(), soft, 3)
    assert all(_candidate_order(q, [], M(), recipe("ensemble"), s) == list(range(8)) for s in range(5))  # off: the ranking
    for s in range(10):  # an earlier query sat at the drawn first pick: it goes last, the draw kept otherwise
        drawn = _candidate_order(q, [], M(), soft, s)
        assert _candidate_order(q, [cands[drawn[0]].copy()], M(), soft, s) == [*drawn[1:], drawn[0]]
    on_policy = recipe("teach", {"softrank": 1.0})  # the on-policy arm keeps the planner's order
    q.arm = "max_success"
    assert _candidate_order(q, [], M(), on_policy, 5) == list(range(8))
    for bad in (-1.0, float("nan")):
        with pytest.raises(ParameterError, match="softrank"):
            recipe("ensemble", {"softrank": bad})


def test_a_softrank_run_labels_other_alternatives(tiny_model, tiny_dataset, tmp_path):
    """The same run with softrank labels other grasps than the arm's best free one, from the same scenes."""
    plain, soft = tmp_path / "plain", tmp_path / "soft"
    run_active(_cfg(rounds=2), tiny_model[0], [str(tiny_dataset)], plain, FakeOracle(), quiet=True)
    run_active(_cfg(rounds=2, recipe_changes={"softrank": 1.0}), tiny_model[0], [str(tiny_dataset)], soft, FakeOracle(), quiet=True)
    a, b = _rows(plain), _rows(soft)
    assert len(a["config"]) == len(b["config"])
    assert not np.allclose(a["config"][:4], b["config"][:4])  # round 1: same model, same scenes, other picks


def test_a_models_training_settings_are_read_back_from_its_checkpoint(tiny_model):
    """``config_of``: the TrainConfig a checkpoint was fitted with (the planner as resolved at fitting), with changes."""
    import dataclasses

    from activegrasp.training import TrainConfig, config_of

    _, info = load_model(tiny_model[0])
    got = config_of(info["config"])
    assert dataclasses.replace(got, planner=None) == TrainConfig(epochs=4, ae_epochs=1, heldout_objects=("jar_00",))
    assert got.planner == info["config"]["planner"]
    assert config_of(info["config"], seed=7).seed == 7
    old = {k: v for k, v in info["config"].items() if k != "random_prior_scale"}  # a checkpoint older than the setting
    assert config_of(old).random_prior_scale == 0.0


def test_a_fresh_final_fit_is_the_initial_fit_on_the_initial_data_plus_the_queries(tiny_model, tiny_dataset, ensemble_run,
                                                                                    tmp_path):
    """``final_fit`` fresh: the same rounds and queries as the online run (the rounds still steer), and a final model
    fitted from scratch as the initial model was (its settings, seed, held-out objects, encoder) on its data plus the
    queries; redone the same when lost; the control is the initial model itself, with no rounds."""
    from activegrasp.models.grasp_model import model_encoder_digest

    online, _ = ensemble_run
    out = tmp_path / "fresh"
    cfg = _cfg(recipe_changes={"final_fit": "fresh"})
    run_active(cfg, tiny_model[0], [str(tiny_dataset)], out, FakeOracle(), quiet=True)
    for name in ("bandit.jsonl", "updates.jsonl"):
        assert (out / name).read_text() == (online / name).read_text(), name
    assert all(np.array_equal(a, b) for a, b in zip(_rows(out).values(), _rows(online).values(), strict=True))
    last, _ = load_model(out / "checkpoints" / "round_0004.pt")
    final, info = load_model(out / "final.pt")
    initial, init_info = load_model(tiny_model[0])
    assert [d["path"] for d in info["datasets"]] == [str(tiny_dataset), str(out / "active.h5")]
    assert info["config"]["heldout_objects_resolved"] == init_info["config"]["heldout_objects_resolved"]
    assert info["config"]["seed"] == init_info["config"]["seed"] and info["config"]["epochs"] == init_info["config"]["epochs"]
    assert model_encoder_digest(final) == model_encoder_digest(initial)
    assert info["metrics"]["train.n"] > init_info["metrics"]["train.n"]  # the queries on its training objects
    assert not torch.equal(final.state_dict()["classifier.obj1.weight"], last.state_dict()["classifier.obj1.weight"])
    before = final.state_dict()
    for f in out.glob("final.*"):  # as a run killed while fitting it leaves the folder
        f.unlink()
    run_active(cfg, tiny_model[0], [str(tiny_dataset)], out, FakeOracle(), quiet=True)
    again, _ = load_model(out / "final.pt")
    assert all(torch.equal(v, again.state_dict()[k]) for k, v in before.items())

    run_control(cfg, tiny_model[0], [str(tiny_dataset)], tmp_path / "ctl", quiet=True)
    ctl, _ = load_model(tmp_path / "ctl" / "final.pt")
    assert all(torch.equal(v, ctl.state_dict()[k]) for k, v in initial.state_dict().items())
    assert _updates(tmp_path / "ctl") == [] and not list((tmp_path / "ctl" / "checkpoints").glob("*.pt"))
    with pytest.raises(ParameterError, match="final_fit"):
        recipe("ensemble", {"final_fit": "refit"})


def test_a_run_that_names_no_strategy_plays_its_recipes(monkeypatch):
    import dataclasses

    from activegrasp.active import recipes

    assert {name: ActiveConfig(objects=("a",), recipe=name).strategy for name in recipes.RECIPES} == {
        "paper": "ucb", "ensemble": "ucb", "teach": "ucb", "ensemble-uncertainty": "uncertainty+success"}
    monkeypatch.setitem(recipes.RECIPES, "ensemble", dataclasses.replace(recipes.RECIPES["ensemble"], strategy="uncertainty+success"))
    assert ActiveConfig(objects=("a",), recipe="ensemble").strategy == "uncertainty+success"
    assert ActiveConfig(objects=("a",), recipe="ensemble", strategy="round-robin").strategy == "round-robin"


def test_the_default_recipe_is_the_screens_choice_applied_to_ensemble():
    """ensemble-uncertainty is the screen's variant uncertainty+success+fallback of the ensemble recipe, nothing else;
    the experiment knows the same recipes, and its ablations put UCB in place of the recipe's own strategy."""
    import dataclasses

    from activegrasp.active import recipes
    from activegrasp.experiment import config
    from activegrasp.experiment.runner import ablation_strategies
    from activegrasp.experiment.screen_variants import VARIANTS

    chosen = VARIANTS["uncertainty+success+fallback"]
    as_screened = dataclasses.replace(recipes.recipe("ensemble", chosen.changes), strategy=chosen.strategy,
                                      name="ensemble-uncertainty")
    assert recipes.RECIPES["ensemble-uncertainty"] == as_screened and not chosen.train_changes
    assert recipes.DEFAULT == config.DEFAULT_RECIPE == "ensemble-uncertainty"
    assert set(config.RECIPES) == set(recipes.RECIPES) == set(recipes.SUMMARIES)  # every recipe in the commands' help
    assert recipes.recipes_help().startswith("ensemble-uncertainty (default, ")
    models = ("ensemble", "pessimism", "n_candidates")  # the same models and planner as ensemble
    assert all(getattr(config.RECIPES["ensemble-uncertainty"], f) == getattr(config.RECIPES["ensemble"], f) for f in models)
    paper_scale = config.SCALE_PRESETS["paper"].ablations
    assert ablation_strategies("ensemble", paper_scale) == (*paper_scale, "bald", "thompson")
    assert ablation_strategies("ensemble-uncertainty", paper_scale) == ("ucb", *paper_scale, "bald", "thompson")
    assert ablation_strategies("paper", paper_scale) == paper_scale
    assert ablation_strategies("ensemble-uncertainty", ("round-robin",)) == ("round-robin",)  # tiny: one ablation

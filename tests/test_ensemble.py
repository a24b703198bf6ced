"""The model interface and the ensemble (issue 18): BALD against its closed form, gradients of every
planning objective against finite differences, an ensemble of one equal to the single network, version-2
checkpoints, bootstrap training, best-of-N and pessimistic planning."""

import math

import numpy as np
import pytest
import torch

from activegrasp.errors import ModelError
from activegrasp.models import GraspModel, SuccessClassifier, load_model, save_model
from activegrasp.models.grasp_model import ensemble_uncertainty, lcb_log_p_success
from activegrasp.planning.map_inference import MapConfig, MapObjective, MapPlanner
from activegrasp.training.heads import HeadData, HeadUpdateConfig, member_draws, update_heads


def _h(p: float) -> float:
    return -(p * math.log(p) + (1 - p) * math.log(1 - p))


def _model(k: int, seed: int = 0, dtype=torch.float64) -> tuple[GraspModel, torch.Tensor]:
    torch.manual_seed(seed)
    m = GraspModel(k).to(dtype).eval()
    m.set_normalisation(torch.randn(50, 14, dtype=dtype) * 0.3, torch.rand(10, 3, dtype=dtype) * 0.2)
    obj = m.object_features(torch.rand(1, 32, 32, 32, dtype=dtype).round(), torch.tensor([[0.08, 0.06, 0.15]], dtype=dtype))
    return m, obj


def test_bald_of_two_members_against_the_closed_form():
    p = torch.tensor([[0.9, 0.5, 0.2, 0.7], [0.1, 0.5, 0.2, 0.6]], dtype=torch.float64)
    u = ensemble_uncertainty(torch.logit(p))
    for j in range(p.shape[1]):
        p1, p2 = float(p[0, j]), float(p[1, j])
        assert float(u["p_success"][j]) == pytest.approx((p1 + p2) / 2, abs=1e-12)
        assert float(u["entropy"][j]) == pytest.approx(_h((p1 + p2) / 2), abs=1e-12)
        assert float(u["bald"][j]) == pytest.approx(_h((p1 + p2) / 2) - (_h(p1) + _h(p2)) / 2, abs=1e-12)
        assert float(u["spread"][j]) == pytest.approx(abs(p1 - p2) / 2, abs=1e-6)
    # members that agree know everything they can: no epistemic part; disagreement at 0.9 / 0.1 is most of a nat
    assert float(u["bald"][1]) == pytest.approx(0.0, abs=1e-12) and float(u["bald"][2]) == pytest.approx(0.0, abs=1e-12)
    assert float(u["bald"][0]) > 0.3
    one = ensemble_uncertainty(torch.logit(p[:1]))
    assert torch.equal(one["bald"], torch.zeros(4, dtype=torch.float64)) and torch.equal(one["spread"], torch.zeros(4, dtype=torch.float64))


def test_lcb_is_below_the_mean_logit_and_kappa_zero_is_the_predictive_mean():
    logits = torch.randn(5, 30, dtype=torch.float64)
    assert torch.equal(lcb_log_p_success(logits, 0.0), torch.logsumexp(torch.nn.functional.logsigmoid(logits), 0) - math.log(5))
    lcb1, lcb2 = lcb_log_p_success(logits, 1.0), lcb_log_p_success(logits, 2.0)
    assert (lcb2 < lcb1).all() and (lcb1 < torch.nn.functional.logsigmoid(logits.mean(0))).all()


@pytest.mark.parametrize(("k", "kappa"), [pytest.param(1, 0.0, marks=pytest.mark.slow), (3, 1.5),
                                          pytest.param(1, 1.5, marks=pytest.mark.slow),
                                          pytest.param(3, 0.0, marks=pytest.mark.slow)])  # the ensemble's LCB by default, all four in test-all
def test_every_objective_gradient_matches_finite_differences(k, kappa):
    from activegrasp.active.arms import UncertaintyObjective

    m, obj = _model(k)
    q0 = m.sample_prior(obj, 6, torch.Generator().manual_seed(1))[0].double()
    for objective in (MapObjective(m, 0.5, kappa), UncertaintyObjective(m)):
        f = objective.bind(obj)
        # the uncertainty objective has a kink at p = 0.5; away from it both are smooth
        assert torch.autograd.gradcheck(lambda q, f=f: f(q).value, (q0.clone().requires_grad_(True),), eps=1e-6, atol=1e-5)
    u = m.heads_copy().at_object(obj)
    for name in ("bald", "spread", "entropy"):
        if k > 1:
            assert torch.autograd.gradcheck(lambda q, name=name: u.uncertainty(q)[name], (q0.clone().requires_grad_(True),), eps=1e-6, atol=1e-5)


def test_an_ensemble_of_one_is_the_single_network():
    torch.manual_seed(3)
    m = GraspModel(1)
    torch.manual_seed(3)
    from activegrasp.models import VoxelEncoder

    VoxelEncoder()  # the model draws its encoder first, then the classifier, from the same stream
    single = SuccessClassifier()
    q, obj = torch.randn(9, 14), torch.randn(9, 103)
    assert torch.allclose(m.member_logits(q, obj)[0], single(m._norm_q(q), obj), atol=1e-6)
    assert torch.allclose(m.logit_success(q, obj), single(m._norm_q(q), obj), atol=1e-6)
    assert torch.allclose(m.log_p_success(q, obj), torch.nn.functional.logsigmoid(single(m._norm_q(q), obj)), atol=1e-6)
    assert m.kind == "network" and m.n_members == 1


def test_a_version_2_checkpoint_loads_as_an_ensemble_of_one(tmp_path):
    torch.manual_seed(4)
    m = GraspModel(1)
    single = SuccessClassifier()
    sd = {k: v for k, v in m.state_dict().items() if not k.startswith("classifier.")}
    sd.update({f"classifier.{k}": v for k, v in single.state_dict().items()})
    blob = {"format": "activegrasp.model", "format_version": 2, "config": "{}", "datasets": "[]", "metrics": "{}",
            "provenance": "{}", "state_dict": sd}
    torch.save(blob, tmp_path / "v2.pt")
    loaded, info = load_model(tmp_path / "v2.pt")
    assert info["kind"] == "network" and info["n_members"] == 1 and info["format_version"] == 2
    q, obj = torch.randn(5, 14), torch.randn(5, 103)
    with torch.no_grad():
        assert torch.allclose(loaded.member_logits(q, obj)[0], single(loaded._norm_q(q), obj), atol=1e-6)
    blob["kind"], blob["n_members"], blob["format_version"] = "network", 3, 3  # a kind that contradicts its count
    torch.save(blob, tmp_path / "bad.pt")
    with pytest.raises(ModelError, match="kind"):
        load_model(tmp_path / "bad.pt")


def test_ensemble_checkpoint_round_trip_and_members(tmp_path):
    m, obj = _model(3, dtype=torch.float32)
    save_model(tmp_path / "e.pt", m, {}, [], {})
    loaded, info = load_model(tmp_path / "e.pt")
    assert info["kind"] == "ensemble" and info["n_members"] == 3 and loaded.kind == "ensemble"
    q = torch.randn(4, 14)
    with torch.no_grad():
        logits = loaded.member_logits(q, obj)
        assert torch.equal(logits, m.member_logits(q, obj))
        for k in range(3):
            assert torch.allclose(loaded.member(k).member_logits(q, obj)[0], logits[k], atol=1e-6)
        assert torch.allclose(loaded.p_success(q, obj), torch.sigmoid(logits).mean(0), atol=1e-6)


def test_bootstrap_members_fit_their_own_resamples_and_are_reproducible():
    torch.manual_seed(0)
    n = 400
    q = torch.randn(n, 14)
    y = (q[:, 0] + 0.3 * torch.randn(n) > 0).long()
    d = HeadData(q=q, obj=torch.randn(1, 103).expand(n, -1).clone(), y=y, prior=y == 1)
    draws = member_draws(n, 3, 7, bootstrap=True)
    assert len(draws) == 3 and all(len(x) == n for x in draws)
    assert len({tuple(x[:20].tolist()) for x in draws}) == 3  # each member its own resample
    assert member_draws(n, 1, 7, bootstrap=True) is None  # one network fits everything
    cfg = HeadUpdateConfig(epochs=15, lr=3e-3, batch_size=32, seed=7, bootstrap=True)
    models = []
    for _ in range(2):
        torch.manual_seed(1)
        m = GraspModel(3)
        m.set_normalisation(q, torch.rand(4, 3))
        update_heads(m, d, cfg)
        models.append(m)
    with torch.no_grad():
        a, b = models[0].member_logits(q, d.obj), models[1].member_logits(q, d.obj)
    assert torch.equal(a, b)  # the same seed, the same ensemble
    assert (a[0] - a[1]).abs().mean() > 1e-3  # the members differ
    acc = ((torch.sigmoid(a) > 0.5).long() == y).float().mean(1)
    assert (acc > 0.8).all()  # and each learned the rule


def test_best_of_n_ranks_optimised_starts_and_prior_samples_by_one_objective():
    m, obj = _model(3, dtype=torch.float32)
    size = np.array([0.08, 0.06, 0.15])
    both = MapPlanner(m, MapConfig(n_starts=4, max_iter=5, n_candidates=20, pessimism=1.0)).plan(obj, size, seed=2)
    assert len(both.q) == 24 and np.all(np.diff(both.value) <= 0)
    assert "log_p_lcb" in both.terms and np.all(both.terms["log_p_lcb"] <= both.terms["log_p_success"] + 1e-12)
    only = MapPlanner(m, MapConfig(n_starts=0, n_candidates=20, pessimism=1.0)).plan(obj, size, seed=2)
    assert len(only.q) == 20 and set(map(tuple, only.q)) <= set(map(tuple, both.q))  # the same samples, scored alike
    again = MapPlanner(m, MapConfig(n_starts=0, n_candidates=20, pessimism=1.0)).plan(obj, size, seed=2)
    assert np.array_equal(only.q, again.q)
    with pytest.raises(Exception, match="nothing to plan"):
        MapConfig(n_starts=0, n_candidates=0)


def test_a_start_pool_optimises_the_best_ranked_prior_samples():
    """start_pool N: N prior samples ranked by the objective, the best n_starts of them optimised; the starts
    are the pool's top values, so no optimised start begins below the pool's n_starts-th best sample."""
    m, obj = _model(3, dtype=torch.float32)
    size = np.array([0.08, 0.06, 0.15])
    planner = MapPlanner(m, MapConfig(n_starts=4, max_iter=5, start_pool=64, pessimism=1.0))
    starts = planner.starts(obj, size, 2, planner.objective)
    pool = MapPlanner(m, MapConfig(n_starts=0, n_candidates=64, pessimism=1.0))
    from activegrasp.planning.map_inference import KEY_POOL, score_candidates
    from activegrasp.rng import child_seed

    ranked = score_candidates(planner.objective, obj, planner.bounds(size),
                              pool.prior_starts(obj, 64, child_seed(2, KEY_POOL) % (2**63)))
    assert starts.shape == (4, 14) and np.array_equal(starts, ranked.q[:4])
    r = planner.plan(obj, size, seed=2)
    assert len(r.q) == 4 and np.all(r.start_value >= ranked.value[3] - 1e-9)
    plain = MapPlanner(m, MapConfig(n_starts=4, max_iter=5, start_pool=4, pessimism=1.0))
    assert np.array_equal(plain.starts(obj, size, 2, plain.objective), plain.prior_starts(obj, 4, 2))  # a pool of n_starts: as before
    with pytest.raises(Exception, match="start_pool"):
        MapConfig(start_pool=-1)


def test_random_priors_are_fixed_networks_added_to_the_members(tiny_dataset, tiny_model, tmp_path):
    """Randomized prior functions: drawn apart (the trained weights start as without them), never trained, saved,
    loaded, split into members and kept by a restart of the heads; a model without them holds nothing of them."""
    from activegrasp.active.updates import restart_heads
    from activegrasp.training import TrainConfig, train_model

    torch.manual_seed(3)
    plain = GraspModel(3)
    torch.manual_seed(3)
    rp = GraspModel(3, random_prior_scale=2.0, random_prior_seed=11)
    assert not any("random_prior" in k for k in plain.state_dict())
    assert {n for n, _ in rp.named_parameters()} == {n for n, _ in plain.named_parameters()}  # the priors are buffers
    assert all(torch.equal(p, dict(plain.named_parameters())[n]) for n, p in rp.named_parameters())
    assert rp.random_prior_scale == 2.0 and plain.random_prior_scale == 0.0
    q, obj = torch.randn(6, 14), torch.randn(1, 103)
    with torch.no_grad():
        diff = rp.member_logits(q, obj) - plain.member_logits(q, obj)
        assert torch.allclose(diff, 2.0 * rp.classifier.random_prior(q, obj.expand(6, -1)), atol=1e-5)
        assert (diff[0] - diff[1]).abs().mean() > 0.05  # each member its own prior network

    fitted = train_model([str(tiny_dataset)], tmp_path / "rp.pt", TrainConfig(epochs=3, heldout_objects=("jar_00",),
                                                                                 random_prior_scale=1.0, ensemble=3),
                         encoder=str(tiny_model[0]), quiet=True)
    model, info = load_model(fitted["model"])
    assert model.random_prior_scale == 1.0 and info["config"]["random_prior_scale"] == 1.0
    fresh = GraspModel(3, 1.0, random_prior_seed=model_seed(info))
    prior_state = {k: v for k, v in model.state_dict().items() if "random_prior" in k}
    assert all(torch.equal(v, fresh.state_dict()[k]) for k, v in prior_state.items())  # untouched by 3 epochs of training
    with torch.no_grad():
        logits = model.member_logits(q, obj)
        assert torch.allclose(model.member(1).member_logits(q, obj)[0], logits[1], atol=1e-6)
    restart_heads(model, "fresh", 5)
    restart_heads(model, "shrink", 5)
    assert all(torch.equal(v, model.state_dict()[k]) for k, v in prior_state.items())


def model_seed(info: dict) -> int:
    from activegrasp.rng import child_seed
    from activegrasp.training.train import KEY_RANDOM_PRIOR

    return child_seed(info["config"]["seed"], KEY_RANDOM_PRIOR) % (2**63)

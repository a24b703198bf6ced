"""Grasp model: shapes, exact gradients, checkpoints, reproducibility, metrics, bad input."""

import json

import h5py
import numpy as np
import pytest
import torch

from activegrasp.errors import DatasetError, ModelError
from activegrasp.metrics import expected_calibration_error, roc_auc, wilson_interval
from activegrasp.models import GraspModel, ShapeCompletionAE, load_model, save_model
from activegrasp.training import TrainConfig, load_grasp_data, train_model


def test_encoder_layer_sizes_follow_the_reference():
    ae = ShapeCompletionAE()
    x = torch.zeros(2, 32, 32, 32)
    sizes = []
    h = x.unsqueeze(1)
    for layer in ae.encoder.convs:
        h = layer(h)
        sizes.append(tuple(h.shape[1:]))
    assert sizes == [(8, 30, 30, 30), (16, 15, 15, 15), (32, 13, 13, 13), (64, 7, 7, 7)]
    assert ae.encoder(x).shape == (2, 100)
    assert ae(x).shape == (2, 32, 32, 32)
    assert all(c[0].bias is None for c in ae.encoder.convs)


class Evil:  # an arbitrary object in a checkpoint must never be unpickled
    pass


def _model64():
    torch.manual_seed(0)
    m = GraspModel().double().eval()
    m.set_normalisation(torch.randn(50, 14, dtype=torch.float64) * 0.3, torch.rand(10, 3, dtype=torch.float64) * 0.2)
    obj = m.object_features(torch.rand(1, 32, 32, 32, dtype=torch.float64).round(), torch.tensor([[0.08, 0.06, 0.15]], dtype=torch.float64))
    return m, obj


@pytest.mark.parametrize("fn", ["p_success", "log_p_success", "log_prior"])
def test_gradients_match_finite_differences(fn):
    m, obj = _model64()
    q = (torch.randn(4, 14, dtype=torch.float64) * 0.3).requires_grad_()
    assert torch.autograd.gradcheck(lambda x: getattr(m, fn)(x, obj), (q,), eps=1e-6, atol=1e-5)


def test_prior_samples_and_density_are_consistent():
    m, obj = _model64()
    s = m.sample_prior(obj, 2000, torch.Generator().manual_seed(0))
    assert s.shape == (1, 2000, 14)
    lp = m.log_prior(s[0], obj)
    assert torch.isfinite(lp).all()
    # samples are more likely under the prior than points far away from them
    far = s[0] + 5.0 * m.q_std
    assert lp.mean() > m.log_prior(far, obj).mean() + 10


def test_trained_model_summary_and_files(tiny_model):
    path, summary = tiny_model
    for split in ("train", "heldout"):
        for k in ("roc_auc", "accuracy", "brier", "ece", "mdn_nll"):
            assert f"{split}.{k}" in summary
    assert summary["heldout_objects"] == ["jar_00"] and "jar_00" not in summary["train_objects"]
    stem = path.with_suffix("")
    for suffix in (".curves.csv", ".curves.png", ".metrics.json"):
        assert stem.with_name(stem.name + suffix).stat().st_size > 100
    assert json.loads(stem.with_name(stem.name + ".metrics.json").read_text())["heldout.n"] == summary["heldout.n"]


def test_save_load_gives_identical_outputs(tiny_model, tmp_path):
    path, _ = tiny_model
    m, info = load_model(path)
    assert info["datasets"][0]["sha256"] and len(info["datasets"][0]["sha256"]) == 64
    assert info["config"]["heldout_objects_resolved"] == ["jar_00"]
    obj = m.object_features(torch.zeros(1, 32, 32, 32), torch.tensor([[0.1, 0.05, 0.2]]))
    q = torch.randn(8, 14) * 0.1
    save_model(tmp_path / "copy.pt", m, info["config"], info["datasets"], info["metrics"])
    m2, _ = load_model(tmp_path / "copy.pt")
    assert torch.equal(m.p_success(q, obj), m2.p_success(q, obj))
    assert torch.equal(m.log_prior(q, obj), m2.log_prior(q, obj))


def test_same_seed_same_model(tiny_dataset, tmp_path):
    cfg = TrainConfig(epochs=2, ae_epochs=1, seed=3)
    train_model([str(tiny_dataset)], tmp_path / "a.pt", cfg, quiet=True)
    train_model([str(tiny_dataset)], tmp_path / "b.pt", cfg, quiet=True)
    a, _ = load_model(tmp_path / "a.pt")
    b, _ = load_model(tmp_path / "b.pt")
    for (k, va), (_, vb) in zip(a.state_dict().items(), b.state_dict().items(), strict=False):
        assert torch.equal(va, vb), k


def test_encoder_reuse_skips_pretraining(tiny_dataset, tiny_model, tmp_path):
    path, _ = tiny_model
    s = train_model([str(tiny_dataset)], tmp_path / "r.pt", TrainConfig(epochs=2, ae_epochs=5), encoder=str(path), quiet=True)
    a, _ = load_model(path)
    b, _ = load_model(tmp_path / "r.pt")
    for k, v in a.encoder.state_dict().items():
        assert torch.equal(v, b.encoder.state_dict()[k])
    header = open(s["curves_csv"]).readline().strip().split(",")
    assert "ae_loss" not in header and "clf_train_loss" in header  # no autoencoder epoch ran


def test_checkpoints_of_other_formats_are_refused(tmp_path, tiny_model):
    bad = tmp_path / "bad.pt"
    bad.write_text("hello")
    with pytest.raises(ModelError, match="not an activegrasp model"):
        load_model(bad)
    torch.save({"format": "activegrasp.model", "format_version": 7}, tmp_path / "v7.pt")
    with pytest.raises(ModelError, match="version 7"):
        load_model(tmp_path / "v7.pt")
    torch.save({"format": "activegrasp.model", "format_version": 1, "x": Evil()}, tmp_path / "evil.pt")
    with pytest.raises(ModelError):
        load_model(tmp_path / "evil.pt")


def test_datasets_without_both_labels_are_refused(tmp_path):
    from activegrasp.collect import CollectConfig, collect

    out = tmp_path / "fails.h5"
    collect(CollectConfig(objects=("bowl_01",), scenes_per_object=1, grasps_per_scene=2, seed=0), out, quiet=True)
    with pytest.raises(DatasetError, match="no successful grasp"):
        load_grasp_data([out])


def test_empty_and_foreign_datasets_are_refused(tmp_path, tiny_dataset):
    from activegrasp.data.store import GraspStore

    with GraspStore.open(tmp_path / "empty.h5", {"empty": True}):
        pass
    with pytest.raises(DatasetError, match="no grasps"):
        load_grasp_data([tmp_path / "empty.h5"])
    from activegrasp.data.store import FORMAT_VERSION

    future = tmp_path / "future.h5"  # a version this code does not know
    future.write_bytes(tiny_dataset.read_bytes())
    with h5py.File(future, "a") as f:
        f.attrs["format_version"] = FORMAT_VERSION + 1
    with pytest.raises(DatasetError, match=f"version {FORMAT_VERSION + 1}"):
        load_grasp_data([tiny_dataset, future])


def test_metrics_against_definitions():
    rng = np.random.default_rng(0)
    y = rng.integers(0, 2, 200)
    s = rng.random(200) + 0.3 * y
    pairs = [(a > b) + 0.5 * (a == b) for a in s[y == 1] for b in s[y == 0]]
    assert roc_auc(y, s) == pytest.approx(np.mean(pairs))
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-3)
    lo, hi = wilson_interval(5, 10)
    assert (lo, hi) == pytest.approx((0.2366, 0.7634), abs=1e-3)
    p = rng.random(20000)
    assert expected_calibration_error(rng.random(20000) < p, p) < 0.02


def test_a_constant_dimension_cannot_blow_up_the_prior():
    """Regression: the standardisation floored each std at 1e-3, so with thumb j0 constant in the
    data log p(q | z) fell by ~1e4 for a 0.05 rad move and every MAP start ended at that value."""
    from activegrasp.geometry.grasp import CONFIG_WIDTH
    from activegrasp.models.grasp_model import STD_FLOOR_SHARE

    torch.manual_seed(0)
    q = torch.randn(500, 14) * 0.2
    q[:, 12] = 1.396  # every thumb j0 the same, as the old heuristic stored it
    m = GraspModel().eval()
    m.set_normalisation(q, torch.rand(20, 3) * 0.2 + 0.05)
    assert float(m.q_std[12]) == pytest.approx(STD_FLOOR_SHARE * CONFIG_WIDTH[12])
    assert float(m.q_std[12]) > 0.05
    obj = m.object_features(torch.zeros(1, 32, 32, 32), torch.tensor([[0.1, 0.05, 0.2]]))
    x = q[:1].clone().double().requires_grad_()
    m64 = m.double()
    (g,) = torch.autograd.grad(m64.log_prior(x, obj.double()).sum(), x)
    assert abs(float(g[0, 12])) < 100 * float(g[0, :12].abs().max() + 1)  # same order as the others


def test_warm_start_update_keeps_encoder_and_standardisation(tiny_dataset, tiny_model):
    from activegrasp.training import HeadUpdateConfig, head_data, update_heads

    m, _ = load_model(tiny_model[0])
    data = load_grasp_data([str(tiny_dataset)])
    obj_all = m.object_features(torch.from_numpy(data.voxels).float(), torch.from_numpy(data.sizes))
    d = head_data(data, np.arange(len(data.labels)), obj_all)
    frozen = {k: v.clone() for k, v in m.state_dict().items() if k.startswith("encoder") or k in ("q_mean", "q_std", "size_mean", "size_std")}
    heads = {k: v.clone() for k, v in m.state_dict().items() if k.startswith(("classifier", "prior"))}
    curve = update_heads(m, d, HeadUpdateConfig(epochs=2, lr=1e-3, prior_lr=1e-3, batch_size=16, seed=0))
    assert len(curve) == 2 and all("clf_train_loss" in r and "prior_train_nll" in r for r in curve)
    state = m.state_dict()
    assert all(torch.equal(v, state[k]) for k, v in frozen.items())
    assert any(not torch.equal(v, state[k]) for k, v in heads.items())
    # same seed, same start: same result
    m2, _ = load_model(tiny_model[0])
    update_heads(m2, d, HeadUpdateConfig(epochs=2, lr=1e-3, prior_lr=1e-3, batch_size=16, seed=0))
    assert all(torch.equal(v, m2.state_dict()[k]) for k, v in state.items())


def test_the_channels_last_decoder_computes_what_the_default_layout_does():
    """The decoder's output convolution runs in channels-last (a faster backward on the CPU): the same
    outputs and weight gradients as the default layout, to float32 rounding."""
    from activegrasp.models.networks import ShapeCompletionAE

    torch.manual_seed(0)
    ae = ShapeCompletionAE().eval()
    x = (torch.rand(3, 32, 32, 32) < 0.05).float()
    y = (torch.rand(3, 32, 32, 32) < 0.1).float()
    d = ae.decoder

    def grads(out):
        ae.zero_grad()
        torch.nn.functional.binary_cross_entropy_with_logits(out, y).backward()
        return out.detach(), d.out.weight.grad.clone(), d.net[0].weight.grad.clone()

    fast = grads(ae(x))
    slow = grads(d.out(d.net(d.fc(ae.encoder(x)).view(-1, 1, 7, 7, 7)).contiguous()).squeeze(1))
    for a, b in zip(fast, slow, strict=True):
        assert torch.allclose(a, b, rtol=1e-4, atol=1e-6)

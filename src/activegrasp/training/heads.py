"""Warm-start updates of the success classifier and the MDN prior on cached object inputs.

The one way the heads are fitted: full supervised training (90 epochs, step schedule) and the
active learner's online updates (5 epochs at 1e-5, batch 16) both call :func:`update_heads`. The
encoder and the standardisation are frozen: they are fixed when a model is first trained and never
touched here, so the object inputs of a scene can be computed once and cached.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from activegrasp.errors import ParameterError
from activegrasp.metrics import classification_metrics
from activegrasp.models.grasp_model import GraspModel
from activegrasp.rng import child_seed
from activegrasp.training.schedule import SCHEDULES, lr_at, run_batches, run_epoch

KEY_MEMBER, KEY_BOOTSTRAP, KEY_BOOTSTRAP_REST = 0x3E3B, 0xB007, 0xB008


@dataclass(frozen=True)
class HeadUpdateConfig:
    """Defaults are the active learner's online update (paper / ref section 5)."""

    epochs: int = 5
    lr: float = 1e-5
    prior_lr: float = 1e-5
    batch_size: int = 16
    prior_batch_size: int = 16
    schedule: str = "constant"
    pos_weight: float = 1.0  # weight of the success term of the classifier's loss
    seed: int = 0
    bootstrap: bool = False
    """each member of an ensemble fits its own resample (with replacement) of the grasps; else every
    member sees all of them, in its own order. One network always sees all of them."""
    common: int = 0
    """with ``bootstrap``: the first ``common`` grasps (the heuristic ones) are resampled from a stream of their
    own and the rest from another, so a fit with and without the rest sees the same resample of them"""
    patience: int = 0
    """> 0: early stopping on the held-out grasps (which must be given): each head stops after ``patience``
    epochs without a better held-out loss and keeps its best weights, those it started from included"""

    def __post_init__(self) -> None:
        for k in ("epochs", "batch_size", "prior_batch_size"):
            if not isinstance(getattr(self, k), int) or getattr(self, k) < 1:
                raise ParameterError(k, f"must be a positive integer, got {getattr(self, k)!r}")
        for k in ("lr", "prior_lr", "pos_weight"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(k, f"must be a positive finite number, got {v}")
        for k in ("common", "patience"):
            if not isinstance(getattr(self, k), int) or getattr(self, k) < 0:
                raise ParameterError(k, f"must be a non-negative integer, got {getattr(self, k)!r}")
        if self.schedule not in SCHEDULES:
            raise ParameterError("schedule", f"must be one of {', '.join(SCHEDULES)}, got {self.schedule!r}")


@dataclass
class HeadData:
    """Grasps with their cached object inputs: (N, 14) q, (N, F) object input, (N,) labels, and
    (N,) which of them the prior is fitted to."""

    q: torch.Tensor
    obj: torch.Tensor
    y: torch.Tensor
    prior: torch.Tensor

    def __len__(self) -> int:
        return len(self.y)


def _adam(params, lr: float) -> torch.optim.Optimizer:
    """Adam with the fused kernel where torch has one (CPU and CUDA): the heads are small, so the
    per-parameter Python loop of the default Adam is half of an online update's time."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):
        return torch.optim.Adam(params, lr=lr, foreach=True)


def _clf_eval(model: GraspModel, d: HeadData) -> tuple[float, np.ndarray]:
    with torch.no_grad():
        logit = model.logit_success(d.q, d.obj)
        loss = float(nn.functional.binary_cross_entropy_with_logits(logit, d.y.float()))
    return loss, torch.sigmoid(logit).cpu().numpy()


def member_draws(n: int, n_members: int, seed: int, bootstrap: bool, common: int = 0) -> list[torch.Tensor] | None:
    """Each member's resample of ``range(n)`` (with replacement, seeded per member), or None: all.
    ``common`` > 0: ``range(common)`` and the rest are resampled apart, the first from the stream a fit of
    ``common`` grasps alone uses (common random numbers for fits that differ in the rest)."""
    if not bootstrap or n_members == 1:
        return None

    def gen(key: int, k: int) -> torch.Generator:
        return torch.Generator().manual_seed(child_seed(seed, key, k) % (2**63))

    if not 0 < common < n:
        return [torch.randint(n, (n,), generator=gen(KEY_BOOTSTRAP, k)) for k in range(n_members)]
    return [torch.cat([torch.randint(common, (common,), generator=gen(KEY_BOOTSTRAP, k)),
                       common + torch.randint(n - common, (n - common,), generator=gen(KEY_BOOTSTRAP_REST, k))])
            for k in range(n_members)]


class _Best:
    """Early stopping of one head: its best held-out loss so far and the weights that gave it."""

    def __init__(self, module: nn.Module, loss: float, patience: int) -> None:
        self.module, self.loss, self.patience = module, loss, patience
        self.epoch, self.since = -1, 0  # -1: the weights the fit started from
        self.state = {k: v.detach().clone() for k, v in module.state_dict().items()}

    def step(self, epoch: int, loss: float) -> bool:
        """Record epoch ``epoch``'s held-out loss; True when the head should stop."""
        if loss < self.loss:
            self.loss, self.epoch, self.since = loss, epoch, 0
            self.state = {k: v.detach().clone() for k, v in self.module.state_dict().items()}
        else:
            self.since += 1
        return self.since >= self.patience

    def restore(self, curve: list[dict], key: str) -> None:
        """Load the best weights back; mark their epoch's row of ``curve`` with ``key`` (none: the start was kept)."""
        self.module.load_state_dict(self.state)
        if self.epoch >= 0:
            curve[self.epoch][key] = True


def member_batches(n: int, batch: int, gens: list[torch.Generator], draws: list[torch.Tensor] | None) -> list[torch.Tensor]:
    """One epoch's (K, b) index batches: member k's own shuffle of its resample (or of all n)."""
    perms = [torch.randperm(n, generator=g) for g in gens]
    if draws is not None:
        perms = [d[p] for d, p in zip(draws, perms, strict=True)]
    return [torch.stack([p[i : i + batch] for p in perms]) for i in range(0, n, batch)]


def update_heads(model: GraspModel, train: HeadData, config: HeadUpdateConfig, heldout: HeadData | None = None,
                 progress: Callable = lambda it, desc: it) -> list[dict]:
    """Fit the classifier (every member at once), then the prior, for ``config.epochs`` each,
    starting from the model's current weights. Returns one row per epoch run (training losses;
    held-out loss, ROC-AUC and NLL when ``heldout`` has grasps); with early stopping (``config.patience``)
    the row of each head's kept epoch has ``clf_kept`` / ``prior_kept`` true (none: the start was kept)."""
    if len(train) == 0:
        raise ParameterError("train", "holds no grasp")
    stopping = config.patience > 0
    if stopping and (heldout is None or len(heldout) == 0):
        raise ParameterError("heldout", "holds no grasp; early stopping (patience > 0) needs held-out grasps")
    gen = torch.Generator().manual_seed(config.seed)
    n_members = model.n_members
    # member 0 and the prior draw from the stream a single network always used; the others their own
    gens = [gen] + [torch.Generator().manual_seed(child_seed(config.seed, KEY_MEMBER, k) % (2**63)) for k in range(1, n_members)]
    draws = member_draws(len(train), n_members, config.seed, config.bootstrap, config.common)
    device = train.q.device
    pos_weight = torch.tensor(config.pos_weight, device=device)
    curve = [{"epoch": e} for e in range(config.epochs)]

    y_float = train.y.float()

    def clf_loss(idx: torch.Tensor) -> torch.Tensor:  # (K, b): the sum of the members' mean losses
        logits = model.member_logits(train.q[idx], train.obj[idx])
        return n_members * nn.functional.binary_cross_entropy_with_logits(logits, y_float[idx], pos_weight=pos_weight)

    opt = _adam(model.classifier.parameters(), config.lr)  # Adam is per-weight: the members train independently
    if stopping:
        model.eval()
    best = _Best(model.classifier, _clf_eval(model, heldout)[0], config.patience) if stopping else None
    for epoch in progress(range(config.epochs), "classifier"):
        model.classifier.train()
        curve[epoch]["clf_train_loss"] = run_batches(opt, lr_at(epoch, config.epochs, config.lr, config.schedule),
                                                     member_batches(len(train), config.batch_size, gens, draws),
                                                     clf_loss) / n_members
        model.classifier.eval()
        if heldout is not None and len(heldout):
            curve[epoch]["clf_heldout_loss"], p = _clf_eval(model, heldout)
            curve[epoch]["heldout_roc_auc"] = classification_metrics(heldout.y.cpu().numpy(), p)["roc_auc"]
            if best is not None and best.step(epoch, curve[epoch]["clf_heldout_loss"]):
                break
    if best is not None:
        best.restore(curve, "clf_kept")

    pq, po = train.q[train.prior], train.obj[train.prior]
    hq = heldout.q[heldout.prior] if heldout is not None else None
    ho = heldout.obj[heldout.prior] if heldout is not None else None
    opt = _adam(model.prior.parameters(), config.prior_lr)

    def prior_heldout() -> float:
        with torch.no_grad():
            return float(-model.log_prior(hq, ho).mean())

    best = _Best(model.prior, prior_heldout(), config.patience) if stopping and len(hq) and len(pq) else None
    for epoch in progress(range(config.epochs), "prior"):
        model.prior.train()
        if len(pq):
            curve[epoch]["prior_train_nll"] = run_epoch(
                opt, lr_at(epoch, config.epochs, config.prior_lr, config.schedule), len(pq), config.prior_batch_size,
                gen, lambda idx: -model.log_prior(pq[idx], po[idx]).mean())
        model.prior.eval()
        if hq is not None and len(hq):
            curve[epoch]["prior_heldout_nll"] = prior_heldout()
            if best is not None and best.step(epoch, curve[epoch]["prior_heldout_nll"]):
                break
    if best is not None:
        best.restore(curve, "prior_kept")
    model.eval()
    return [row for row in curve if len(row) > 1]


def head_metrics(model: GraspModel, d: HeadData, prefix: str) -> dict[str, float]:
    """Classification metrics and the prior's NLL of ``d``, keys ``prefix.name``."""
    if len(d) == 0:
        return {}
    _, p = _clf_eval(model, d)
    y = d.y.cpu().numpy()
    out = {f"{prefix}.{k}": v for k, v in classification_metrics(y, p).items()}
    with torch.no_grad():
        out[f"{prefix}.mdn_nll"] = float(-model.log_prior(d.q[d.prior], d.obj[d.prior]).mean()) if d.prior.any() else float("nan")
        if model.n_members > 1:  # each member alone, and the ensemble's uncertainty on these grasps
            members = torch.sigmoid(model.member_logits(d.q, d.obj)).cpu().numpy()
            m = [classification_metrics(y, pk) for pk in members]
            for k in ("roc_auc", "ece", "brier"):
                vals = [r[k] for r in m]
                out[f"{prefix}.member_{k}_mean"] = float(np.mean(vals))
                out[f"{prefix}.member_{k}_range"] = [float(np.min(vals)), float(np.max(vals))]
            u = model.uncertainty(d.q, d.obj)
            out[f"{prefix}.bald_mean"] = float(u["bald"].mean())
            out[f"{prefix}.spread_mean"] = float(u["spread"].mean())
    return out

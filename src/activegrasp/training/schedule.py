"""Minibatch epochs and learning-rate schedules shared by every fit in :mod:`activegrasp.training`."""

from __future__ import annotations

from collections.abc import Callable

import torch

SCHEDULES = ("step", "constant")


def lr_at(epoch: int, epochs: int, lr: float, schedule: str = "step") -> float:
    """``step``: divided by 10 at 1/3 and 2/3 of the epochs (the authors' 1e-3 / 1e-4 / 1e-5 at
    epochs 0 / 30 / 60 of 90); ``constant``: ``lr`` throughout."""
    if schedule == "constant":
        return lr
    return lr * (0.1 ** int(3 * epoch / max(epochs, 1)))


def batches(n: int, size: int, gen: torch.Generator) -> list[torch.Tensor]:
    """A seeded shuffle of ``range(n)`` cut into batches of ``size``."""
    perm = torch.randperm(n, generator=gen)
    return [perm[i : i + size] for i in range(0, n, size)]


def run_epoch(opt: torch.optim.Optimizer, lr: float, n: int, batch: int, gen: torch.Generator,
              loss_of: Callable[[torch.Tensor], torch.Tensor], min_batch: int = 1) -> float:
    """One epoch of minibatch steps at learning rate ``lr``; returns the mean loss per sample.
    Batches smaller than ``min_batch`` are skipped (batch norm needs two samples)."""
    return run_batches(opt, lr, batches(n, batch, gen), loss_of, min_batch)


def run_batches(opt: torch.optim.Optimizer, lr: float, index_batches: list[torch.Tensor],
                loss_of: Callable[[torch.Tensor], torch.Tensor], min_batch: int = 1) -> float:
    """Minibatch steps over ``index_batches`` ((b,) or (K, b): one row per ensemble member) at
    learning rate ``lr``; returns the mean loss per sample (per row)."""
    for g in opt.param_groups:
        g["lr"] = lr
    total, seen = torch.zeros(()), 0
    for idx in index_batches:
        b = idx.shape[-1]
        if b < min_batch:
            continue
        loss = loss_of(idx)
        opt.zero_grad()
        loss.backward()
        opt.step()
        total += loss.detach().cpu() * b  # no per-batch .item(): it costs more than the step
        seen += b
    return float(total) / max(1, seen)

"""The bandit paid by what a label teaches the planner (the recipe's ``reward = "judge-gain"``; issue 31's variant 7).

The surprise reward |y - p| pays a label for being unexpected, which is not what it adds to the planner (Hsu &
Lin, AAAI 2015: a bandit over query strategies works when its reward estimates the test gain). Here a label is
paid by its first-order gain on the judge set (:mod:`activegrasp.active.judge`: the planner's own grasps on
held-out objects, labelled): a small gradient step on label i's log-loss changes the judge set's log-loss by
-eta <g_J, g_i>, with g the gradients over the classifier's weights, every member's loss summed (the influence
estimate of TracIn, Pruthi et al., NeurIPS 2020, at the current weights). Gains are tiny and of no fixed scale,
so each round's labels are paid their rank among the round's: (rank) / (n - 1) in [0, 1], ties sharing the
mean rank; a query with no free grasp (no label) is paid 0 and ranks with none. Before the first judge set
exists (the rounds before the first full update) the labels are ranked by their surprise instead.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.stats import rankdata

from activegrasp.models.grasp_model import GraspModel
from activegrasp.planning.map_inference import one_thread


def label_gains(model: GraspModel, judge: tuple, labels: tuple) -> np.ndarray:
    """(N,) first-order gain of each label (q, y, obj) on the judge set (q, y, obj): <g_J, g_i>, larger is better."""
    params = [p for p in model.classifier.parameters()]
    if not len(labels[0]):
        return np.zeros(0)
    was = [p.requires_grad for p in params]
    try:
        with one_thread(), torch.enable_grad():
            for p in params:
                p.requires_grad_(True)
            g_judge = torch.autograd.grad(_log_loss(model, *judge), params)
            out = []
            for i in range(len(labels[0])):
                g = torch.autograd.grad(_log_loss(model, labels[0][i : i + 1], labels[1][i : i + 1], labels[2][i : i + 1]), params)
                out.append(float(sum((a.double() * b.double()).sum() for a, b in zip(g_judge, g, strict=True))))
    finally:
        for p, w in zip(params, was, strict=True):
            p.requires_grad_(w)
    return np.asarray(out, dtype=np.float64)


def _log_loss(model: GraspModel, q, y, obj) -> torch.Tensor:
    """Every member's mean log-loss on (q, y, obj), summed over the members."""
    dev = model.q_mean.device
    logits = model.member_logits(torch.as_tensor(np.asarray(q), dtype=torch.float32, device=dev), obj.to(dev))
    target = torch.as_tensor(np.asarray(y), dtype=torch.float32, device=dev).expand_as(logits)
    return torch.nn.functional.binary_cross_entropy_with_logits(logits, target, reduction="none").mean(-1).sum()


def rank_rewards(scores: np.ndarray, labelled: np.ndarray) -> np.ndarray:
    """(N,) rewards in [0, 1]: the labelled queries' ``scores`` as ranks among themselves (ties: the mean rank),
    0 for the others; a round with one label pays it 0.5."""
    out = np.zeros(len(scores), dtype=np.float64)
    idx = np.flatnonzero(labelled)
    if len(idx) == 1:
        out[idx] = 0.5
    elif len(idx) > 1:
        out[idx] = (rankdata(np.asarray(scores, dtype=np.float64)[idx]) - 1.0) / (len(idx) - 1)
    return out

"""Planning objectives' values and exact gradients in NumPy, for L-BFGS-B's inner loop.

Written here rather than taken from autograd because a plan is about 44 evaluations on a (16, 14) batch and
torch's per-operation dispatch, not arithmetic, was 81 % of a plan (1.4 ms an evaluation for one network,
2.2 ms for five members' lower bound; ``benchmarks/bench_plan.py`` measures both ways in one run).
:class:`NumpyHeads` is both heads of a model's float64 copy at one object, forward and backward; an objective
that mixes in :class:`NumpyGradient` writes its value as a function of the member logits and the log prior
with the two gradients (the MAP objective, max uncertainty, BALD, one member's), and the optimiser takes it.
The torch objective still gives the starts' and the final values and the reported terms. Equal to the torch
objective and its autograd gradient to rounding (``tests/test_numpy_objective.py``), not bit for bit: the
sums run in another order.
"""

from __future__ import annotations

import math
import os

import numpy as np
import torch
from scipy.special import expit, log_expit, logsumexp, softmax

AUTOGRAD_ENV = "ACTIVEGRASP_AUTOGRAD_PLANNING"  # set (to 1): every process's optimiser takes autograd's gradient
LN_EPS = 1e-5  # nn.functional.layer_norm's default, as the stacked layers use it
LCB_EPS = 1e-12  # as lcb_log_p_success


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().cpu().to(torch.float64).numpy()


class _Layer:
    """One stacked bias-free linear layer with its LayerNorm and ReLU: (K, B, in) -> (K, B, out); ``add``: a
    constant (K, 1, out) term of the linear part (the inputs held fixed, multiplied once)."""

    def __init__(self, w: np.ndarray, g: np.ndarray, b: np.ndarray, add: np.ndarray | None = None) -> None:
        self.w, self.wt, self.g, self.b, self.add = w, np.swapaxes(w, -1, -2), g, b, add

    @classmethod
    def of(cls, layer) -> _Layer:
        return cls(_np(layer.weight), _np(layer.ln_weight), _np(layer.ln_bias))

    def forward(self, x: np.ndarray) -> tuple[np.ndarray, tuple]:
        a = x @ self.w if self.add is None else x @ self.w + self.add
        d = a - a.mean(-1, keepdims=True)
        inv = 1.0 / np.sqrt((d * d).mean(-1, keepdims=True) + LN_EPS)
        y = d * inv
        pre = y * self.g + self.b
        return np.maximum(pre, 0.0), (y, inv, pre > 0)

    def backward(self, grad: np.ndarray, cache: tuple) -> np.ndarray:
        """d/d(input) from d/d(output)."""
        y, inv, on = cache
        dy = grad * on * self.g
        da = inv * (dy - dy.mean(-1, keepdims=True) - y * (dy * y).mean(-1, keepdims=True))
        return da @ self.wt


class _Classifier:
    """One stacked classifier's configuration branch and fusion at a fixed (K, 1, 64) object embedding, in NumPy:
    (K, B, 14) standardised configurations -> (K, B) logits, and back."""

    def __init__(self, c, emb: np.ndarray) -> None:
        n = emb.shape[-1]
        w = _np(c.fuse1.weight)  # (K, 64 + 8, 64): its object rows multiply a constant, once
        self.layers = (_Layer.of(c.cfg1), _Layer.of(c.cfg2),
                       _Layer(w[:, n:, :], _np(c.fuse1.ln_weight), _np(c.fuse1.ln_bias), add=emb @ w[:, :n, :]),
                       _Layer.of(c.fuse2))
        self.out = _np(c.out)  # (K, 32, 1)

    def forward(self, x: np.ndarray) -> tuple[np.ndarray, list]:
        caches = []
        for layer in self.layers:
            x, cache = layer.forward(x)
            caches.append(cache)
        return (x @ self.out)[..., 0], caches

    def backward(self, d_logits: np.ndarray, caches: list) -> np.ndarray:
        """The (K, B, 14) gradient in the standardised configurations from the (K, B) one in the logits."""
        g = d_logits[..., None] * np.swapaxes(self.out, -1, -2)
        for layer, c in zip(reversed(self.layers), reversed(caches), strict=True):
            g = layer.backward(g, c)
        return g


class NumpyHeads:
    """Both heads of one model's float64 copy at one (1, F) object input, in NumPy: :meth:`forward` gives the (K, B)
    member logits and the (B,) log prior of (B, 14) configurations, :meth:`backward` the (B, 14) gradient of any
    function of them from its gradients in the logits and the log prior. Members with randomized prior functions
    add beta times their prior network's logits (:class:`activegrasp.models.networks.EnsembleClassifier`)."""

    def __init__(self, heads, obj: torch.Tensor) -> None:
        from activegrasp.models.grasp_model import ObjectHeads
        from activegrasp.models.networks import EMBED_DIM

        h = ObjectHeads(heads, obj.to(torch.float64))
        c = heads.classifier
        self.q_mean, self.q_std = _np(heads.q_mean), _np(heads.q_std)
        emb = _np(h.embedding)  # (K, 1, 64): the object branch of every member (then the prior networks', if any)
        self.own = _Classifier(c, emb[..., :EMBED_DIM])
        self.random_prior = None if c.random_prior is None else \
            (float(c.random_prior_scale), _Classifier(c.random_prior, emb[..., EMBED_DIM:]))
        self.mean, self.inv_std, self.const = _np(h.mean), _np(h.inv_std), _np(h.const)  # (1, C, 14) x 2, (1, C)
        self.k = self.own.out.shape[0]

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple]:
        """(B, 14) configurations -> (K, B) logits, (B,) log p(q | z), and what :meth:`backward` needs."""
        u = (q - self.q_mean) / self.q_std  # (B, 14)
        x = np.broadcast_to(u, (self.k, *u.shape))
        logits, caches = self.own.forward(x)
        rp_caches = None
        if self.random_prior is not None:
            beta, net = self.random_prior
            rp_logits, rp_caches = net.forward(x)
            logits = logits + beta * rp_logits
        z = (u[:, None, :] - self.mean) * self.inv_std  # (B, C, 14)
        e = self.const - 0.5 * (z * z).sum(-1)  # (B, C)
        return logits, logsumexp(e, axis=-1), (caches, rp_caches, z, e)

    def backward(self, cache: tuple, d_logits: np.ndarray, d_log_prior: np.ndarray) -> np.ndarray:
        """The (B, 14) gradient in q from the (K, B) gradient in the logits and the (B,) one in the log prior."""
        caches, rp_caches, z, e = cache
        g = self.own.backward(d_logits, caches)
        if self.random_prior is not None:
            beta, net = self.random_prior
            g = g + net.backward(beta * d_logits, rp_caches)
        du = g.sum(0) - d_log_prior[:, None] * (softmax(e, axis=-1)[..., None] * z * self.inv_std).sum(1)
        return du / self.q_std


def log_mean_p(logits: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, B) logits -> (B,) log of the members' mean p and its (K, B) gradient."""
    ls = log_expit(logits)
    return logsumexp(ls, axis=0) - math.log(logits.shape[0]), softmax(ls, axis=0) * expit(-logits)


def lcb(logits: np.ndarray, kappa: float) -> tuple[np.ndarray, np.ndarray]:
    """(K, B) logits -> (B,) log sigmoid(mean_k l_k - kappa std_k l_k) and its (K, B) gradient."""
    k = logits.shape[0]
    d = logits - logits.mean(0)
    sd = np.sqrt((d * d).mean(0) + LCB_EPS)
    t = logits.mean(0) - kappa * sd
    return log_expit(t), expit(-t) * (1.0 / k - kappa * d / (k * sd))


def bald(logits: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, B) logits -> (B,) BALD H(mean p) - mean_k H(p_k) [nats] and its (K, B) gradient,
    p_k (1 - p_k) (l_k - logit(mean p)) / K; zero for one member."""
    lp, lq = log_expit(logits), log_expit(-logits)
    k = logits.shape[0]
    lpm, lqm = logsumexp(lp, axis=0) - math.log(k), logsumexp(lq, axis=0) - math.log(k)

    def entropy(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return -(np.exp(a) * a + np.exp(b) * b)

    if k == 1:
        return np.zeros(logits.shape[1]), np.zeros_like(logits)
    return entropy(lpm, lqm) - entropy(lp, lq).mean(0), np.exp(lp + lq) * (logits - (lpm - lqm)) / k


class NumpyGradient:
    """What an objective with a float64 ``heads`` (:class:`activegrasp.planning.map_inference.Float64Heads`) adds to
    give the optimiser its value and gradient in NumPy: it defines ``numpy_terms(heads, obj)``, a function of the
    (K, B) logits and the (B,) log prior returning the (B,) value and its gradients in both. Set
    ``numpy_gradient`` False for autograd's gradient instead (they agree to rounding)."""

    numpy_gradient = not os.environ.get(AUTOGRAD_ENV)

    def bind_numpy(self, obj: torch.Tensor):
        """``(B, 14) array -> ((B,) values, (B, 14) gradients)`` at ``obj``, or None when ``numpy_gradient`` is off."""
        if not self.numpy_gradient:
            return None
        heads = NumpyHeads(self.heads.get(), obj)
        terms = self.numpy_terms(heads, obj)

        def value_and_gradient(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            logits, log_prior, cache = heads.forward(q)
            value, d_logits, d_log_prior = terms(logits, log_prior)
            return value, heads.backward(cache, d_logits, d_log_prior)

        return value_and_gradient

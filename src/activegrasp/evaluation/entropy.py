"""Diversity of grasp sets: differential entropy of a Gaussian fit (paper Tables II-III).

H = 0.5 ln((2 pi e)^d det S) [nats] of the sample covariance S of the 14-D configurations, the 6-D
palm poses (position and angles) and the 8-D preshape joints. Against a reference set (heuristic
grasps), the paper's protocol: random subsets of the reference of the same size as the data, the
mean and standard deviation of their entropies. Each dimension's marginal entropy is reported
beside the joint one, so it shows which dimensions drive a comparison.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from activegrasp.data.store import open_for_reading, read_table
from activegrasp.errors import DatasetError, ParameterError
from activegrasp.geometry.grasp import CONFIG_NAMES

BLOCKS = {"config": slice(0, 14), "palm_pose": slice(0, 6), "joints": slice(6, 14)}


def gaussian_entropy(x: np.ndarray, what: str = "data") -> float:
    """Differential entropy [nats] of a Gaussian fitted to (N, d) samples; a clear error when there
    are too few samples for the dimension or the covariance is singular."""
    x = np.asarray(x, dtype=np.float64)
    n, d = x.shape
    if n <= d:
        raise DatasetError(f"{what}: {n} samples are too few for a {d}-D Gaussian fit (need more than {d})")
    if not np.all(np.isfinite(x)):
        raise DatasetError(f"{what}: the samples hold NaN or infinite values")
    sign, logdet = np.linalg.slogdet(np.atleast_2d(np.cov(x.T)))
    if sign <= 0 or not np.isfinite(logdet):
        std = x.std(0)
        flat = [CONFIG_NAMES[i] if d == 14 else str(i) for i in np.flatnonzero(std < 1e-12)]
        raise DatasetError(f"{what}: the covariance is singular (degenerate dimensions: {', '.join(flat) or 'a linear combination'})")
    return 0.5 * (d * math.log(2 * math.pi * math.e) + logdet)


def marginal_entropies(x: np.ndarray) -> dict[str, float]:
    """Per-dimension Gaussian entropies 0.5 ln(2 pi e var) (-inf for a constant dimension)."""
    var = np.asarray(x, dtype=np.float64).var(0, ddof=1)
    with np.errstate(divide="ignore"):
        return {CONFIG_NAMES[i]: float(0.5 * math.log(2 * math.pi * math.e) + 0.5 * np.log(v)) for i, v in enumerate(var)}


def read_configs(path: str | Path) -> np.ndarray:
    """(N, 14) configurations of a dataset (any readable version)."""
    with open_for_reading(path) as f:
        g = read_table(f, "grasps")
    q = g["config"][g["fault"] != "worker_died"]  # a trial lost with its process has no configuration
    if len(q) == 0:
        raise DatasetError(f"{path} holds no grasps")
    return np.asarray(q, dtype=np.float64)


def entropy_table(data: np.ndarray, reference: np.ndarray | None = None, subsets: int = 4, seed: int = 0) -> dict:
    """Entropies of ``data`` (N, 14) per block and per dimension; with ``reference``, the mean and
    std over ``subsets`` random reference subsets of size N."""
    if subsets < 1:
        raise ParameterError("subsets", f"must be a positive integer, got {subsets}")
    out = {"n": int(len(data)), "data": {b: gaussian_entropy(data[:, s], f"data ({b})") for b, s in BLOCKS.items()},
           "data_marginal": marginal_entropies(data)}
    if reference is not None:
        if len(reference) < len(data):
            raise DatasetError(f"the reference holds {len(reference)} grasps, fewer than the data's {len(data)}; "
                               "subsets of the same size need at least as many")
        rng = np.random.default_rng(seed)
        subs = [reference[rng.choice(len(reference), len(data), replace=False)] for _ in range(subsets)]
        out["n_reference"] = int(len(reference))
        out["reference"] = {}
        for b, s in BLOCKS.items():
            h = [gaussian_entropy(x[:, s], f"reference ({b})") for x in subs]
            out["reference"][b] = {"mean": float(np.mean(h)), "std": float(np.std(h)), "subsets": h}
        marg = [marginal_entropies(x) for x in subs]
        out["reference_marginal"] = {k: float(np.mean([m[k] for m in marg])) for k in CONFIG_NAMES}
    return out

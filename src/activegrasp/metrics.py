"""Classification and rate metrics (numpy + SciPy, a leaf module): ROC-AUC, Brier, ECE, Wilson intervals."""

from __future__ import annotations

import numpy as np


def roc_auc(labels: np.ndarray, scores: np.ndarray) -> float:
    """Area under the ROC curve (Mann-Whitney U with tie correction); NaN with one class only."""
    y = np.asarray(labels).astype(bool)
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    from scipy.stats import rankdata  # here: scipy.stats takes a second to import

    r = rankdata(np.asarray(scores, dtype=float))
    return float((r[y].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def brier(labels: np.ndarray, probs: np.ndarray) -> float:
    return float(np.mean((np.asarray(probs, dtype=float) - np.asarray(labels, dtype=float)) ** 2))


def expected_calibration_error(labels: np.ndarray, probs: np.ndarray, n_bins: int = 10) -> float:
    """ECE with ``n_bins`` equal-width probability bins, weighted by bin counts."""
    p = np.asarray(probs, dtype=float)
    y = np.asarray(labels, dtype=float)
    if len(p) == 0:
        return float("nan")
    bins = np.minimum((p * n_bins).astype(int), n_bins - 1)
    ece = 0.0
    for b in range(n_bins):
        m = bins == b
        if m.any():
            ece += m.mean() * abs(p[m].mean() - y[m].mean())
    return float(ece)


def classification_metrics(labels: np.ndarray, probs: np.ndarray) -> dict[str, float]:
    y = np.asarray(labels).astype(int)
    p = np.asarray(probs, dtype=float)
    return {
        "n": int(len(y)),
        "positive_rate": float(y.mean()) if len(y) else float("nan"),
        "mean_predicted": float(p.mean()) if len(p) else float("nan"),
        "roc_auc": roc_auc(y, p),
        "accuracy": float(((p >= 0.5) == y).mean()) if len(y) else float("nan"),
        "brier": brier(y, p),
        "ece": expected_calibration_error(y, p),
    }


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion; (0, 1) when n = 0."""
    if n == 0:
        return 0.0, 1.0
    from scipy.special import ndtri

    z = float(ndtri(0.5 + confidence / 2))
    p = successes / n
    denom = 1 + z**2 / n
    centre = (p + z**2 / (2 * n)) / denom
    half = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / denom
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))


def mcnemar_exact(a: np.ndarray, b: np.ndarray) -> dict:
    """Exact McNemar test of two methods' outcomes on the same attempts (paired booleans): the two-sided
    binomial test of the discordant pairs. Returns the discordant counts and the p-value."""
    from scipy.stats import binomtest

    a, b = np.asarray(a, dtype=bool), np.asarray(b, dtype=bool)
    if a.shape != b.shape:
        raise ValueError(f"paired outcomes must have one shape, got {a.shape} and {b.shape}")
    only_a, only_b = int((a & ~b).sum()), int((~a & b).sum())
    p = binomtest(only_a, only_a + only_b, 0.5).pvalue if only_a + only_b else 1.0
    return {"only_a": only_a, "only_b": only_b, "p_value": float(p)}


# ----------------------------------------------------------------------------------------------
# Object-level statistics. The poses of one object are not independent trials: the model sees almost
# the same input in every pose of an object and MAP lands on the same mode, so success clusters by
# object (and, across learning seeds, by seed). Rates over several objects are therefore given with an
# interval that resamples objects and seeds, not attempts; the design effect says how much the
# clustering inflates the variance and the effective number of attempts what the raw count is worth.
#
# The resampling is plain numpy (seeded): the pigeonhole bootstrap of crossed factors (objects x seeds,
# Owen 2007) resamples both factors at once, which scipy.stats.bootstrap does not do.

N_BOOT = 4000
"""Bootstrap draws of the object-level intervals (the percentile interval's Monte Carlo error at 95 %
is about 0.3 points of the interval's ends for a rate)."""


def _cells(success, objects, seeds=None) -> tuple[np.ndarray, np.ndarray, list, list]:
    """Successes and attempts per (seed, object) cell: (S, O) arrays, and the seed and object labels."""
    y = np.asarray(success, dtype=float)
    obj = np.asarray(objects)
    sd = np.zeros(len(y), dtype=int) if seeds is None else np.asarray(seeds)
    if not (len(y) == len(obj) == len(sd)):
        raise ValueError(f"success, objects and seeds differ in length: {len(y)}, {len(obj)}, {len(sd)}")
    o_names, o_idx = np.unique(obj, return_inverse=True)
    s_names, s_idx = np.unique(sd, return_inverse=True)
    k = np.zeros((len(s_names), len(o_names)))
    n = np.zeros_like(k)
    np.add.at(k, (s_idx, o_idx), y)
    np.add.at(n, (s_idx, o_idx), 1.0)
    return k, n, list(s_names), list(o_names)


def _pigeonhole(n_seeds: int, n_objects: int, n_boot: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(B, S) seed and (B, O) object indices drawn with replacement, independently (one seed: no draw)."""
    rng = np.random.default_rng(seed)
    o = rng.integers(n_objects, size=(n_boot, n_objects))
    s = rng.integers(n_seeds, size=(n_boot, n_seeds)) if n_seeds > 1 else np.zeros((n_boot, 1), dtype=int)
    return s, o


def _resampled_sums(table: np.ndarray, s: np.ndarray, o: np.ndarray) -> np.ndarray:
    """(B,) sums of an (S, O) table over the drawn seeds x drawn objects (with multiplicity)."""
    # counts of each seed and object in every draw, then a bilinear form: sum_ij cs_i T_ij co_j
    cs = np.zeros((len(s), table.shape[0]))
    co = np.zeros((len(o), table.shape[1]))
    np.add.at(cs, (np.arange(len(s))[:, None], s), 1.0)
    np.add.at(co, (np.arange(len(o))[:, None], o), 1.0)
    return np.einsum("bi,ij,bj->b", cs, table, co)


def cluster_rate(success, objects, seeds=None, confidence: float = 0.95, n_boot: int = N_BOOT, seed: int = 0) -> dict:
    """A success rate over several objects (and learning seeds) with its object-level interval.

    ``success``, ``objects`` (and ``seeds``) are per attempt. The interval is the percentile interval
    of the ratio sum(successes) / sum(attempts) under the pigeonhole bootstrap of objects x seeds.
    ``design_effect`` is the bootstrap variance over the binomial variance p(1 - p) / n; ``effective_n``
    is n / design_effect (at most n): the number of independent attempts the data are worth."""
    k, n, s_names, o_names = _cells(success, objects, seeds)
    total_k, total_n = float(k.sum()), float(n.sum())
    out = {"n": int(total_n), "successes": int(round(total_k)), "n_objects": len(o_names), "n_seeds": len(s_names),
           "success_rate": total_k / total_n if total_n else None}
    if not total_n:
        return {**out, "ci95_objects": [0.0, 1.0], "design_effect": None, "effective_n": 0}
    p = total_k / total_n
    if len(o_names) < 2:  # one object: no object-level interval; the attempts' Wilson interval
        return {**out, "ci95_objects": list(wilson_interval(int(round(total_k)), int(total_n), confidence)),
                "design_effect": 1.0, "effective_n": int(total_n), "interval": "wilson (one object)"}
    s, o = _pigeonhole(len(s_names), len(o_names), n_boot, seed)
    num, den = _resampled_sums(k, s, o), _resampled_sums(n, s, o)
    rates = num / den
    a = (1 - confidence) / 2
    lo, hi = np.quantile(rates, [a, 1 - a])
    binom_var = p * (1 - p) / total_n
    deff = float(rates.var(ddof=1) / binom_var) if binom_var > 0 else None
    eff = total_n if deff is None or deff <= 1 else total_n / deff
    return {**out, "ci95_objects": [float(lo), float(hi)], "design_effect": deff, "effective_n": float(eff),
            "interval": f"pigeonhole bootstrap over {len(o_names)} objects" + (f" x {len(s_names)} seeds" if len(s_names) > 1 else "")}


def sign_flip_test(diffs, n_perm: int = 20000, seed: int = 0) -> float:
    """Two-sided sign-flip permutation test that the mean of paired per-object differences is 0: exact
    over all 2^G sign patterns for G <= 16 objects, else ``n_perm`` seeded random patterns (p counts the
    observed pattern, so it is never 0)."""
    d = np.asarray(diffs, dtype=float)
    d = d[np.isfinite(d)]
    if len(d) == 0 or not np.any(d):
        return 1.0
    obs = abs(d.mean())
    if len(d) <= 16:
        signs = 1 - 2 * ((np.arange(2 ** len(d))[:, None] >> np.arange(len(d))) & 1)
        stats = np.abs((signs * d).mean(axis=1))
        return float(np.mean(stats >= obs - 1e-12))
    rng = np.random.default_rng(seed)
    signs = rng.choice((-1.0, 1.0), size=(n_perm, len(d)))
    stats = np.abs((signs * d).mean(axis=1))
    return float((1 + np.sum(stats >= obs - 1e-12)) / (n_perm + 1))


def paired_difference(a: dict, b: dict, confidence: float = 0.95, n_boot: int = N_BOOT, seed: int = 0,
                      alpha: float = 0.05) -> dict:
    """The difference of two methods' success on the same scenes, judged by objects.

    ``a`` and ``b`` map a scene key ``(seed, object, pose)`` to success; only keys in both count. A
    method with one run (the heuristic) is given the seed ``None``: it is paired with every seed of the
    other. The estimate is the mean over (seed, object) cells of the per-cell difference of rates; its
    interval resamples objects x seeds (pigeonhole bootstrap); the sign-flip test permutes the methods
    within each object (the per-object differences averaged over seeds). The difference *survives* when
    the interval excludes 0 and the test gives p < ``alpha``."""
    seeds_a = {key[0] for key in a}
    seeds_b = {key[0] for key in b}
    if seeds_a == {None} and seeds_b != {None}:
        a = {(s, *key[1:]): a[key] for key in a for s in seeds_b}
    if seeds_b == {None} and seeds_a != {None}:
        b = {(s, *key[1:]): b[key] for key in b for s in seeds_a}
    keys = sorted(set(a) & set(b), key=repr)
    if not keys:
        return {}
    seeds = np.array([repr(key[0]) for key in keys])
    objects = np.array([str(key[1]) for key in keys])
    da = np.array([a[key] for key in keys], dtype=float)
    db = np.array([b[key] for key in keys], dtype=float)
    ka, n, s_names, o_names = _cells(da, objects, seeds)
    kb, _, _, _ = _cells(db, objects, seeds)
    with np.errstate(invalid="ignore", divide="ignore"):
        cell = np.where(n > 0, (ka - kb) / n, np.nan)
    has = np.isfinite(cell)
    per_seed = [float(np.nanmean(cell[i])) for i in range(len(s_names))]
    per_object = np.nanmean(cell, axis=0)
    est = float(np.nanmean(cell))
    out = {"difference": est, "per_seed": per_seed, "per_object": {o: float(v) for o, v in zip(o_names, per_object, strict=True)},
           "n_pairs": len(keys), "n_objects": len(o_names), "n_seeds": len(s_names),
           "wins": int(((da == 1) & (db == 0)).sum()), "losses": int(((da == 0) & (db == 1)).sum())}
    if len(o_names) < 2:
        out.update({"ci95": [float("nan"), float("nan")], "p_value": 1.0, "survives": False,
                    "verdict": "one object only: not judged"})
        return out
    s, o = _pigeonhole(len(s_names), len(o_names), n_boot, seed)
    filled = np.where(has, cell, 0.0)
    boot = _resampled_sums(filled, s, o) / _resampled_sums(has.astype(float), s, o)
    lo, hi = np.quantile(boot, [(1 - confidence) / 2, 1 - (1 - confidence) / 2])
    p = sign_flip_test(per_object, seed=seed)
    survives = bool((lo > 0 or hi < 0) and p < alpha)
    if survives:
        verdict = "survives"
    elif len(s_names) > 1 and (min(per_seed) < 0 < max(per_seed)):
        verdict = "does not survive (the sign flips across seeds)"
    else:
        verdict = "does not survive (not separated from 0)"
    out.update({"ci95": [float(lo), float(hi)], "p_value": p, "survives": survives, "verdict": verdict})
    return out

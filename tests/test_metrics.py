"""Rates and paired tests: McNemar on attempts, and the object-level statistics the report uses to say which
differences between methods survive."""

import numpy as np
import pytest
from scipy.stats import binom

from activegrasp.metrics import mcnemar_exact


def test_mcnemar_counts_only_the_discordant_pairs():
    a = np.array([1, 1, 1, 0, 0, 1, 1, 0], bool)
    b = np.array([1, 0, 0, 0, 1, 1, 0, 0], bool)
    r = mcnemar_exact(a, b)
    assert (r["only_a"], r["only_b"]) == (3, 1)
    # two-sided exact binomial of 3 of 4 discordant pairs: 2 * P(X >= 3) with X ~ B(4, 1/2)
    assert r["p_value"] == pytest.approx(min(1.0, 2 * binom.sf(2, 4, 0.5)))


def test_mcnemar_separates_a_large_paired_gain_and_not_identical_methods():
    rng = np.random.default_rng(0)
    b = rng.random(400) < 0.3
    a = b | (rng.random(400) < 0.3)  # a wins where b fails, never loses
    assert mcnemar_exact(a, b)["p_value"] < 1e-6
    assert mcnemar_exact(b, b) == {"only_a": 0, "only_b": 0, "p_value": 1.0}
    with pytest.raises(ValueError, match="one shape"):
        mcnemar_exact(a, b[:10])


# ---- object-level statistics

def _clustered(rates_by_object, poses, rng):
    """Outcomes whose objects succeed all or nothing (rate 0 or 1 per object)."""
    succ, obj = [], []
    for o, r in enumerate(rates_by_object):
        succ += [bool(r)] * poses
        obj += [f"o{o}"] * poses
    return np.array(succ), np.array(obj)


def test_perfectly_clustered_outcomes_get_the_object_level_interval_not_wilson():
    from activegrasp.metrics import cluster_rate, wilson_interval

    # 8 objects, 25 poses each, 5 succeed in every pose and 3 in none: 8 outcomes, not 200
    succ, obj = _clustered([1, 1, 1, 1, 1, 0, 0, 0], 25, None)
    r = cluster_rate(succ, obj, seed=1)
    lo_w, hi_w = wilson_interval(125, 200)
    lo, hi = r["ci95_objects"]
    assert r["success_rate"] == pytest.approx(0.625)
    # the interval of 8 Bernoulli(0.625) objects: about +- 1.96 sqrt(p(1-p)/8) = +- 0.34 (bootstrap: ~0.31)
    assert 0.25 < hi - lo < 0.75
    assert (hi - lo) > 4 * (hi_w - lo_w)
    assert lo <= 0.375 + 1e-9 and hi >= 0.875 - 1e-9
    # design effect near the cluster size (25 (7/8), the bootstrap's small-sample factor), effective n near 8
    assert 15 < r["design_effect"] < 30
    assert 6 < r["effective_n"] < 13


def test_independent_outcomes_get_about_the_wilson_interval():
    from activegrasp.metrics import cluster_rate, wilson_interval

    rng = np.random.default_rng(0)
    widths, deffs = [], []
    for rep in range(20):
        succ = rng.random(40 * 25) < 0.4
        obj = np.repeat([f"o{i}" for i in range(40)], 25)
        r = cluster_rate(succ, obj, seed=rep)
        lo_w, hi_w = wilson_interval(int(succ.sum()), len(succ))
        widths.append((r["ci95_objects"][1] - r["ci95_objects"][0]) / (hi_w - lo_w))
        deffs.append(r["design_effect"])
    assert 0.85 < np.mean(widths) < 1.15
    assert 0.8 < np.mean(deffs) < 1.2


def test_a_rate_over_seeds_resamples_seeds_too():
    from activegrasp.metrics import cluster_rate

    # every object succeeds in seed 0 and fails in seed 1: the spread is the seeds', not the objects'
    obj = np.tile(np.repeat([f"o{i}" for i in range(10)], 5), 2)
    seeds = np.repeat([0, 1], 50)
    succ = seeds == 0
    one = cluster_rate(succ, obj)  # seeds ignored: each object is 50 % and the objects agree
    both = cluster_rate(succ, obj, seeds)
    assert one["ci95_objects"][1] - one["ci95_objects"][0] < 1e-9
    assert both["ci95_objects"][0] <= 0.0 + 1e-9 and both["ci95_objects"][1] >= 1.0 - 1e-9
    assert both["n_seeds"] == 2


def _pairs(diff_by_object, poses=5, seeds=(0,)):
    """Scene-keyed outcomes of two methods: object o has a's success on d_o > 0 of its poses more than b."""
    a, b = {}, {}
    for s in seeds:
        for o, d in enumerate(diff_by_object):
            for j in range(poses):
                a[(s, f"o{o}", j)] = (j < d) if d > 0 else False
                b[(s, f"o{o}", j)] = (j < -d) if d < 0 else False
    return a, b


def test_paired_difference_known_answer_survives():
    from activegrasp.metrics import paired_difference

    # 10 objects, a wins on 2 of 5 poses of every object: +40 points, every object agrees
    a, b = _pairs([2] * 10, poses=5, seeds=(0, 1, 2))
    r = paired_difference(a, b)
    assert r["difference"] == pytest.approx(0.4)
    assert r["ci95"][0] == pytest.approx(0.4) and r["ci95"][1] == pytest.approx(0.4)
    assert r["p_value"] == pytest.approx(2 / 2**10)
    assert r["survives"] and r["verdict"] == "survives"
    assert r["wins"] == 60 and r["losses"] == 0


def test_paired_difference_that_one_object_carries_does_not_survive():
    from activegrasp.metrics import paired_difference

    # a gains 25 poses on one object and nothing elsewhere: 200 pairs, McNemar p < 1e-6, but one object
    a, b = _pairs([25] + [0] * 7, poses=25)
    r = paired_difference(a, b)
    assert r["difference"] == pytest.approx(1 / 8)
    assert r["ci95"][0] == pytest.approx(0.0)
    assert r["p_value"] == pytest.approx(1.0)  # every sign pattern gives |mean| 1/8
    assert not r["survives"]


def test_paired_difference_whose_sign_flips_across_seeds_does_not_survive():
    from activegrasp.metrics import paired_difference

    a0, b0 = _pairs([2] * 10, seeds=(0,))
    a1, b1 = _pairs([-2] * 10, seeds=(1,))
    r = paired_difference({**a0, **a1}, {**b0, **b1})
    assert r["per_seed"] == pytest.approx([0.4, -0.4])
    assert r["ci95"][0] < 0 < r["ci95"][1]
    assert not r["survives"]
    assert "sign flips" in r["verdict"]


def test_a_single_run_is_paired_with_every_seed():
    from activegrasp.metrics import paired_difference

    a, _ = _pairs([2] * 6, seeds=(0, 1))
    _, b = _pairs([0] * 6, seeds=(None,))
    r = paired_difference(a, b)
    assert r["n_seeds"] == 2 and r["n_pairs"] == 60
    assert r["difference"] == pytest.approx(0.4)


def test_sign_flip_test_false_positive_rate_is_its_level():
    from activegrasp.metrics import paired_difference

    rng = np.random.default_rng(7)
    ps = []
    for rep in range(300):
        # 20 objects with their own success rates; both methods draw from the same rate (the null)
        rates = rng.beta(0.6, 0.6, size=20)
        a, b = {}, {}
        for o, r in enumerate(rates):
            for j in range(10):
                a[(0, f"o{o}", j)] = bool(rng.random() < r)
                b[(0, f"o{o}", j)] = bool(rng.random() < r)
        ps.append(paired_difference(a, b, n_boot=200, seed=rep)["p_value"])
    fpr = np.mean(np.array(ps) < 0.05)
    assert 0.02 <= fpr <= 0.09


def test_a_difference_survives_only_when_the_interval_and_the_test_agree():
    """Three objects, each won outright: every bootstrap resample is +1 (the interval excludes 0), but a sign
    flip over 3 objects cannot go below p = 2/8 = 0.25, so the difference does not survive (an AND of the two,
    not an OR)."""
    from activegrasp.metrics import paired_difference

    a = {(0, o, k): True for o in "xyz" for k in range(4)}
    b = {(0, o, k): False for o in "xyz" for k in range(4)}
    d = paired_difference(a, b)
    assert d["ci95"][0] > 0 and d["p_value"] >= 0.25 and not d["survives"]
    assert d["verdict"] == "does not survive (not separated from 0)"

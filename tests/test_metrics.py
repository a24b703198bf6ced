"""The paired test the report uses to say which differences between methods survive."""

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

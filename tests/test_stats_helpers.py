"""The statistical helpers the unbiasedness tests rely on reject what they must."""
import numpy as np
import pytest

from stats_helpers import assert_same_mean, assert_unbiased


def test_assert_unbiased_rejects_bias_and_lack_of_power():
    rng = np.random.default_rng(0)
    tight = rng.normal(0.0, 0.004, 20)
    assert_unbiased(tight)
    with pytest.raises(AssertionError, match="biased"):
        assert_unbiased(tight + 0.01)
    with pytest.raises(AssertionError, match="no power"):
        assert_unbiased(rng.normal(0.0, 0.03, 5))      # the spread of the old 16x16, 5-seed tests


def test_assert_same_mean_rejects_differences_and_lack_of_power():
    rng = np.random.default_rng(1)
    a, b = rng.normal(1.0, 0.01, 30), rng.normal(1.0, 0.01, 30)
    assert_same_mean(a, b)
    with pytest.raises(AssertionError, match="means differ"):
        assert_same_mean(a, b * 1.02)
    with pytest.raises(AssertionError, match="no power"):
        assert_same_mean(rng.normal(1.0, 0.1, 12), rng.normal(1.0, 0.1, 12))

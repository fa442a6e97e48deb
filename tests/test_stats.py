"""zospi_jax.analysis.stats: known answers, and the same numbers as rliable 1.2.0 where rliable can take the data."""

import numpy as np
import pytest

from zospi_jax.analysis import stats


def test_interquartile_mean_of_known_arrays():
    assert stats.iqm([np.arange(1, 9)]) == 4.5  # 3, 4, 5, 6 remain
    assert stats.iqm([[1, 2, 3, 4], [5, 6, 7, 8]]) == 4.5  # every task's runs pooled
    assert stats.iqm([[1.0, 1.0, 1.0, 100.0]]) == 1.0  # the outlier is trimmed


def test_probability_of_improvement_known_answers():
    same = [[1.0, 2.0, 3.0]]
    assert stats.probability_of_improvement(same, same) == 0.5
    assert stats.probability_of_improvement([[10.0, 11.0]], [[1.0, 2.0, 3.0]]) == 1.0
    assert stats.probability_of_improvement([[1.0, 2.0, 3.0]], [[10.0, 11.0]]) == 0.0
    assert stats.probability_of_improvement([[1.0, 3.0]], [[2.0, 2.0]]) == 0.5  # one pair won, one lost per y
    # Averaged over tasks: 1 on the first, 0 on the second.
    assert stats.probability_of_improvement([[5.0], [0.0]], [[1.0], [1.0]]) == 0.5


def test_intervals_of_separated_and_identical_sets():
    p, (low, high) = stats.improvement_interval([[10.0, 11.0, 12.0]], [[1.0, 2.0, 3.0]])
    assert (p, low, high) == (1.0, 1.0, 1.0)  # every resample keeps the sets apart
    p, (low, high) = stats.improvement_interval([[1.0, 2.0, 3.0, 4.0]], [[1.0, 2.0, 3.0, 4.0]])
    assert p == 0.5 and low < 0.5 < high
    value, (low, high) = stats.iqm_interval([[7.0] * 5])
    assert value == low == high == 7.0
    with pytest.raises(ValueError, match="tasks"):
        stats.probability_of_improvement([[1.0], [2.0]], [[1.0]])
    with pytest.raises(ValueError, match="at least one run"):
        stats.iqm([[]])


def test_ragged_seed_counts_are_allowed_and_resampled_within_each_task():
    scores = [[1.0, 2.0, 3.0], [100.0, 101.0, 102.0, 103.0, 104.0]]
    value, (low, high) = stats.iqm_interval(scores)
    # Stratified: each draw keeps 3 runs of the first task and 5 of the second, so the middle 4 of
    # the 8 pooled runs are always 1 of the first task's and 3 of the second's (a draw over all 8
    # runs together could give 8 of either task: an IQM near 2 or near 102).
    assert (1 + 3 * 100) / 4 <= low <= value <= high <= (3 + 3 * 104) / 4


def test_the_same_numbers_as_rliable():
    from rliable import metrics

    rng = np.random.default_rng(3)
    x = rng.normal(1.0, 1.0, size=(10, 3))  # runs x tasks, rliable's layout
    y = rng.normal(0.5, 1.0, size=(10, 3))
    y[:, 1] = x[:, 1]  # identical sets: rliable's special case (0.5)
    x[0, 2] = y[0, 2]  # a tie across methods counts one half in the Mann-Whitney U
    assert stats.iqm(list(x.T)) == pytest.approx(metrics.aggregate_iqm(x))
    assert stats.probability_of_improvement(list(x.T), list(y.T)) == pytest.approx(
        metrics.probability_of_improvement(x, y))


def test_intervals_are_percentiles_of_a_stratified_bootstrap():
    """Against the definition written as a plain loop with other random draws (rliable's own
    ``library.get_interval_estimates`` needs ``arch``, which does not import beside this venv's
    pandas 3): runs resampled with replacement within each task, the two methods independently,
    the 2.5th and 97.5th percentiles of the metric over the draws."""
    from rliable import metrics

    rng = np.random.default_rng(4)
    x = rng.normal(1.0, 1.0, size=(10, 3))
    y = rng.normal(0.5, 1.0, size=(10, 3))
    draw = np.random.default_rng(123)

    def resample(a):
        return np.stack([a[draw.integers(0, len(a), len(a)), t] for t in range(a.shape[1])], axis=1)

    iqms, ps = [], []
    for _ in range(1500):  # the interval ends move by about 3% of the width between such draws
        iqms.append(metrics.aggregate_iqm(resample(x)))
        ps.append(metrics.probability_of_improvement(resample(x), resample(y)))
    for (_, mine), theirs in ((stats.iqm_interval(list(x.T)), iqms),
                              (stats.improvement_interval(list(x.T), list(y.T)), ps)):
        theirs = np.percentile(theirs, [2.5, 97.5])
        np.testing.assert_allclose(mine, theirs, atol=0.1 * (theirs[1] - theirs[0]))


def test_last_three_evaluations_per_run():
    np.testing.assert_allclose(stats.last_mean([[0, 1, 2, 3], [5.0], [1, 3]]), [2.0, 5.0, 2.0])

"""The vectorised convergence diagnostics against ArviZ's own, quantity by quantity."""

import arviz as az
import numpy as np
import pytest

from valuewalk.core.diagnostics import max_rhat_and_min_ess, split_rhat_and_bulk_ess


def _autoregressive(rng, num_chains, num_draws, coefficients):
    """Chains of AR(1) processes, one per coefficient, with chain offsets: [C, N, K]."""
    noise = rng.normal(size=(num_chains, num_draws, coefficients.size))
    values = np.zeros_like(noise)
    for draw in range(num_draws):
        previous = values[:, draw - 1] if draw else 0.0
        values[:, draw] = coefficients * previous + noise[:, draw]
    return values + 0.3 * rng.normal(size=(num_chains, 1, coefficients.size))


def _arviz(values):
    dataset = az.convert_to_dataset({"x": values})
    return (az.rhat(dataset)["x"].values, az.ess(dataset, method="bulk")["x"].values)


@pytest.mark.parametrize("num_chains, num_draws", [(4, 200), (3, 57), (1, 40), (2, 5), (4, 4)])
def test_equal_to_arviz_per_quantity(num_chains, num_draws):
    rng = np.random.default_rng(num_chains * 100 + num_draws)
    # independent draws, strong and weak autocorrelation, anticorrelation (ESS above C N),
    # a near random walk, a quantity with ties and a constant one
    coefficients = np.array([0.0, 0.95, 0.3, -0.6, 0.999, 0.5, 0.0])
    values = _autoregressive(rng, num_chains, num_draws, coefficients)
    values[..., 5] = np.round(values[..., 5])
    values[..., 6] = 2.0
    rhat, ess = split_rhat_and_bulk_ess(values)
    expected_rhat, expected_ess = _arviz(values)
    np.testing.assert_allclose(ess, expected_ess, rtol=1e-9)
    np.testing.assert_allclose(rhat, expected_rhat, rtol=1e-9)  # NaN where ArviZ's are


def test_many_random_cases_equal_to_arviz():
    """Random AR coefficients and lengths: the truncation of Geyer's sequence lands at every
    kind of lag, including the last allowed one."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        num_chains, num_draws = int(rng.integers(1, 5)), int(rng.integers(4, 120))
        values = _autoregressive(rng, num_chains, num_draws, rng.uniform(-0.9, 0.99, size=25))
        rhat, ess = split_rhat_and_bulk_ess(values)
        expected_rhat, expected_ess = _arviz(values)
        np.testing.assert_allclose(ess, expected_ess, rtol=1e-9)
        np.testing.assert_allclose(rhat, expected_rhat, rtol=1e-9)


def test_nan_quantities_are_nan_and_skipped_by_the_extremes():
    values = _autoregressive(np.random.default_rng(3), 4, 100, np.array([0.5, 0.9, 0.1]))
    values[2, 10, 1] = np.nan
    rhat, ess = split_rhat_and_bulk_ess(values)
    expected_rhat, expected_ess = _arviz(values)
    assert np.isnan(rhat[1]) and np.isnan(ess[1])
    np.testing.assert_allclose(ess, expected_ess, rtol=1e-9)
    np.testing.assert_allclose(rhat, expected_rhat, rtol=1e-9)
    assert max_rhat_and_min_ess(values) == (np.nanmax(rhat), np.nanmin(ess))


def test_a_chain_stuck_elsewhere_shows_in_rhat():
    """Negative control: one chain offset by 5 sd gives R-hat far above 1.01."""
    values = np.random.default_rng(0).normal(size=(4, 500, 3))
    values[3] += 5.0
    rhat, _ = max_rhat_and_min_ess(values)
    assert rhat > 1.5


def test_average_ranks_equal_scipy_with_ties():
    from scipy.stats import rankdata

    from valuewalk.core.diagnostics import _average_ranks

    rows = np.round(np.random.default_rng(5).normal(size=(6, 300)), 1)  # many ties
    rows[0] = 1.0  # one tie group
    np.testing.assert_array_equal(_average_ranks(rows), rankdata(rows, method="average", axis=1))
    rows = np.random.default_rng(6).normal(size=(3, 200))  # no ties
    np.testing.assert_array_equal(_average_ranks(rows), rankdata(rows, method="average", axis=1))


def test_diagnose_gives_the_verdict_of_the_rule_and_the_warnings():
    """One entry point: mixed chains pass the rule; the same draws with one chain offset by
    5 sd fail it, with the R-hat warning, and its summary table covers every reward."""
    from valuewalk.core.diagnostics import diagnose

    values = np.random.default_rng(1).normal(size=(4, 500, 3))
    good = diagnose(az.from_dict(posterior={"reward": values}))
    assert good.converged and good.max_rhat < 1.01 and good.min_ess > 400
    assert good.warnings == [] and len(good.summary) == 3
    values[3] += 5.0
    stuck = diagnose(az.from_dict(posterior={"reward": values}))
    assert not stuck.converged and stuck.max_rhat > 1.5
    assert any("R-hat" in line for line in stuck.warnings)

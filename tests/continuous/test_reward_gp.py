"""The reward GP beyond the evaluation points, and the discretised apprentice."""

import numpy as np
import pytest

from valuewalk.continuous.reward_gp import (
    far_reward_of,
    fit_reward_gp,
    fit_warp,
    held_out_calibration,
    pessimistic_far_reward,
)
from valuewalk.core.errors import InputError


def _field_draws(rng, points, lengthscale, num_draws, spread=1.0):
    """Draws of a GP field (mean field plus per-draw variation) at ``points``."""
    squared = ((points[:, None] - points[None]) ** 2).sum(-1)
    covariance = np.exp(-squared / (2 * lengthscale**2)) + 1e-6 * np.eye(len(points))
    factor = np.linalg.cholesky(covariance)
    centre = factor @ rng.standard_normal(len(points))
    return centre + spread * (factor @ rng.standard_normal((len(points), num_draws))).T


def test_calibrated_on_draws_of_a_gaussian_field():
    rng = np.random.default_rng(0)
    points = rng.uniform(-3, 3, size=(300, 2))
    draws = _field_draws(rng, points, 1.0, 200, spread=0.5)
    result = held_out_calibration(points, draws, 1.0, "auto", seed=1)
    assert not result["warped"]
    assert abs(result["coverage_50"] - 0.5) < 0.1 and abs(result["coverage_90"] - 0.9) < 0.06
    # negative control: a fit whose draws were shuffled across points has nothing to learn
    shuffled = draws[:, rng.permutation(len(points))]
    at_held_out = held_out_calibration(points, shuffled, 1.0, "none", seed=1)
    assert at_held_out["lengthscale"] < 1.0  # it falls back to short length-scales


def test_prediction_interpolates_and_falls_back_to_the_prior_far_away():
    rng = np.random.default_rng(1)
    points = rng.uniform(-2, 2, size=(150, 1))
    draws = _field_draws(rng, points, 1.0, 100, spread=0.1)
    gp = fit_reward_gp(points, draws, 1.0, "none", num_actions=None)
    near = gp.predict_at_inputs(points[:20])
    assert np.max(np.abs(near.mean - draws[:, :20].mean(0))) < 0.1
    far = gp.predict_at_inputs(np.full((5, 1), 40.0))
    assert np.all(far.sd > 0.8 * draws.std()) and np.all(np.abs(far.mean - draws.mean()) < 0.5)


@pytest.mark.parametrize("warp", ["none", "yeo-johnson"])
def test_the_pessimistic_prior_puts_losses_in_the_draws_away_from_the_data(warp):
    """Issue 58: away from the points the draws revert to the far reward, below every
    demonstrated one; near the points they are the data's. The old prior (the pooled mean)
    is the negative control: it puts no draw far away below the data's lowest mean."""
    rng = np.random.default_rng(3)
    points = rng.uniform(-2, 2, size=(120, 2))
    draws = 0.3 + _field_draws(rng, points, 1.0, 200, spread=0.2)
    far_reward = pessimistic_far_reward(draws)
    lowest = draws.mean(0).min()
    assert far_reward == pytest.approx(lowest - 3 * draws.std())
    assert far_reward_of(draws, "mean") is None and far_reward_of(draws, "pessimistic") == \
        far_reward
    far_inputs, near_inputs = np.full((50, 2), 30.0), points[:20]
    old = fit_reward_gp(points, draws, 1.0, warp, seed=0)
    new = fit_reward_gp(points, draws, 1.0, warp, seed=0, far_reward=far_reward)
    new_far = new.predict_at_inputs(far_inputs)
    assert np.all(np.abs(new_far.mean - far_reward) < 0.15 * draws.std() + 0.02)
    assert np.mean(new_far.draws < lowest) > 0.9  # the losses are in the draws
    assert np.mean(old.predict_at_inputs(far_inputs).draws < far_reward) < 0.05
    # at the data the two priors agree
    np.testing.assert_allclose(new.predict_at_inputs(near_inputs).mean,
                               old.predict_at_inputs(near_inputs).mean,
                               atol=0.1 * draws.std())
    with pytest.raises(InputError, match="far prior must be one of"):
        far_reward_of(draws, "optimistic")
    with pytest.raises(InputError, match="margin must be non-negative"):
        pessimistic_far_reward(draws, -1.0)


def test_warp_is_chosen_for_skewed_draws_and_fits_their_tails():
    rng = np.random.default_rng(2)
    points = rng.uniform(-3, 3, size=(200, 2))
    gaussian = _field_draws(rng, points, 1.0, 300, spread=0.6)
    skewed = np.exp(gaussian)
    assert fit_warp(gaussian).lam is None
    warp = fit_warp(skewed)
    assert warp.lam is not None and warp.lam < 1  # towards a log
    np.testing.assert_allclose(warp.inverse(warp.forward(skewed)), skewed, rtol=1e-8)
    below = {}
    for name in ("yeo-johnson", "none"):
        gp = fit_reward_gp(points[40:], skewed[:, 40:], 1.0, name)
        lower = np.quantile(gp.predict_at_inputs(points[:40]).draws, 0.05, axis=0)
        below[name] = np.mean(skewed[:, :40] < lower)
    # the unwarped, symmetric predictive puts its 5% quantile below the field's support
    assert abs(below["yeo-johnson"] - 0.05) < abs(below["none"] - 0.05)


def test_predict_reward_validates_its_inputs():
    rng = np.random.default_rng(3)
    points = np.concatenate([rng.uniform(size=(30, 2)), np.eye(3)[rng.integers(3, size=30)]], 1)
    gp = fit_reward_gp(points, rng.normal(size=(10, 30)), 1.0, num_actions=3)
    states = rng.uniform(size=(4, 2))
    assert gp.predict_reward(states, np.array([0, 1, 2, 0])).draws.shape == (10, 4)
    for actions, message in ((np.array([0, 1, 3, 0]), "integers in"),
                             (np.array([0.5, 1, 2, 0]), "integers in"),
                             (np.array([0, 1]), "integers in")):
        with pytest.raises(InputError, match=message):
            gp.predict_reward(states, actions)
    with pytest.raises(InputError, match="inputs per row"):
        gp.predict_reward(rng.uniform(size=(4, 3)), np.array([0, 1, 2, 0]))
    with pytest.raises(InputError, match="finite"):
        gp.predict_reward(np.full((4, 2), np.nan), np.array([0, 1, 2, 0]))
    with pytest.raises(InputError, match="must match"):
        fit_reward_gp(points, rng.normal(size=(10, 29)), 1.0)
    with pytest.raises(InputError, match="warp must be"):
        fit_warp(rng.normal(size=(10, 30)), "log")


def test_grid_apprentice_with_the_true_reward_reaches_the_goal_safely():
    from valuewalk.continuous import navigation
    from valuewalk.continuous.apprentice import rollouts
    from valuewalk.experiments.navigation import GRID_ACTIONS, Grid, grid_apprentice

    grid = Grid.over(navigation.BOUND, 0.5)
    cells, actions = len(grid.centres), len(GRID_ACTIONS)
    reward = navigation.expected_reward(np.repeat(grid.centres, actions, 0),
                                        np.tile(GRID_ACTIONS, (cells, 1)), 64).reshape(
        cells, actions)
    act, _ = grid_apprentice(reward, grid, GRID_ACTIONS, 0.95, navigation.in_goal(grid.centres))
    result = rollouts(navigation.ENV_ID, act, 30, seed=0, progress=False)
    assert result.hazard.mean() == 0 and result.returns.mean() > -12
    # negative control: a reward that pays in the hazard draws the apprentice into it
    lure = reward + 200.0 * navigation.in_hazard(grid.centres)[:, None]
    lured, _ = grid_apprentice(lure, grid, GRID_ACTIONS, 0.95, navigation.in_goal(grid.centres))
    assert rollouts(navigation.ENV_ID, lured, 30, seed=0, progress=False).hazard.mean() > 0.9

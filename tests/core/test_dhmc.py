"""Discontinuous HMC (valuewalk.core.kernels.dhmc) against quadrature on densities with jumps.

The references are grid sums of the density, sharing nothing with the kernel. A moment passes
when it lies within ``K`` Monte Carlo standard errors (ArviZ's bulk ESS of the moment's own
draws); the negative control, a fixed step size (which keeps every coordinate on a lattice
through its start), must fail the same check.
"""

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from valuewalk.core.errors import InputError
from valuewalk.core.kernels import KERNELS
from valuewalk.core.kernels import dhmc as dhmc_module
from valuewalk.core.kernels.configs import DHMCConfig
from valuewalk.core.kernels.dhmc import DHMCParameters, build_kernel, coordinate_sweep

K = 4.0
CHAINS, WARMUP, DRAWS = 32, 300, 1500


def _one_jump(x):
    """N(0, 1) times 2 where x > 0.5: a jump of log 2."""
    return -0.5 * jnp.sum(x**2) + jnp.log(2.0) * jnp.sum(x > 0.5)


def _two_jumps(x):
    """A Gaussian of correlation 0.6, times e^1.5 where x + y > 0.3, times e^-1 where x < -0.5."""
    a, b = x[0], x[1]
    quadratic = (a**2 - 1.2 * a * b + b**2) / (2 * (1 - 0.36))
    return -quadratic + 1.5 * (a + b > 0.3) - 1.0 * (a < -0.5)


def _grid_moments(logdensity, statistics, dimension):
    # cell midpoints: the jumps at x = 0.5 and x = -0.5 lie on cell edges, so the grid sum
    # integrates them exactly (a grid point on a jump biased P(x > 0.5) by 0.001, 0.6 MCSE
    # at 12,000 draws a chain)
    cells = 14000 if dimension == 1 else 1400
    axis = -7 + (np.arange(cells) + 0.5) * (14 / cells)
    points = np.stack(np.meshgrid(*[axis] * dimension, indexing="ij"), -1).reshape(-1, dimension)
    log_weights = np.asarray(jax.vmap(logdensity)(jnp.asarray(points)))
    weights = np.exp(log_weights - log_weights.max())
    weights /= weights.sum()
    return {name: float(np.sum(weights * fn(points))) for name, fn in statistics.items()}


def _draws(logdensity, dimension, seed=0, config=DHMCConfig()):
    """``[chains, draws, D]`` after the kernel's own window adaptation."""
    kernel = build_kernel(logdensity, config)
    tuning = kernel.tuning(WARMUP)
    key = jax.random.key(seed)
    starts = jax.random.normal(key, (CHAINS, dimension))
    tune_key, draw_key = jax.random.split(key)

    @jax.jit
    def run(starts):
        def tune(states, inputs):
            sub, index = inputs
            return jax.vmap(tuning.step, in_axes=(0, 0, None))(
                jax.random.split(sub, CHAINS), states, index), None

        states, _ = jax.lax.scan(tune, jax.vmap(tuning.init)(starts),
                                 (jax.random.split(tune_key, WARMUP), jnp.arange(WARMUP)))
        positions, parameters = jax.vmap(tuning.final)(states)

        def draw(states, sub):
            states, info = jax.vmap(kernel.step)(jax.random.split(sub, CHAINS), states,
                                                 parameters)
            return states, (states.position, info.coordinate_acceptance)

        _, (draws, acceptance) = jax.lax.scan(draw, jax.vmap(kernel.init)(positions),
                                              jax.random.split(draw_key, DRAWS))
        return jnp.swapaxes(draws, 0, 1), parameters, acceptance

    return jax.tree.map(np.asarray, run(starts))


def _largest_gap(draws, statistics, reference):
    """The largest ``|mean of draws - reference| / MCSE`` over the statistics."""
    gaps = []
    for name, fn in statistics.items():
        values = fn(draws.reshape(-1, draws.shape[-1])).reshape(draws.shape[:2])
        mcse = float(np.std(values) / np.sqrt(az.ess(values[None] if values.ndim == 1
                                                     else values)))
        gaps.append(abs(values.mean() - reference[name]) / mcse)
    print(dict(zip(statistics, np.round(gaps, 2))))
    return max(gaps)


ONE_D = {"mean": lambda p: p[:, 0], "square": lambda p: p[:, 0] ** 2,
         "above the jump": lambda p: (p[:, 0] > 0.5).astype(float)}
TWO_D = {"mean x": lambda p: p[:, 0], "mean y": lambda p: p[:, 1],
         "x^2": lambda p: p[:, 0] ** 2, "xy": lambda p: p[:, 0] * p[:, 1],
         "x + y > 0.3": lambda p: (p[:, 0] + p[:, 1] > 0.3).astype(float),
         "x < -0.5": lambda p: (p[:, 0] < -0.5).astype(float)}


def test_dhmc_is_registered_with_its_tuning():
    assert KERNELS["dhmc"] is DHMCConfig
    kernel = DHMCConfig().build(_one_jump)
    assert kernel.tuning is not None and kernel.warmup is None


@pytest.mark.parametrize("settings, message", [
    ({"path_length": 0.0}, "path length must be positive"),
    ({"max_steps": 0}, "max steps must be at least 1"),
    ({"target_acceptance_rate": 1.0}, "acceptance rate must lie in")])
def test_bad_settings_are_refused_in_one_line(settings, message):
    with pytest.raises(InputError, match=message):
        DHMCConfig(**settings)


def test_coordinate_sweep_conserves_energy_across_jumps():
    key = jax.random.key(1)
    position, momentum = jnp.array([0.2, -0.4]), 3.0 * jax.random.laplace(key, (2,))
    start_energy = -_two_jumps(position) + jnp.sum(jnp.abs(momentum))
    lp, crossed = _two_jumps(position), 0
    sweep = jax.jit(lambda x, lp, p, order: coordinate_sweep(_two_jumps, x, lp, p, order,
                                                             jnp.array([0.3, 0.3])))
    for index in range(200):
        order = jax.random.permutation(jax.random.fold_in(key, index), 2)
        before = float(position[0] + position[1] > 0.3), float(position[0] < -0.5)
        position, lp, momentum, _, _ = sweep(position, lp, momentum, order)
        crossed += before != (float(position[0] + position[1] > 0.3),
                              float(position[0] < -0.5))
        energy = -lp + jnp.sum(jnp.abs(momentum))
        assert abs(float(energy - start_energy)) < 1e-10
        assert abs(float(lp - _two_jumps(position))) < 1e-10
    assert crossed > 5  # the check above met jumps


def test_dhmc_matches_quadrature_on_a_1d_density_with_a_jump():
    reference = _grid_moments(_one_jump, ONE_D, 1)
    draws, parameters, acceptance = _draws(_one_jump, 1)
    assert _largest_gap(draws, ONE_D, reference) < K
    # the adaptation aims the share of coordinate moves taken at 0.7
    assert 0.55 < float(np.mean(acceptance)) < 0.85


def test_dhmc_matches_quadrature_on_a_2d_density_with_jumps():
    reference = _grid_moments(_two_jumps, TWO_D, 2)
    draws, parameters, _ = _draws(_two_jumps, 2, seed=2)
    assert _largest_gap(draws, TWO_D, reference) < K
    # the adapted scales are the marginal sds, to the Welford estimate's error
    sd = np.sqrt([reference["x^2"] - reference["mean x"] ** 2])
    assert np.allclose(np.median(np.asarray(parameters.scale)[:, 0]), sd, rtol=0.25)


def test_a_fixed_step_size_fails_the_same_check(monkeypatch):
    """Negative control: without the step-size jitter each coordinate stays on a lattice
    through its start, and the 1-D check must fail."""
    monkeypatch.setattr(dhmc_module, "STEP_JITTER", 0.0)
    reference = _grid_moments(_one_jump, ONE_D, 1)
    kernel = build_kernel(_one_jump)
    parameters = DHMCParameters(jnp.asarray(0.7), jnp.ones(1))

    def draw(states, sub):
        states, _ = jax.vmap(kernel.step, in_axes=(0, 0, None))(jax.random.split(sub, CHAINS),
                                                                states, parameters)
        return states, states.position

    _, draws = jax.jit(lambda keys: jax.lax.scan(
        draw, jax.vmap(kernel.init)(jnp.zeros((CHAINS, 1))), keys))(
        jax.random.split(jax.random.key(0), DRAWS))
    assert _largest_gap(np.swapaxes(np.asarray(draws), 0, 1), ONE_D, reference) > K

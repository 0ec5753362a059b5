"""Every registered kernel's warmup: a one-call warmup gives live progress when asked and no host
callback when not; a chunked tuning (NUTS's window adaptation) takes the same steps as
BlackJAX's own, and stopped early it keeps a tuned step size."""

import blackjax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from blackjax.adaptation.window_adaptation import build_schedule

from valuewalk.core.kernels import KERNELS, build_kernel
from valuewalk.core.kernels.nuts import NUTSConfig

WARMUP_STEPS = 20


def _standard_normal(position):
    return -0.5 * jnp.sum(position**2)


def test_every_kernel_has_one_warmup():
    for name in KERNELS:
        kernel = build_kernel(name, _standard_normal)
        assert (kernel.warmup is None) != (kernel.tuning is None), name


@pytest.mark.parametrize("name", sorted(name for name in KERNELS
                                        if build_kernel(name, _standard_normal).warmup))
def test_warmup_ticks_per_step_and_compiles_no_callback_without_a_tick(name):
    kernel = build_kernel(name, _standard_normal)
    key, start = jax.random.key(0), jnp.full(3, 0.5)
    ticks = []
    # compiled, as the driver runs it (one program, not the warmup's operations one by one)
    with_tick = jax.jit(lambda k, x: kernel.warmup(k, x, WARMUP_STEPS, lambda: ticks.append(1)))
    jax.block_until_ready(with_tick(key, start))
    # the progress bar's total is the warmup's step count: the ticks must fill it, not overrun
    assert WARMUP_STEPS - 2 <= len(ticks) <= WARMUP_STEPS
    without = jax.jit(lambda k, x: kernel.warmup(k, x, WARMUP_STEPS, None))
    assert "callback" in with_tick.lower(key, start).as_text()  # the check can fail
    assert "callback" not in without.lower(key, start).as_text()


@pytest.mark.parametrize("dense_mass", [False, True])
def test_nuts_tuning_step_by_step_equals_blackjax_window_adaptation(dense_mass):
    """The driver runs NUTS's window adaptation a chunk at a time from its init/step/final;
    iterated over the same keys they must give what ``blackjax.window_adaptation`` gives in one
    call (position, step size and inverse mass matrix) on a Gaussian of unequal scales."""
    scales = jnp.array([1.0, 3.0, 0.3])

    def gaussian(x):
        return -0.5 * jnp.sum((x / scales) ** 2)

    num_steps, key, start = 150, jax.random.key(3), jnp.full(3, 0.5)
    tuning = build_kernel("nuts", gaussian, NUTSConfig(dense_mass=dense_mass)).tuning(num_steps)
    keys = jax.random.split(key, num_steps)
    # One compiled step at a time: a scan compiles to other roundings, which NUTS's chaotic
    # trajectories amplify past any tolerance within a hundred iterations.
    step, state = jax.jit(tuning.step), tuning.init(start)
    for index in range(num_steps):
        state = step(keys[index], state, index)
    position, parameters = tuning.final(state)
    (reference, reference_parameters), _ = blackjax.window_adaptation(
        blackjax.nuts, gaussian, is_mass_matrix_diagonal=not dense_mass,
        max_num_doublings=10).run(key, start, num_steps=num_steps)
    np.testing.assert_allclose(position, reference.position, rtol=1e-12)
    np.testing.assert_allclose(parameters.step_size, reference_parameters["step_size"],
                               rtol=1e-12)
    np.testing.assert_allclose(parameters.inverse_mass_matrix,
                               reference_parameters["inverse_mass_matrix"], rtol=1e-12)
    # the mass matrix learnt the scales (the comparison is not of two untouched defaults)
    diagonal = np.diag(parameters.inverse_mass_matrix) if dense_mass else \
        parameters.inverse_mass_matrix
    assert diagonal[1] > 3 * diagonal[0] > 9 * diagonal[2]


def test_nuts_tuning_stopped_at_a_window_end_keeps_its_tuned_step_size():
    """A time budget can end the warmup right after a slow window, where the dual averaging
    has just restarted and made no update yet (BlackJAX's restart sets its average to log 1).
    The step size ``final`` gives there must be the tuned one, near those of the iterations
    before and after, not 1. Target: a 2-d Gaussian of correlation 0.999, whose tuned steps
    (a diagonal metric cannot whiten it) are far below 1."""
    correlation = 0.999
    precision = jnp.linalg.inv(jnp.array([[1.0, correlation], [correlation, 1.0]]))

    def gaussian(x):
        return -0.5 * x @ precision @ x

    num_steps, key = 200, jax.random.key(5)
    tuning = build_kernel("nuts", gaussian).tuning(num_steps)
    window_ends = [index + 1 for index, (_, end) in enumerate(build_schedule(num_steps)) if end]
    assert window_ends and window_ends[-1] < num_steps  # the stops tested are inside the warmup
    keys = jax.random.split(key, num_steps)
    step, final = jax.jit(tuning.step), jax.jit(tuning.final)
    state, step_sizes = tuning.init(jnp.full(2, 0.5)), {}
    for index in range(num_steps):
        state = step(keys[index], state, index)
        step_sizes[index + 1] = float(final(state)[1].step_size)  # stopped after index + 1
    assert max(step_sizes[done] for done in range(20, num_steps + 1)) < 0.3  # far below 1
    for done in window_ends:
        assert 1 / 3 < step_sizes[done] / step_sizes[done - 1] < 3, (done, step_sizes)
        assert 1 / 3 < step_sizes[done] / step_sizes[done + 1] < 3, (done, step_sizes)


def test_nuts_tuning_started_from_tuned_parameters_re_tunes_the_step_and_keeps_the_metric():
    """A warm start's tuning (``Tuning.start_from``): from a step size 30 times too large and
    a given diagonal metric, 100 iterations of dual averaging bring the step size back near a
    fresh tuning's on the same target and leave the metric as given (no Welford window). The
    negative control: the given step size itself, which a warm start without re-tuning would
    have kept, is far from it."""
    scales = jnp.array([1.0, 0.1, 0.01])

    def gaussian(x):
        return -0.5 * jnp.sum((x / scales) ** 2)

    fresh = build_kernel("nuts", gaussian).tuning(500)
    keys = jax.random.split(jax.random.key(2), 500)
    step, final = jax.jit(fresh.step), jax.jit(fresh.final)
    state = fresh.init(jnp.zeros(3))
    for index in range(500):
        state = step(keys[index], state, index)
    tuned = final(state)[1]
    assert np.allclose(tuned.inverse_mass_matrix / scales**2, 1.0, rtol=0.5)  # it whitened

    warm = build_kernel("nuts", gaussian).tuning(100)
    given = tuned._replace(step_size=30 * tuned.step_size)
    step, final = jax.jit(warm.step), jax.jit(warm.final)
    state = warm.start_from(jnp.zeros(3), given)
    for index, key in enumerate(jax.random.split(jax.random.key(3), 100)):
        state = step(key, state, index)
    _, retuned = final(state)
    np.testing.assert_array_equal(retuned.inverse_mass_matrix, given.inverse_mass_matrix)
    assert 1 / 2 < float(retuned.step_size / tuned.step_size) < 2
    assert float(given.step_size / tuned.step_size) > 10  # the control: far from it

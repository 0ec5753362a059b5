"""Every registered kernel's warmup: live progress when asked, no host callback when not."""

import jax
import jax.numpy as jnp
import pytest

from valuewalk.core.kernels import KERNELS, build_kernel

WARMUP_STEPS = 20


def _standard_normal(position):
    return -0.5 * jnp.sum(position**2)


@pytest.mark.parametrize("name", sorted(KERNELS))
def test_warmup_ticks_per_step_and_compiles_no_callback_without_a_tick(name):
    kernel = build_kernel(name, _standard_normal)
    key, start = jax.random.key(0), jnp.full(3, 0.5)
    ticks = []
    jax.block_until_ready(kernel.warmup(key, start, WARMUP_STEPS, lambda: ticks.append(1)))
    # the progress bar's total is the warmup's step count: the ticks must fill it, not overrun
    assert WARMUP_STEPS - 2 <= len(ticks) <= WARMUP_STEPS
    with_tick = jax.jit(lambda k, x: kernel.warmup(k, x, WARMUP_STEPS, lambda: None))
    without = jax.jit(lambda k, x: kernel.warmup(k, x, WARMUP_STEPS, None))
    assert "callback" in with_tick.lower(key, start).as_text()  # the check can fail
    assert "callback" not in without.lower(key, start).as_text()

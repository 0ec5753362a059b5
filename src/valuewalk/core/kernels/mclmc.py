"""Unadjusted MCLMC: BlackJAX's microcanonical Langevin sampler, in the driver's kernel shape.

The integrator step is ``blackjax.mcmc.mclmc`` (isokinetic McLachlan, two gradients per step,
partial momentum refresh with decoherence length ``L``) with **no Metropolis correction**: the
chain's stationary law differs from the target by an amount that shrinks with the step size.
The warmup is ``blackjax.mclmc_find_L_and_step_size``: the step size is set so that the energy
error per dimension has variance ``desired_energy_variance``, a diagonal preconditioner from
the chain's moments, and ``L`` from its autocorrelation.

Because it is biased, this kernel is not a default anywhere: ``benchmarks/mclmc_bias.py``
measures its error on the reward marginals against a long NUTS run (issue 10 asks for that
measurement before it is used for results); ``valuewalk control run --sampler mclmc`` offers it.

One recorded draw is ``ceil(L / step_size)`` integrator steps (one decoherence length, capped
at ``max_steps_per_draw``), so that successive draws are about as far apart as MAMS proposals.
A warmup iteration is ``tuning_steps_per_warmup`` tuning steps.

The driver records ``n_steps`` (integrator steps, two gradients each), ``energy_variance``
(the mean over the draw's steps of the squared energy error per dimension, the quantity the
tuner aims at), ``diverging`` (a step that produced NaN and was reverted), ``lp`` and
``step_size``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict
from typing import NamedTuple

import blackjax
import jax
import jax.numpy as jnp
from blackjax.adaptation.mclmc_adaptation import MCLMCAdaptationState

from valuewalk.core.kernels import Kernel, host_tick
from valuewalk.core.kernels.configs import MCLMCConfig

__all__ = [
    "MCLMCConfig", "MCLMCState", "MCLMCParameters", "MCLMCInfo", "UNTUNED_STEP_SIZE",
    "INITIAL_STEP_PER_SQRT_DIMENSION", "TUNING_FRACTIONS", "tuner_num_steps", "build_kernel",
]


class MCLMCState(NamedTuple):
    """BlackJAX's integrator state (position, momentum, log density, its gradient)."""

    inner: blackjax.mcmc.integrators.IntegratorState


class MCLMCParameters(NamedTuple):
    """Tuned per chain: ``step_size``, ``L`` scalars, ``inverse_mass_matrix [D]``."""

    step_size: jax.Array
    L: jax.Array
    inverse_mass_matrix: jax.Array


class MCLMCInfo(NamedTuple):
    """Recorded at every draw (names of the posterior file's ``sample_stats``)."""

    diverging: jax.Array
    n_steps: jax.Array
    energy_variance: jax.Array
    lp: jax.Array
    step_size: jax.Array


UNTUNED_STEP_SIZE = 0.1
INITIAL_STEP_PER_SQRT_DIMENSION = 0.01
TUNING_FRACTIONS = (0.1, 0.1, 0.1)  # BlackJAX's three tuning phases, fractions of num_steps


def tuner_num_steps(total: int) -> int:
    """The ``num_steps`` to give ``blackjax.mclmc_find_L_and_step_size`` (with diagonal
    preconditioning and ``TUNING_FRACTIONS``) so that it runs at most ``total`` tuning steps
    (at least 10 for its estimates): it runs ``round(N f1) + n2 + n2 // 3 + round(N f3)`` with
    ``n2 = round(N f2)``, the ``n2 // 3`` being the preconditioner's extra steps."""
    first, second, third = TUNING_FRACTIONS
    steps = int(total / (first + second * 4 / 3 + third))

    def runs(n):
        n2 = round(n * second)
        return round(n * first) + n2 + n2 // 3 + round(n * third)

    while steps > 10 and runs(steps) > total:
        steps -= 1
    return max(steps, 10)


def build_kernel(logdensity_fn: Callable[[jax.Array], jax.Array],
                 config: MCLMCConfig | None = None) -> Kernel:
    """Unadjusted MCLMC on a flat position ``[D]``."""
    config = config or MCLMCConfig()
    inner_kernel = blackjax.mcmc.mclmc.build_kernel(
        desired_energy_var=config.desired_energy_variance)
    cap = int(config.max_steps_per_draw)

    def init(position, rng_key):  # the key draws the chain's initial momentum
        return MCLMCState(blackjax.mcmc.mclmc.init(position, logdensity_fn, rng_key))

    def step(rng_key, state: MCLMCState, parameters: MCLMCParameters):
        count = jnp.clip(jnp.ceil(parameters.L / parameters.step_size), 1, cap).astype(jnp.int32)
        dimension = state.inner.position.shape[-1]

        def one(index, carry):
            inner, squared, reverted = carry
            new, info = inner_kernel(jax.random.fold_in(rng_key, index), inner, logdensity_fn,
                                     parameters.inverse_mass_matrix, parameters.L,
                                     parameters.step_size)
            return (new, squared + jnp.square(info.energy_change) / dimension,
                    reverted | ~info.nonans)

        inner, squared, reverted = jax.lax.fori_loop(
            0, count, one, (state.inner, jnp.zeros(()), jnp.zeros((), bool)))
        return MCLMCState(inner), MCLMCInfo(
            diverging=reverted, n_steps=count, energy_variance=squared / count,
            lp=inner.logdensity, step_size=parameters.step_size)

    def warmup(rng_key, position, num_steps: int, tick: Callable[[], None] | None):
        init_key, tune_key = jax.random.split(rng_key)
        state = blackjax.mcmc.mclmc.init(position, logdensity_fn, init_key)
        per_tick = int(config.tuning_steps_per_warmup)
        calls = [0]

        def counted_tick():  # one progress tick per warmup iteration's worth of tuning steps
            calls[0] += 1
            if calls[0] % per_tick == 0:
                tick()

        emit_tick = host_tick(None if tick is None else counted_tick)

        def ticking_kernel(**kwargs):
            emit_tick()
            return inner_kernel(**kwargs)

        dimension = position.shape[-1]
        start = INITIAL_STEP_PER_SQRT_DIMENSION * jnp.sqrt(dimension)
        params = MCLMCAdaptationState(jnp.sqrt(dimension) * 0.4, start, jnp.ones(dimension))
        total = num_steps * per_tick
        state, parameters, _ = blackjax.mclmc_find_L_and_step_size(
            mclmc_kernel=ticking_kernel, num_steps=tuner_num_steps(total),
            state=state, rng_key=tune_key, logdensity_fn=logdensity_fn,
            frac_tune1=TUNING_FRACTIONS[0], frac_tune2=TUNING_FRACTIONS[1],
            frac_tune3=TUNING_FRACTIONS[2],
            desired_energy_var=config.desired_energy_variance,
            diagonal_preconditioning=True, params=params)
        return state.position, MCLMCParameters(jnp.asarray(parameters.step_size),
                                               jnp.asarray(parameters.L),
                                               jnp.asarray(parameters.inverse_mass_matrix))

    def default_parameters(position):
        return MCLMCParameters(jnp.asarray(UNTUNED_STEP_SIZE),
                               jnp.asarray(UNTUNED_STEP_SIZE * 32.0),
                               jnp.ones(position.shape[-1]))

    return Kernel(name="mclmc", settings=asdict(config), init=init, step=step,
                  position=lambda state: state.inner.position, warmup=warmup,
                  default_parameters=default_parameters)

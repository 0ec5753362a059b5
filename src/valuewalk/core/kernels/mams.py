"""MAMS: BlackJAX's Metropolis-adjusted microcanonical sampler, in the driver's kernel shape.

The step is ``blackjax.adjusted_mclmc_dynamic`` (isokinetic McLachlan integration, two
gradients per step, a Metropolis-Hastings accept at the end of each trajectory) with a random
number of integration steps per proposal, ``ceil(2 avg U(0, 1))`` clipped to
``[1, max_integration_steps]``, ``avg = L / step_size``. The warmup is
``blackjax.adjusted_mclmc_find_L_and_step_size`` (step size by dual averaging towards
``target_acceptance_rate``, a diagonal preconditioner). ``L`` is not tuned from the chain's
autocorrelation: with ``frac_tune3=0`` (as here) the installed tuner skips that stage and
leaves ``L`` at ``target_num_integration_steps`` times the tuned step size.

The tuner starts from a step size of ``0.01 sqrt(D)`` instead of BlackJAX's ``0.2 sqrt(D)``:
its first pass holds ``L`` at ``target_num_integration_steps`` times the initial step while the
step adapts, so a large start means long trajectories there (the CartPole warmup's time in
``benchmarks/RESULTS.md``, "Development measurements").

``target_num_integration_steps``: the tuner calibrates the step size at this average trajectory
length. BlackJAX's default, 2, is close to a random walk on the continuous ValueWalk targets
(measured in ``../shared/notes/continuous-sampler-probe.md``), so the default here is 32.

The driver records ``n_steps`` (integration steps, two gradients each), ``acceptance_rate``,
``diverging``, ``energy`` (the energy change of the proposal), ``lp`` and ``step_size``.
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
from valuewalk.core.kernels.configs import MAMSConfig

__all__ = [
    "MAMSConfig", "MAMSState", "MAMSParameters", "MAMSInfo", "UNTUNED_STEP_SIZE",
    "INITIAL_STEP_PER_SQRT_DIMENSION", "tuner_num_steps", "build_kernel",
]


class MAMSState(NamedTuple):
    """BlackJAX's dynamic-HMC state (position, log density, its gradient, the random argument
    that draws the trajectory length: each step draws it from its own key)."""

    inner: blackjax.mcmc.dynamic_hmc.DynamicHMCState


class MAMSParameters(NamedTuple):
    """Tuned per chain: ``step_size``, ``L`` (trajectory length) scalars,
    ``inverse_mass_matrix [D]``."""

    step_size: jax.Array
    L: jax.Array
    inverse_mass_matrix: jax.Array


class MAMSInfo(NamedTuple):
    """Recorded at every draw (names of the posterior file's ``sample_stats``)."""

    diverging: jax.Array
    n_steps: jax.Array
    acceptance_rate: jax.Array
    energy: jax.Array
    lp: jax.Array
    step_size: jax.Array


UNTUNED_STEP_SIZE = 0.1
INITIAL_STEP_PER_SQRT_DIMENSION = 0.01


def tuner_num_steps(warmup_steps: int) -> int:
    """The ``num_steps`` to give ``blackjax.adjusted_mclmc_find_L_and_step_size`` (default
    fractions 0.1, 0.1 and 0, diagonal preconditioning) so that it runs ``3 * (warmup_steps //
    3)`` tuning steps, at least 3: its first pass runs ``frac_tune1 + frac_tune2`` of
    ``num_steps``, the preconditioner's second pass ``frac_tune1`` again. (Before 2026-12-16
    this was ``warmup_steps / 0.2``, which ran 1.5 times the warmup asked for.)"""
    return 10 * max(warmup_steps // 3, 1)


def build_kernel(logdensity_fn: Callable[[jax.Array], jax.Array],
                 config: MAMSConfig | None = None) -> Kernel:
    """MAMS on a flat position ``[D]``."""
    config = config or MAMSConfig()
    cap = int(config.max_integration_steps)

    def integration_steps(random_arg, average):
        draw = jnp.ceil(2.0 * average * jax.random.uniform(random_arg))
        return jnp.clip(draw, 1, cap).astype(jnp.int32)

    inner_kernel = blackjax.adjusted_mclmc_dynamic.build_kernel(
        integration_steps_fn=integration_steps)

    def tuning_kernel(rng_key, state, logdensity_fn, step_size, inverse_mass_matrix,
                      integration_steps_params):
        return inner_kernel(rng_key, state, logdensity_fn, step_size,
                            inverse_mass_matrix=inverse_mass_matrix,
                            integration_steps_params=integration_steps_params)

    def init_inner(position, key):
        return blackjax.adjusted_mclmc_dynamic.init(position, logdensity_fn, key)

    def raw(key):  # checkpoints store arrays: the state holds the key's raw bits
        return jax.random.key_data(key) if jnp.issubdtype(key.dtype, jax.dtypes.prng_key) \
            else key

    def init(position, rng_key=None):  # deterministic: the key is not used
        # the random argument is replaced by a fresh key at every step (below)
        return MAMSState(init_inner(position, raw(jax.random.key(0))))

    def step(rng_key, state: MAMSState, parameters: MAMSParameters):
        move_key, length_key = jax.random.split(rng_key)
        inner, info = inner_kernel(
            move_key, state.inner._replace(random_generator_arg=raw(length_key)), logdensity_fn,
            parameters.step_size,
            inverse_mass_matrix=parameters.inverse_mass_matrix,
            integration_steps_params=(parameters.L / parameters.step_size,))
        return MAMSState(inner), MAMSInfo(
            diverging=info.is_divergent, n_steps=info.num_integration_steps,
            acceptance_rate=info.acceptance_rate, energy=info.energy, lp=inner.logdensity,
            step_size=parameters.step_size)

    def warmup(rng_key, position, num_steps: int, tick: Callable[[], None] | None):
        init_key, tune_key = jax.random.split(rng_key)
        state = init_inner(position, raw(init_key))

        emit_tick = host_tick(tick)

        def ticking_kernel(*args, **kwargs):
            emit_tick()
            return tuning_kernel(*args, **kwargs)

        # The tuner's first pass keeps L at target_num_integration_steps * the initial step
        # size while dual averaging moves the step, so a trajectory there has L / step steps.
        # BlackJAX starts the step at 0.2 sqrt(D), far above the tuned steps of our targets:
        # on CartPole (D = 65) the first pass then ran about 300 steps per proposal and the
        # warmup cost 10x the draws. Starting small keeps the first pass short; the second
        # pass re-pins L = target * step.
        dimension = position.shape[-1]
        start = INITIAL_STEP_PER_SQRT_DIMENSION * jnp.sqrt(dimension)
        params = MCLMCAdaptationState(config.target_num_integration_steps * start, start,
                                      jnp.ones(dimension))
        state, parameters, _ = blackjax.adjusted_mclmc_find_L_and_step_size(
            mclmc_kernel=ticking_kernel, logdensity_fn=logdensity_fn,
            num_steps=tuner_num_steps(num_steps), state=state, rng_key=tune_key,
            target=config.target_acceptance_rate, diagonal_preconditioning=True,
            params=params, target_num_integration_steps=config.target_num_integration_steps)
        return state.position, MAMSParameters(jnp.asarray(parameters.step_size),
                                              jnp.asarray(parameters.L),
                                              jnp.asarray(parameters.inverse_mass_matrix))

    def default_parameters(position):
        return MAMSParameters(jnp.asarray(UNTUNED_STEP_SIZE),
                              jnp.asarray(UNTUNED_STEP_SIZE * config.target_num_integration_steps),
                              jnp.ones(position.shape[-1]))

    return Kernel(name="mams", settings=asdict(config), init=init, step=step,
                  position=lambda state: state.inner.position, warmup=warmup,
                  default_parameters=default_parameters)

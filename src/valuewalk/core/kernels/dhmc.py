"""Discontinuous HMC: Laplace momentum and a coordinate-wise integrator (Nishimura, Dunson and
Lu, Biometrika 107(2), 2020), for densities with jumps, in the driver's kernel shape.

BlackJAX and NumPyro have no such kernel (NumPyro's ``MixedHMC`` is for enumerable discrete
sites), so it is written here, from the paper's description; only the adaptation's pieces
(dual averaging, the Welford variance, Stan's window schedule) are BlackJAX's.

The move
--------
The momentum is Laplace, ``p_j ~ Laplace(0, 1)``, kinetic energy ``K(p) = sum_j |p_j|``, so
coordinate ``j`` moves at the constant speed ``scale_j`` in the direction ``sign(p_j)``. One
integration step of size ``eps`` visits every coordinate once, in a fresh uniformly random
order: coordinate ``j`` is proposed at ``x_j + eps scale_j sign(p_j)``; with ``dU`` the change
of the potential ``U = -log density``, the move is taken when ``|p_j| > dU`` and ``|p_j|`` pays
``dU``, otherwise the chain stays and ``p_j`` flips. Energy is conserved exactly, however many
jumps a step crosses; the integrator is volume-preserving, and reversible once the order of each
step is reversed, which a uniformly random order is in law, so a Metropolis step on the (exactly
conserved, up to rounding) energy at the trajectory's end leaves the density invariant. Only
values of the density are used, no gradients.

One draw is ``ceil(u path_length / eps)`` steps, ``u ~ U(0.5, 1.5)`` (capped at
``max_steps``), so a trajectory moves each coordinate about ``path_length`` of its scale
whatever the step; the jitter avoids periodic orbits. Each draw's step is ``eps`` times
``U(0.8, 1.2)``: with one fixed step every coordinate would stay on a lattice through its
starting point (a chain that is not ergodic; the 1-D test of the kernel caught it). A step
costs ``D`` density evaluations.

Warmup
------
Stan's windows as in :mod:`valuewalk.core.kernels.nuts`: the step size by dual averaging on the
share of coordinate moves taken (not flipped; the final Metropolis step accepts almost always,
so it carries no information about the step), and the scales from the Welford variance of the
slow windows' draws (``scale_j`` = the square root of the variance estimate, BlackJAX's
shrunk estimator).

The driver records ``n_steps`` (integration steps), ``density_evaluations`` (``n_steps * D``),
``acceptance_rate`` (the final Metropolis step's), ``coordinate_acceptance`` (the share of
coordinate moves taken), ``energy`` (the energy change, rounding only), ``diverging`` (a
non-finite density met), ``lp`` and ``step_size``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict
from typing import NamedTuple

import jax
import jax.numpy as jnp
from blackjax.adaptation.metric_recipes import lookup_recipe
from blackjax.adaptation.step_size import DualAveragingAdaptationState, dual_averaging_adaptation
from blackjax.adaptation.window_adaptation import build_schedule

from valuewalk.core.kernels import Kernel, Tuning
from valuewalk.core.kernels.configs import DHMCConfig

__all__ = ["DHMCConfig", "DHMCState", "DHMCParameters", "DHMCInfo", "DHMCTuningState",
           "UNADAPTED_STEP_SIZE", "INITIAL_STEP_SIZE", "coordinate_sweep", "build_kernel"]

UNADAPTED_STEP_SIZE = 0.5  # in units of each coordinate's scale, without warmup
INITIAL_STEP_SIZE = 0.5  # where the dual averaging starts
STEP_JITTER = 0.2  # each draw's step size is the tuned one times U(1 - jitter, 1 + jitter)


class DHMCState(NamedTuple):
    """One chain: the position ``[D]`` and its log density."""

    position: jax.Array
    logdensity: jax.Array


class DHMCParameters(NamedTuple):
    """Per chain: ``step_size`` scalar (in units of the scales), ``scale [D]``."""

    step_size: jax.Array
    scale: jax.Array


class DHMCInfo(NamedTuple):
    """Recorded at every draw (names of the posterior file's ``sample_stats``)."""

    diverging: jax.Array
    n_steps: jax.Array
    density_evaluations: jax.Array
    acceptance_rate: jax.Array
    coordinate_acceptance: jax.Array
    energy: jax.Array
    lp: jax.Array
    step_size: jax.Array


class DHMCTuningState(NamedTuple):
    """One chain in the window adaptation: its state, the dual averaging of the step size,
    the Welford variance estimate, and the step size and scales in force."""

    chain: DHMCState
    dual_averaging: DualAveragingAdaptationState
    metric: NamedTuple
    step_size: jax.Array
    scale: jax.Array


def coordinate_sweep(logdensity_fn: Callable, position, logdensity, momentum, order,
                     displacement):
    """One coordinate-wise integration step: the coordinates in ``order`` (int ``[D]``), each
    moved by ``displacement_j sign(p_j)`` when its kinetic energy ``|p_j|`` covers the rise of
    the potential, else its momentum flipped. Returns ``(position, logdensity, momentum,
    moves taken, non-finite densities met)``. Exactly energy-conserving: ``-logdensity +
    sum |momentum|`` is unchanged up to rounding."""

    def visit(index, carry):
        x, lp, p, taken, bad = carry
        j = order[index]
        proposal = x.at[j].add(displacement[j] * jnp.sign(p[j]))
        proposal_lp = logdensity_fn(proposal)
        rise = lp - proposal_lp  # dU
        finite = jnp.isfinite(proposal_lp)
        take = finite & (jnp.abs(p[j]) > rise)
        x = jnp.where(take, proposal, x)
        lp = jnp.where(take, proposal_lp, lp)
        p = p.at[j].set(jnp.where(take, p[j] - jnp.sign(p[j]) * rise, -p[j]))
        return x, lp, p, taken + take.astype(jnp.int32), bad | ~finite

    return jax.lax.fori_loop(0, position.shape[-1], visit,
                             (position, logdensity, momentum, jnp.zeros((), jnp.int32),
                              jnp.zeros((), bool)))


def _window_tuning(config: DHMCConfig, init: Callable, step: Callable) -> Callable[[int], Tuning]:
    """``num_steps -> Tuning`` of the kernel's ``init`` and ``step``: Stan's windows, the step
    size by dual averaging on the share of coordinate moves taken, the scales from the slow
    windows' Welford variance (module docstring)."""

    def tuning(num_steps_total: int) -> Tuning:
        schedule = jnp.asarray(build_schedule(num_steps_total), dtype=jnp.int32)
        metric = lookup_recipe("welford_diag").build_core()
        da_init, da_update, da_final = dual_averaging_adaptation(config.target_acceptance_rate)

        def init_tuning(position):
            metric_state = metric.init(position.shape[-1])
            return DHMCTuningState(init(position), da_init(INITIAL_STEP_SIZE), metric_state,
                                   jnp.asarray(INITIAL_STEP_SIZE, position.dtype),
                                   jnp.sqrt(metric_state.inverse_mass_matrix))

        def parameters(state: DHMCTuningState):
            return state.chain, DHMCParameters(state.step_size, state.scale)

        def adapt(state: DHMCTuningState, chain: DHMCState, info: DHMCInfo, index):
            stage, window_end = schedule[index, 0], schedule[index, 1].astype(bool)
            dual = da_update(state.dual_averaging, info.coordinate_acceptance)
            metric_state = jax.lax.cond(stage == 1,
                                        lambda m: metric.update(m, chain.position, None),
                                        lambda m: m, state.metric)

            def end_window(dual, metric_state):
                return da_init(da_final(dual)), metric.final(metric_state)

            dual, metric_state = jax.lax.cond(window_end, end_window, lambda d, m: (d, m),
                                              dual, metric_state)
            return DHMCTuningState(chain, dual, metric_state,
                                   jnp.exp(dual.log_step_size).astype(state.step_size.dtype),
                                   jnp.sqrt(metric_state.inverse_mass_matrix))

        def tuning_step(rng_key, state: DHMCTuningState, index):
            chain, params = parameters(state)
            chain, info = step(rng_key, chain, params)
            return adapt(state, chain, info, index)

        def final(state: DHMCTuningState):
            dual = state.dual_averaging  # as NUTS's final (valuewalk.core.kernels.nuts)
            log_step_size = jnp.where(dual.step > 1, dual.log_step_size_avg, dual.log_step_size)
            return state.chain.position, DHMCParameters(jnp.exp(log_step_size), state.scale)

        return Tuning(init_tuning, tuning_step, final, parameters, adapt)

    return tuning


def build_kernel(logdensity_fn: Callable[[jax.Array], jax.Array],
                 config: DHMCConfig | None = None, **options) -> Kernel:
    """DHMC on a flat position ``[D]``; ``logdensity_fn``'s value is all it reads.

    ``options`` (a model's ``kernel_options``: a guide for NUTS, a refractive integrator) are
    accepted and not used: the coordinate-wise integrator needs neither, since it crosses jumps
    by their value."""
    config = config or DHMCConfig()
    cap = int(config.max_steps)

    def init(position, rng_key=None):  # deterministic: the key is not used
        return DHMCState(position, logdensity_fn(position))

    def num_steps(key, step_size):
        jitter = jax.random.uniform(key, minval=0.5, maxval=1.5)
        return jnp.clip(jnp.ceil(jitter * config.path_length / step_size), 1, cap
                        ).astype(jnp.int32)

    def step(rng_key, state: DHMCState, parameters: DHMCParameters):
        momentum_key, length_key, order_key, accept_key = jax.random.split(rng_key, 4)
        dimension = state.position.shape[-1]
        momentum = jax.random.laplace(momentum_key, (dimension,), state.position.dtype)
        steps_key, size_key = jax.random.split(length_key)
        # a fixed displacement would keep each coordinate on a lattice through its start
        step_size = parameters.step_size * jax.random.uniform(
            size_key, minval=1 - STEP_JITTER, maxval=1 + STEP_JITTER)
        displacement = step_size * parameters.scale
        steps = num_steps(steps_key, parameters.step_size)

        def integrate(carry):
            index, x, lp, p, taken, bad = carry
            order = jax.random.permutation(jax.random.fold_in(order_key, index), dimension)
            x, lp, p, moved, met = coordinate_sweep(logdensity_fn, x, lp, p, order,
                                                    displacement)
            return index + 1, x, lp, p, taken + moved, bad | met

        _, x, lp, p, taken, bad = jax.lax.while_loop(
            lambda carry: carry[0] < steps, integrate,
            (jnp.zeros((), jnp.int32), state.position, state.logdensity, momentum,
             jnp.zeros((), jnp.int32), jnp.zeros((), bool)))
        energy = (-lp + jnp.sum(jnp.abs(p))) - (-state.logdensity + jnp.sum(jnp.abs(momentum)))
        acceptance = jnp.where(jnp.isfinite(energy), jnp.minimum(1.0, jnp.exp(-energy)), 0.0)
        accepted = jax.random.uniform(accept_key) < acceptance
        new = DHMCState(jnp.where(accepted, x, state.position),
                        jnp.where(accepted, lp, state.logdensity))
        return new, DHMCInfo(
            diverging=bad, n_steps=steps, density_evaluations=steps * dimension,
            acceptance_rate=acceptance,
            coordinate_acceptance=(taken / (steps * dimension)).astype(state.position.dtype),
            energy=energy, lp=new.logdensity, step_size=parameters.step_size)

    tuning = _window_tuning(config, init, step)

    def default_parameters(position):
        return DHMCParameters(jnp.asarray(UNADAPTED_STEP_SIZE), jnp.ones(position.shape[-1]))

    return Kernel(name="dhmc", settings=asdict(config), init=init, step=step,
                  position=lambda state: state.position, warmup=None, tuning=tuning,
                  default_parameters=default_parameters)

"""NUTS (BlackJAX) with window adaptation, for smooth densities and for piecewise-smooth ones.

NUTS and its window adaptation (step size by dual averaging, diagonal or dense mass matrix)
come from BlackJAX; this module only puts them in the driver's
:class:`~valuewalk.core.kernels.Kernel` shape and adds three ways of sampling a density whose
exact value is not smooth. The adaptation's loop over Stan's schedule is written out here, from
BlackJAX's dual averaging, Welford recipes and schedule, as one step per iteration, so that the
driver can run it a chunk at a time (progress, checkpoints, the time budget); step for step it
is ``blackjax.window_adaptation``'s (``tests/core/test_kernels.py``).

Adapting on a guide density
---------------------------
With ``guide_logdensity_fn`` the warmup adapts on the guide, and NUTS then samples
``logdensity_fn`` with the adapted step size and mass matrix. This is how the exact ValueWalk
target is sampled. Its log Jacobian is piecewise constant, so dual averaging on the exact target
sees acceptance rates that no step size fixes and shrinks the step size towards zero (every draw
at the maximum tree depth). The ValueWalk ``logdensity_fn`` returns the exact value but the
gradient of the smooth guide (``guide + stop_gradient(exact - guide)``), so the leapfrog
integrator follows the guide's force field while NUTS weighs every trajectory point by the exact
density. This stays exact: leapfrog with *any* position-dependent force is volume-preserving and
reversible, and NUTS with such an integrator and a fixed step size and mass matrix leaves the
density it weighs with invariant.

Per-draw correction
-------------------
With ``log_correction_fn`` NUTS moves on the guide alone and each move is accepted by a
Metropolis step on ``exact - guide``: one exact evaluation per draw instead of per leapfrog
step, but the acceptance falls as the state space grows (figures in ``benchmarks/RESULTS.md``).

Refraction
----------
With ``integrator`` (:mod:`valuewalk.core.kernels.refraction`) there is no guide: the
integrator crosses each jump of the exact density where it happens, by refraction or
reflection of the momentum, so warmup and sampling both run on the exact density and the
energy error NUTS sees is the smooth part's alone.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict
from typing import NamedTuple

import blackjax
import jax
import jax.numpy as jnp
from blackjax.adaptation.metric_recipes import lookup_recipe
from blackjax.adaptation.step_size import DualAveragingAdaptationState, dual_averaging_adaptation
from blackjax.adaptation.window_adaptation import build_schedule

from valuewalk.core.errors import InputError
from valuewalk.core.kernels import Kernel, Tuning
from valuewalk.core.kernels.configs import NUTSConfig
from valuewalk.core.kernels.refraction import RefractiveLeapfrog

__all__ = [
    "NUTSConfig", "NUTSState", "NUTSParameters", "NUTSTuningState", "NUTSInfo",
    "UNADAPTED_STEP_SIZE", "INITIAL_STEP_SIZE", "build_kernel",
]


class NUTSState(NamedTuple):
    """One chain: BlackJAX's HMC state and the log Metropolis weight of the per-draw correction
    (zero without one)."""

    hmc: blackjax.mcmc.hmc.HMCState
    log_weight: jax.Array


class NUTSParameters(NamedTuple):
    """Adapted per chain: ``step_size`` scalar, ``inverse_mass_matrix`` [D] or [D, D]."""

    step_size: jax.Array
    inverse_mass_matrix: jax.Array


class NUTSTuningState(NamedTuple):
    """One chain in the window adaptation: the HMC state, the dual averaging of the step size,
    the mass matrix's Welford estimate, the step size and inverse mass matrix in force, and
    whether the windows tune the mass matrix (False: a warm start's, the step size alone)."""

    hmc: blackjax.mcmc.hmc.HMCState
    dual_averaging: DualAveragingAdaptationState
    metric: NamedTuple
    step_size: jax.Array
    inverse_mass_matrix: jax.Array
    tunes_metric: jax.Array


class NUTSInfo(NamedTuple):
    """Recorded at every draw (names of the posterior file's ``sample_stats``)."""

    diverging: jax.Array
    tree_depth: jax.Array
    n_steps: jax.Array
    acceptance_rate: jax.Array
    energy: jax.Array
    lp: jax.Array
    correction_accepted: jax.Array
    step_size: jax.Array
    truncated_drift: jax.Array  # refraction: a drift met MAX_CROSSINGS (always False without)
    boundaries: jax.Array  # refraction: cell boundaries met along the trajectory (else 0)


UNADAPTED_STEP_SIZE = 0.1  # without warmup
INITIAL_STEP_SIZE = 1.0  # where the window adaptation starts (BlackJAX's default)


class _Leapfrog(NamedTuple):
    """What differs between BlackJAX's velocity Verlet and a refractive integrator:

    * ``nuts_step``: BlackJAX's NUTS kernel on that integrator;
    * ``init``: ``(position [D], logdensity_fn) -> HMCState``;
    * ``restart``: ``HMCState -> HMCState`` a trajectory starts from (a refractive state is
      rebuilt from its position, so that its per-trajectory counters start at zero);
    * ``gradient``: ``HMCState -> [D]``, the log density's gradient;
    * ``trajectory_stats``: NUTS info -> ``(truncated_drift, boundaries)``: whether the
      trajectory ended at a drift truncated by ``max_crossings`` (such a state has log density
      -inf, so it is one of the trajectory's two ends), and the greedy-policy boundaries met
      (refracted or reflected) along the final trajectory, from its start to either end (the
      steps of a subtree that NUTS discarded are not counted); ``(False, 0)`` for Verlet.
    """

    nuts_step: Callable
    init: Callable
    restart: Callable
    gradient: Callable
    trajectory_stats: Callable


def _verlet() -> _Leapfrog:
    def trajectory_stats(info):
        return jnp.zeros((), bool), jnp.zeros((), jnp.int32)

    return _Leapfrog(blackjax.nuts.build_kernel(), blackjax.nuts.init, lambda hmc: hmc,
                     lambda hmc: hmc.logdensity_grad, trajectory_stats)


def _refractive(integrator: RefractiveLeapfrog) -> _Leapfrog:
    def trajectory_stats(info):
        left = info.trajectory_leftmost_state.logdensity_grad
        right = info.trajectory_rightmost_state.logdensity_grad
        return left.truncated | right.truncated, left.crossings + right.crossings

    return _Leapfrog(blackjax.nuts.build_kernel(integrator=integrator.integrator),
                     lambda position, logdensity_fn: integrator.init(position),
                     lambda hmc: integrator.init(hmc.position),
                     lambda hmc: hmc.logdensity_grad.gradient, trajectory_stats)


def _metropolis_correction(rng_key, state: NUTSState, proposal, proposal_weight):
    """``(hmc state, log weight, accepted)``: the Metropolis correction of a NUTS move on the
    smooth density by the log weight ``exact - guide`` (module docstring)."""
    accepted = jnp.log(jax.random.uniform(rng_key)) < proposal_weight - state.log_weight
    hmc = jax.tree.map(lambda new, old: jnp.where(accepted, new, old), proposal, state.hmc)
    return hmc, jnp.where(accepted, proposal_weight, state.log_weight), accepted


def _window_tuning(config: NUTSConfig, leapfrog: _Leapfrog, adapt_fn: Callable,
                   correction: Callable, two_parts: bool) -> Callable[[int], Tuning]:
    """``num_steps -> Tuning`` of :func:`build_kernel`'s kernel; ``two_parts``: the sampling
    step moves on ``adapt_fn`` uncorrected, so the tuning has ``parameters`` and ``adapt``."""
    nuts_step, depth = leapfrog.nuts_step, int(config.max_tree_depth)

    def tuning(num_steps: int) -> Tuning:
        """BlackJAX's window adaptation (Stan's schedule: dual averaging of the step size,
        Welford estimates of the mass matrix in doubling windows) as init/step/final, so the
        driver can run it a chunk at a time. The same steps as ``blackjax.window_adaptation``
        (``metric`` welford_diag or welford_dense, initial step size 1), on
        ``guide_logdensity_fn`` where one is given."""
        schedule = jnp.asarray(build_schedule(num_steps), dtype=jnp.int32)
        metric = lookup_recipe("welford_dense" if config.dense_mass else "welford_diag"
                               ).build_core()
        da_init, da_update, da_final = dual_averaging_adaptation(config.target_acceptance_rate)

        def init(position):
            metric_state = metric.init(position.shape[-1])
            return NUTSTuningState(leapfrog.init(position, adapt_fn),
                                   da_init(INITIAL_STEP_SIZE), metric_state,
                                   jnp.asarray(INITIAL_STEP_SIZE, position.dtype),
                                   metric_state.inverse_mass_matrix, jnp.asarray(True))

        def start_from(position, parameters: NUTSParameters):
            """A warm start's tuning: dual averaging from its step size over every iteration
            (no window ends), its mass matrix kept (no Welford windows)."""
            return NUTSTuningState(leapfrog.init(position, adapt_fn),
                                   da_init(parameters.step_size),
                                   metric.init(position.shape[-1]),
                                   jnp.asarray(parameters.step_size, position.dtype),
                                   parameters.inverse_mass_matrix, jnp.asarray(False))

        def adapted(state: NUTSTuningState, hmc, acceptance_rate, index):
            """The tuning state after iteration ``index`` moved the chain to ``hmc``."""
            stage = jnp.where(state.tunes_metric, schedule[index, 0], 0)
            window_end = state.tunes_metric & schedule[index, 1].astype(bool)
            dual = da_update(state.dual_averaging, acceptance_rate)
            metric_state = jax.lax.cond(stage == 1,  # slow window: the mass matrix learns
                                        lambda m: metric.update(m, hmc.position,
                                                                leapfrog.gradient(hmc)),
                                        lambda m: m, state.metric)

            def end_window(dual, metric_state):
                metric_state = metric.final(metric_state)
                return da_init(da_final(dual)), metric_state

            dual, metric_state = jax.lax.cond(window_end, end_window,
                                              lambda d, m: (d, m), dual, metric_state)
            inverse_mass_matrix = jnp.where(state.tunes_metric, metric_state.inverse_mass_matrix,
                                            state.inverse_mass_matrix)
            return NUTSTuningState(hmc, dual, metric_state,
                                   jnp.exp(dual.log_step_size).astype(state.step_size.dtype),
                                   inverse_mass_matrix, state.tunes_metric)

        def step(rng_key, state: NUTSTuningState, index):
            hmc, info = nuts_step(rng_key, leapfrog.restart(state.hmc), adapt_fn,
                                  state.step_size, state.inverse_mass_matrix, depth)
            return adapted(state, hmc, info.acceptance_rate, index)

        def parameters(state: NUTSTuningState):
            return (NUTSState(state.hmc, correction(state.hmc.position)),
                    NUTSParameters(state.step_size, state.inverse_mass_matrix))

        def adapt(state: NUTSTuningState, chain_state: NUTSState, info: NUTSInfo, index):
            return adapted(state, chain_state.hmc, info.acceptance_rate, index)

        def final(state: NUTSTuningState):
            # Stopped right after a slow window (the time budget can end the warmup there),
            # the dual averaging has restarted and made no update: BlackJAX's restart sets its
            # average to log 1, so the step it restarted from (the average the window ended
            # with) stands in. After one update the average is that step, so nothing else moves.
            dual = state.dual_averaging
            log_step_size = jnp.where(dual.step > 1, dual.log_step_size_avg, dual.log_step_size)
            return state.hmc.position, NUTSParameters(jnp.exp(log_step_size),
                                                      state.inverse_mass_matrix)

        if two_parts:
            return Tuning(init, step, final, parameters, adapt, start_from)
        return Tuning(init, step, final, start_from=start_from)

    return tuning


def build_kernel(
    logdensity_fn: Callable[[jax.Array], jax.Array],
    config: NUTSConfig | None = None,
    guide_logdensity_fn: Callable[[jax.Array], jax.Array] | None = None,
    log_correction_fn: Callable[[jax.Array], jax.Array] | None = None,
    integrator: RefractiveLeapfrog | None = None,
) -> Kernel:
    """NUTS on a flat position ``[D]``.

    Parameters
    ----------
    logdensity_fn : flat position [D] -> scalar log density to sample.
    guide_logdensity_fn : optional smooth density the warmup adapts on (module docstring).
    log_correction_fn : optional flat position -> scalar, ``log target - log guide``. When given,
        NUTS moves on ``guide_logdensity_fn`` and every move is accepted with probability
        ``min(1, exp(correction(new) - correction(old)))``, so that the draws follow
        ``guide * exp(correction)`` exactly; ``logdensity_fn`` is then not evaluated.
    integrator : optional :class:`~valuewalk.core.kernels.refraction.RefractiveLeapfrog` in
        place of velocity Verlet, in warmup and sampling alike; the chain's state is then
        built by its ``init`` (rebuilt from the position at every draw), and
        ``logdensity_fn`` must have its value (``smooth + jump``).
    """
    config = config or NUTSConfig()
    if log_correction_fn is not None and guide_logdensity_fn is None:
        raise InputError("a per-draw correction needs the guide density it corrects")
    if integrator is not None and (guide_logdensity_fn is not None
                                   or log_correction_fn is not None):
        raise InputError("the refractive integrator integrates the exact density: it takes "
                         "no guide and no per-draw correction")
    adapt_fn = guide_logdensity_fn or logdensity_fn
    sample_fn = adapt_fn if log_correction_fn is not None else logdensity_fn
    correction = log_correction_fn or (lambda position: jnp.zeros(()))
    leapfrog = _verlet() if integrator is None else _refractive(integrator)
    nuts_step = leapfrog.nuts_step
    depth = int(config.max_tree_depth)

    def init(position, rng_key=None):  # deterministic: the key is not used
        return NUTSState(leapfrog.init(position, sample_fn), correction(position))

    def step(rng_key, state: NUTSState, parameters: NUTSParameters):
        # without a correction the whole key is NUTS's, as in the tuning's iterations (which
        # can then run this step: Tuning.parameters and Tuning.adapt)
        nuts_key, accept_key = ((rng_key, None) if log_correction_fn is None
                                else jax.random.split(rng_key))
        proposal, info = nuts_step(nuts_key, leapfrog.restart(state.hmc), sample_fn,
                                   parameters.step_size, parameters.inverse_mass_matrix, depth)
        if log_correction_fn is None:
            hmc, log_weight, accepted = proposal, state.log_weight, jnp.ones((), bool)
        else:
            hmc, log_weight, accepted = _metropolis_correction(
                accept_key, state, proposal, correction(proposal.position))
        truncated_drift, boundaries = leapfrog.trajectory_stats(info)
        return NUTSState(hmc, log_weight), NUTSInfo(
            diverging=info.is_divergent,
            tree_depth=info.num_trajectory_expansions,
            n_steps=info.num_integration_steps,
            acceptance_rate=info.acceptance_rate,
            energy=info.energy,
            lp=hmc.logdensity + log_weight,
            correction_accepted=accepted,
            step_size=parameters.step_size,
            truncated_drift=truncated_drift,
            boundaries=boundaries,
        )

    # the sampling step is the tuning's where both move on one density, uncorrected
    tuning = _window_tuning(config, leapfrog, adapt_fn, correction,
                            two_parts=guide_logdensity_fn is None and log_correction_fn is None)

    def default_parameters(position):
        dimension = position.shape[-1]
        return NUTSParameters(
            jnp.asarray(UNADAPTED_STEP_SIZE),
            jnp.eye(dimension) if config.dense_mass else jnp.ones(dimension))

    return Kernel(
        name="nuts",
        settings={**asdict(config), "guided": guide_logdensity_fn is not None,
                  "correction": "draw" if log_correction_fn is not None else "trajectory",
                  **({} if integrator is None else {"integrator": "refraction"})},
        init=init, step=step, position=lambda state: state.hmc.position, warmup=None,
        tuning=tuning,
        # the refractive drift's loop runs as long as its chain's crossings: vmapped chains
        # would all wait for the one with most (RESULTS.md, section "convergence")
        chain_map="vmap" if integrator is None else "sequential",
        default_parameters=default_parameters)

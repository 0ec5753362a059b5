"""NUTS (BlackJAX) with window adaptation, weighted by an exact density or Metropolis-corrected.

NUTS and its window adaptation (step size by dual averaging, diagonal or dense mass matrix)
come from BlackJAX; this module only puts them in the driver's
:class:`~valuewalk.core.kernels.Kernel` shape and adds two ways of sampling a density whose
exact value is not smooth.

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
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import NamedTuple

import blackjax
import jax
import jax.numpy as jnp

from valuewalk.core.errors import InputError
from valuewalk.core.kernels import Kernel, host_tick
from valuewalk.core.options import option


@dataclass(frozen=True)
class NUTSConfig:
    """NUTS settings.

    Attributes
    ----------
    dense_mass : adapt a dense mass matrix (default diagonal).
    max_tree_depth : maximum number of trajectory doublings (1023 leapfrog steps at 10).
    target_acceptance_rate : of the step-size adaptation.
    """

    dense_mass: bool = option(False, "mass matrix adapted in warmup", flag="--mass",
                              choices={"diagonal": False, "dense": True})
    max_tree_depth: int = option(10, "NUTS maximum tree depth")
    target_acceptance_rate: float = option(0.8, "target acceptance rate of the step-size "
                                           "adaptation", flag="--target-acceptance")

    def __post_init__(self) -> None:
        if int(self.max_tree_depth) < 1:
            raise InputError("max tree depth must be at least 1")
        if not 0 < self.target_acceptance_rate < 1:
            raise InputError("target acceptance rate must lie in (0, 1)")


class NUTSState(NamedTuple):
    """One chain: BlackJAX's HMC state and the log Metropolis weight of the per-draw correction
    (zero without one)."""

    hmc: blackjax.mcmc.hmc.HMCState
    log_weight: jax.Array


class NUTSParameters(NamedTuple):
    """Adapted per chain: ``step_size`` scalar, ``inverse_mass_matrix`` [D] or [D, D]."""

    step_size: jax.Array
    inverse_mass_matrix: jax.Array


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


UNADAPTED_STEP_SIZE = 0.1


def build_kernel(
    logdensity_fn: Callable[[jax.Array], jax.Array],
    config: NUTSConfig | None = None,
    guide_logdensity_fn: Callable[[jax.Array], jax.Array] | None = None,
    log_correction_fn: Callable[[jax.Array], jax.Array] | None = None,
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
    """
    config = config or NUTSConfig()
    if log_correction_fn is not None and guide_logdensity_fn is None:
        raise InputError("a per-draw correction needs the guide density it corrects")
    adapt_fn = guide_logdensity_fn or logdensity_fn
    sample_fn = adapt_fn if log_correction_fn is not None else logdensity_fn
    correction = log_correction_fn or (lambda position: jnp.zeros(()))
    nuts_step = blackjax.nuts.build_kernel()
    depth = int(config.max_tree_depth)

    def init(position, rng_key=None):  # deterministic: the key is not used
        return NUTSState(blackjax.nuts.init(position, sample_fn), correction(position))

    def step(rng_key, state: NUTSState, parameters: NUTSParameters):
        nuts_key, accept_key = jax.random.split(rng_key)
        proposal, info = nuts_step(nuts_key, state.hmc, sample_fn, parameters.step_size,
                                   parameters.inverse_mass_matrix, depth)
        if log_correction_fn is None:
            hmc, log_weight, accepted = proposal, state.log_weight, jnp.ones((), bool)
        else:
            # Metropolis correction of a NUTS move on the smooth density (module docstring).
            proposal_weight = correction(proposal.position)
            accepted = jnp.log(jax.random.uniform(accept_key)) < proposal_weight - state.log_weight
            hmc = jax.tree.map(lambda new, old: jnp.where(accepted, new, old), proposal, state.hmc)
            log_weight = jnp.where(accepted, proposal_weight, state.log_weight)
        return NUTSState(hmc, log_weight), NUTSInfo(
            diverging=info.is_divergent,
            tree_depth=info.num_trajectory_expansions,
            n_steps=info.num_integration_steps,
            acceptance_rate=info.acceptance_rate,
            energy=info.energy,
            lp=hmc.logdensity + log_weight,
            correction_accepted=accepted,
            step_size=parameters.step_size,
        )

    def warmup(rng_key, position, num_steps: int, tick: Callable[[], None] | None):
        emit_tick = host_tick(tick)

        def adaptation_info(state, info, adaptation_state):
            emit_tick()  # one call per step for all chains: live progress
            return None

        adaptation = blackjax.window_adaptation(
            blackjax.nuts, adapt_fn, is_mass_matrix_diagonal=not config.dense_mass,
            target_acceptance_rate=config.target_acceptance_rate,
            adaptation_info_fn=adaptation_info, max_num_doublings=depth)
        (state, parameters), _ = adaptation.run(rng_key, position, num_steps=num_steps)
        return state.position, NUTSParameters(parameters["step_size"],
                                              parameters["inverse_mass_matrix"])

    def default_parameters(position):
        dimension = position.shape[-1]
        return NUTSParameters(
            jnp.asarray(UNADAPTED_STEP_SIZE),
            jnp.eye(dimension) if config.dense_mass else jnp.ones(dimension))

    return Kernel(
        name="nuts",
        settings={**asdict(config), "guided": guide_logdensity_fn is not None,
                  "correction": "draw" if log_correction_fn is not None else "trajectory"},
        init=init, step=step, position=lambda state: state.hmc.position, warmup=warmup,
        default_parameters=default_parameters)

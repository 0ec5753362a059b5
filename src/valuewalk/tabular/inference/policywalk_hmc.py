"""PolicyWalk-HMC (paper Appendix C.1): NUTS directly in reward space.

Every log-density evaluation solves the MDP for Q*_R by policy iteration (warm-started from the
greedy policy at the MAP, which is the optimal policy for most draws), then differentiates
``Q = R + diag(c) P (I - diag(c) P_pi)^-1 R_pi`` with the optimal policy held fixed: the policy
is piecewise constant in R, so its derivative is zero almost everywhere, and Q*_R is continuous
across the boundaries, so the density is continuous and NUTS applies without a correction.
No Jacobian term: the chain variable is the reward itself.

The MDP is held as successor lists (:class:`~valuewalk.tabular.mdp.bellman.SparseMDP`, no
``[S, A, S]`` array): each policy evaluation is a fixed-point solve of ``O(S K)`` an
iteration, and the gradient its adjoint solve (:mod:`valuewalk.tabular.mdp.planning`). It shares
no move with ValueWalk (another space, another density, no refraction), which makes it the
second exact sampler that checks the first at sizes no reference reaches.
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass
from typing import NamedTuple

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np
from blackjax.mcmc.hmc import HMCState
from blackjax.mcmc.integrators import IntegratorState

from valuewalk.core.driver import ChainConfig
from valuewalk.core.kernels.nuts import NUTSConfig
from valuewalk.core.kernels.refraction import RefractiveLeapfrog
from valuewalk.core.model import ByIdentity
from valuewalk.core.precision import require_x64
from valuewalk.core.sampling import infer
from valuewalk.data.demonstrations import Demonstrations
from valuewalk.tabular.inference.reward_space import starting_reward
from valuewalk.tabular.likelihood import (
    demonstrated_pairs,
    likelihood_groups,
    per_pair_of_q_draws,
)
from valuewalk.tabular.mdp import TabularMDP
from valuewalk.tabular.mdp.bellman import SparseMDP
from valuewalk.tabular.mdp.planning import (
    policy_iteration,
    policy_values,
    q_from_values,
    reward_per_action,
)
from valuewalk.tabular.model import (
    ModelConfig,
    boltzmann_log_likelihood,
    demonstration_counts,
    fingerprint,
    likelihood_rows,
    log_prior_of,
)
from valuewalk.tabular.priors import RewardLogPrior
from valuewalk.tabular.results import tabular_inference_data

__all__ = [
    "optimal_q_fn", "PolicyCarry", "warm_started_leapfrog", "PolicyWalkHMCModel",
    "prepare_reward_space", "reward_space_inference_data", "sample_policywalk_hmc",
]


def optimal_q_fn(mdp: TabularMDP, warm_start_policy: np.ndarray):
    """``(reward, warm policy [S] = the given one) -> (Q*_R [S, A], optimal policy [S])``,
    differentiable almost everywhere in the reward (policy held fixed); the MDP as successor
    lists. Policy iteration reaches the same optimum from any start; the start only sets how
    many evaluations it takes."""
    return optimal_q_of(SparseMDP.from_mdp(mdp), jnp.asarray(warm_start_policy, dtype=jnp.int32))


def optimal_q_of(sparse: SparseMDP, default_start: jax.Array):
    """:func:`optimal_q_fn` on the MDP's successor lists and the warm policy ``[S]`` as arrays
    (pure JAX: traceable with them as arguments)."""

    def optimal_q(reward, warm_start=None):
        reward_sa = reward_per_action(reward, sparse.num_actions)
        start = default_start if warm_start is None else warm_start
        _, policy = policy_iteration(sparse, jax.lax.stop_gradient(reward_sa), start)
        return (q_from_values(sparse, reward_sa, policy_values(sparse, reward_sa, policy)),
                policy)

    return optimal_q


class PolicyCarry(NamedTuple):
    """The ``logdensity_grad`` slot of the chain's states: the gradient and the optimal policy
    at the state's reward, the next evaluation's warm start. ``truncated`` and ``crossings``
    are the refractive integrator's records (:class:`~valuewalk.core.kernels.refraction.JumpCarry`):
    the density is continuous, so no drift is truncated and no boundary is crossed."""

    gradient: jax.Array
    policy: jax.Array
    truncated: jax.Array
    crossings: jax.Array

    @classmethod
    def at(cls, gradient: jax.Array, policy: jax.Array) -> PolicyCarry:
        return cls(gradient, policy, jnp.zeros((), bool), jnp.zeros((), jnp.int32))


def warm_started_leapfrog(logdensity_and_policy_fn) -> RefractiveLeapfrog:
    """Velocity Verlet whose states carry the optimal policy, so that each gradient's policy
    iteration starts from the previous leapfrog point's policy (along a trajectory it changes
    at a few states a step, so one or two evaluations suffice instead of many from the MAP's
    policy). The density and its gradient are those of the plain integrator: only the cost
    changes. ``logdensity_and_policy_fn``: ``(flat reward, warm policy) -> (log density,
    optimal policy)``."""
    value_and_grad = jax.value_and_grad(logdensity_and_policy_fn, has_aux=True)

    def init(position):
        (value, policy), gradient = value_and_grad(position, None)
        return HMCState(position, value, PolicyCarry.at(gradient, policy))

    def integrator(logdensity_fn, kinetic_energy_fn):
        del logdensity_fn
        velocity_of = jax.grad(kinetic_energy_fn)

        def one_step(state: IntegratorState, step_size) -> IntegratorState:
            carry = state.logdensity_grad
            momentum = state.momentum + 0.5 * step_size * carry.gradient
            position = state.position + step_size * velocity_of(momentum)
            (value, policy), gradient = value_and_grad(position, carry.policy)
            momentum = momentum + 0.5 * step_size * gradient
            return IntegratorState(position, momentum, value,
                                   PolicyCarry.at(gradient, policy))

        return one_step

    return RefractiveLeapfrog(integrator, init)


@dataclass(frozen=True)
class PolicyWalkHMCModel:
    """PolicyWalk-HMC as a :class:`~valuewalk.core.model.Model`: the settings and the reward's
    shape (this value) and the functions of the flat reward and the data (``sparse``: the
    MDP's successor lists, ``rows`` and ``counts``: the demonstrated states' action counts,
    ``rationality``: the expert's alpha, ``warm_start``: the MAP's greedy policy).
    ``model.rationality`` is always 1 here: the rationality is data, so that models of
    several rationalities share their compiled programs."""

    model: ModelConfig
    shape: tuple[int, ...]
    log_prior: RewardLogPrior | None = None
    monitored: str = "reward"

    def _optimal_q(self, data):
        return optimal_q_of(data["sparse"], data["warm_start"])

    def logdensity_and_policy(self, data):
        """``(flat reward, warm policy) -> (log density, optimal policy)``."""
        prior = log_prior_of(self.model, self.log_prior)
        optimal_q, alpha = self._optimal_q(data), data["rationality"]
        rows, counts = data["rows"], data["counts"]

        def logdensity_and_policy(flat_reward, warm_start):
            reward = flat_reward.reshape(self.shape)
            q_values, policy = optimal_q(reward, warm_start)
            likelihood = boltzmann_log_likelihood(q_values, rows, counts, alpha)
            return prior(reward) + likelihood, policy

        return logdensity_and_policy

    def logdensity(self, position, data):
        return self.logdensity_and_policy(data)(position, None)[0]

    def values(self, position, data) -> dict:
        return {"reward": position.reshape(self.shape),
                "q_values": self._optimal_q(data)(position.reshape(self.shape))[0]}

    def kernel_options(self, data) -> dict:
        return {"integrator": warm_started_leapfrog(self.logdensity_and_policy(data))}


def prepare_reward_space(mdp: TabularMDP, demos: Demonstrations, model: ModelConfig,
                         log_prior: RewardLogPrior | None = None
                         ) -> tuple[np.ndarray, PolicyWalkHMCModel, dict]:
    """``(reward0, model, data)`` of the reward-space samplers that solve on successor lists
    (PolicyWalk-HMC, elliptical slice): the MAP's reward (:func:`~valuewalk.tabular.
    reward_space.starting_reward`), the model and its data (the successor lists, the
    demonstrated rows' counts, the rationality, the MAP's greedy policy as the warm start)."""
    reward0, policy0 = starting_reward(mdp, demos, model, log_prior)
    counts = np.asarray(demonstration_counts(mdp, demos))
    rows = likelihood_rows(counts)
    data = {"sparse": SparseMDP.from_mdp(mdp), "rows": jnp.asarray(rows),
            "counts": jnp.asarray(counts[rows]),
            "rationality": jnp.asarray(model.rationality, dtype=float),
            "warm_start": jnp.asarray(policy0, dtype=jnp.int32)}
    reward_model = PolicyWalkHMCModel(dataclasses.replace(model, rationality=1.0),
                                      tuple(reward0.shape),
                                      None if log_prior is None else ByIdentity(log_prior))
    return reward0, reward_model, data


def reward_space_inference_data(sampled, mdp: TabularMDP, demos: Demonstrations,
                                model: ModelConfig, shape: tuple[int, ...], method: str,
                                configs: dict, seed: int, setup_seconds: float):
    """The posterior file of a reward-space run over the flat reward (``sampled``, with the
    derived ``q_values``): ``reward`` of ``shape``, ``q`` = Q*_R, the per-pair likelihood."""
    run = sampled.run
    flat = run.draws["position"]
    q_values = sampled.values["q_values"]
    pairs = demonstrated_pairs(mdp.terminal, demos)
    return tabular_inference_data(
        run, flat.reshape(flat.shape[:2] + tuple(shape)), q_values, "q", method=method,
        configs=configs, seed=seed, setup_seconds=setup_seconds,
        likelihood=likelihood_groups(pairs, demos, per_pair_of_q_draws(
            pairs, model.rationality, q_values)))


def sample_policywalk_hmc(
    mdp: TabularMDP,
    demos: Demonstrations,
    model: ModelConfig = ModelConfig(),
    chains: ChainConfig = ChainConfig(),
    nuts: NUTSConfig = NUTSConfig(),
    log_prior: RewardLogPrior | None = None,
    checkpoint_path: str | os.PathLike | None = None,
) -> az.InferenceData:
    """PolicyWalk-HMC draws of the exact reward posterior, as an InferenceData.

    Same layout as :func:`valuewalk.tabular.inference.valuewalk.sampling.sample_posterior`, with
    ``q`` (Q*_R) as
    the derived variable.
    """
    require_x64()
    start = time.perf_counter()
    reward0, hmc_model, data = prepare_reward_space(mdp, demos, model, log_prior)
    rng = np.random.default_rng(chains.seed)
    initial = reward0.ravel()[None] + rng.normal(size=(chains.num_chains, reward0.size))
    setup_seconds = time.perf_counter() - start
    sampled = infer(hmc_model, data, initial, nuts, chains,
                    fingerprint(mdp, demos, model, log_prior, "policywalk-hmc"),
                    checkpoint_path, derived=("q_values",))
    return reward_space_inference_data(
        sampled, mdp, demos, model, reward0.shape, "policywalk-hmc",
        {"model": model, "chains": chains, "nuts": nuts}, chains.seed, setup_seconds)

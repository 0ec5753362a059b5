"""PolicyWalk-HMC (paper Appendix C.1): NUTS directly in reward space.

Every log-density evaluation solves the MDP for Q*_R by policy iteration (warm-started from the
greedy policy at the MAP, which is the optimal policy for most draws), then differentiates
``Q = R + diag(c) P (I - diag(c) P_pi)^-1 R_pi`` with the optimal policy held fixed: the policy
is piecewise constant in R, so its derivative is zero almost everywhere, and Q*_R is continuous
across the boundaries, so the density is continuous and NUTS applies without a correction.
No Jacobian term: the chain variable is the reward itself.

The MDP is held as successor lists (:class:`~valuewalk.tabular.bellman.SparseMDP`, no
``[S, A, S]`` array): each policy evaluation is a fixed-point solve of ``O(S K)`` an
iteration, and the gradient its adjoint solve (:mod:`valuewalk.tabular.planning`). It shares
no move with ValueWalk (another space, another density, no refraction), which makes it the
second exact sampler that checks the first at sizes no reference reaches.
"""

from __future__ import annotations

import os
import time

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.core.driver import ChainConfig, run_chains
from valuewalk.core.kernels import build_kernel
from valuewalk.core.kernels.nuts import NUTSConfig
from valuewalk.core.precision import require_x64
from valuewalk.tabular.bellman import SparseMDP
from valuewalk.tabular.demos import Demonstrations
from valuewalk.tabular.mdp import TabularMDP
from valuewalk.tabular.model import ModelConfig, fingerprint, log_posterior_fn
from valuewalk.tabular.planning import (
    policy_iteration,
    policy_values,
    q_from_values,
    reward_per_action,
)
from valuewalk.tabular.priors import RewardLogPrior
from valuewalk.tabular.results import tabular_inference_data
from valuewalk.tabular.reward_space import starting_reward


def optimal_q_fn(mdp: TabularMDP, warm_start_policy: np.ndarray):
    """``reward -> Q*_R [S, A]``, differentiable almost everywhere (policy held fixed); the
    MDP as successor lists."""
    model = SparseMDP.from_mdp(mdp)
    warm_start = jnp.asarray(warm_start_policy, dtype=jnp.int32)

    def optimal_q(reward):
        reward_sa = reward_per_action(reward, mdp.num_actions)
        _, policy = policy_iteration(model, jax.lax.stop_gradient(reward_sa), warm_start)
        return q_from_values(model, reward_sa, policy_values(model, reward_sa, policy))

    return optimal_q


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

    Same layout as :func:`valuewalk.tabular.sampling.sample_posterior`, with ``q`` (Q*_R) as
    the derived variable.
    """
    require_x64()
    start = time.perf_counter()
    log_posterior = log_posterior_fn(mdp, demos, model, log_prior)
    reward0, policy0 = starting_reward(mdp, demos, model, log_prior)
    optimal_q = optimal_q_fn(mdp, policy0)
    shape = reward0.shape

    def logdensity_fn(flat_reward):
        reward = flat_reward.reshape(shape)
        return log_posterior(reward, optimal_q(reward))

    rng = np.random.default_rng(chains.seed)
    initial = reward0.ravel()[None] + rng.normal(size=(chains.num_chains, reward0.size))
    setup_seconds = time.perf_counter() - start
    run = run_chains(build_kernel("nuts", logdensity_fn, nuts), initial, chains,
                     checkpoint_path=checkpoint_path,
                     fingerprint=fingerprint(mdp, demos, model, log_prior, "policywalk-hmc"))
    flat = run.draws["position"]
    rewards = flat.reshape(flat.shape[:2] + shape)
    q_values = np.asarray(jax.jit(jax.vmap(jax.vmap(optimal_q)))(jnp.asarray(rewards)))
    return tabular_inference_data(
        run, rewards, q_values, "q", method="policywalk-hmc",
        configs={"model": model, "chains": chains, "nuts": nuts}, seed=chains.seed,
        setup_seconds=setup_seconds)

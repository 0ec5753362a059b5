"""PolicyWalk-HMC (paper Appendix C.1): NUTS directly in reward space.

Every log-density evaluation solves the MDP for Q*_R by policy iteration (warm-started from the
greedy policy at the MAP, which is the optimal policy for most draws), then differentiates
``Q = R + diag(c) P (I - diag(c) P_pi)^-1 R_pi`` with the optimal policy held fixed: the policy
is piecewise constant in R, so its derivative is zero almost everywhere, and Q*_R is continuous
across the boundaries, so the density is continuous and NUTS applies without a correction.
No Jacobian term: the chain variable is the reward itself.
"""

from __future__ import annotations

import os
import time

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.checkpoints import fingerprint
from valuewalk.demos import Demonstrations
from valuewalk.inference import SamplerConfig, run_nuts
from valuewalk.mdp import TabularMDP
from valuewalk.priors import RewardLogPrior
from valuewalk.results import make_inference_data
from valuewalk.tabular.planning import (
    DenseMDP,
    expand_reward,
    policy_iteration,
    policy_values,
    q_from_values,
)
from valuewalk.tabular.reward_space import check_exact, log_posterior_fn, starting_reward
from valuewalk.tabular.valuewalk import TargetConfig


def optimal_q_fn(mdp: TabularMDP, warm_start_policy: np.ndarray):
    """``reward -> Q*_R [S, A]``, differentiable almost everywhere (policy held fixed)."""
    model = DenseMDP.from_mdp(mdp)
    warm_start = jnp.asarray(warm_start_policy, dtype=jnp.int32)

    def optimal_q(reward):
        reward_sa = expand_reward(reward, mdp.num_actions)
        _, policy = policy_iteration(model, jax.lax.stop_gradient(reward_sa), warm_start)
        return q_from_values(model, reward_sa, policy_values(model, reward_sa, policy))

    return optimal_q


def sample_policywalk_hmc(
    mdp: TabularMDP,
    demos: Demonstrations,
    target_config: TargetConfig = TargetConfig(),
    sampler_config: SamplerConfig = SamplerConfig(),
    log_prior: RewardLogPrior | None = None,
    checkpoint_path: str | os.PathLike | None = None,
) -> az.InferenceData:
    """PolicyWalk-HMC draws of the exact reward posterior, as an InferenceData.

    Same layout as :func:`valuewalk.tabular.sampling.sample_posterior`, with ``q`` (Q*_R) as
    the derived variable.
    """
    check_exact(target_config, "PolicyWalk-HMC")
    start = time.perf_counter()
    log_posterior = log_posterior_fn(mdp, demos, target_config, log_prior)
    reward0, policy0 = starting_reward(mdp, demos, target_config, log_prior)
    optimal_q = optimal_q_fn(mdp, policy0)
    shape = reward0.shape

    def logdensity_fn(flat_reward):
        reward = flat_reward.reshape(shape)
        return log_posterior(reward, optimal_q(reward))

    rng = np.random.default_rng(sampler_config.seed)
    initial = reward0.ravel()[None] + rng.normal(size=(sampler_config.num_chains, reward0.size))
    setup_seconds = time.perf_counter() - start
    run = run_nuts(
        logdensity_fn, initial, sampler_config, checkpoint_path=checkpoint_path,
        fingerprint=fingerprint(mdp, demos, target_config, log_prior is None, "policywalk-hmc"),
    )
    run = run._replace(warmup_seconds=run.warmup_seconds + setup_seconds)
    rewards = run.positions.reshape(run.positions.shape[:2] + shape)
    q_values = np.asarray(jax.jit(jax.vmap(jax.vmap(optimal_q)))(jnp.asarray(rewards)))
    return make_inference_data(
        run, rewards, q_values, "q",
        {"target": target_config, "sampler": sampler_config},
        extra_attrs={"method": "policywalk-hmc"},
    )

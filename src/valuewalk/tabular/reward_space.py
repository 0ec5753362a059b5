"""What the reward-space samplers (PolicyWalk, PolicyWalk-HMC) share: the exact log posterior
``log p(R) + sum_n log softmax(alpha Q*_R(s_n, .))[a_n]`` and a starting point."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.demos import Demonstrations
from valuewalk.errors import InputError
from valuewalk.mdp import TabularMDP
from valuewalk.priors import RewardLogPrior, make_prior
from valuewalk.tabular.valuewalk import TargetConfig, build_target


def check_exact(target_config: TargetConfig, method: str) -> None:
    """Reward-space samplers target the exact posterior; ValueWalk-only options are refused."""
    if not target_config.is_exact:
        raise InputError(
            f"{method} samples the exact posterior: --policy soft and --no-jacobian are "
            "ValueWalk options"
        )


def demonstration_counts(mdp: TabularMDP, demos: Demonstrations) -> jax.Array:
    counts = jnp.asarray(demos.counts(mdp.num_states, mdp.num_actions, mdp.terminal))
    if float(counts.sum()) == 0:
        raise InputError("no demonstration pair left outside terminal states")
    return counts


def log_posterior_fn(mdp, demos, target_config: TargetConfig, log_prior: RewardLogPrior | None):
    """``(reward, q_values [S, A]) -> scalar``: prior of the reward plus Boltzmann likelihood."""
    counts = demonstration_counts(mdp, demos)
    prior = log_prior or make_prior(
        target_config.prior, target_config.prior_mean, target_config.prior_std
    )
    alpha = target_config.rationality

    def log_posterior(reward, q_values):
        return prior(reward) + jnp.sum(counts * jax.nn.log_softmax(alpha * q_values, axis=-1))

    return log_posterior


def starting_reward(mdp, demos, target_config: TargetConfig, log_prior=None):
    """``(reward, greedy policy [S])`` at the MAP of ValueWalk's smooth (no-Jacobian) density.

    Both reward-space samplers start their chains around it, as the ValueWalk chains do, so
    that none of the compared methods pays for a burn-in the others skip.
    """
    target = build_target(
        mdp, demos, dataclasses.replace(target_config, preconditioner="policy"), log_prior
    )
    position = target.position_fn(target.map_variable)
    reward = np.asarray(target.reward_fn(position))
    policy = np.asarray(jnp.argmax(target.q_values_fn(position), axis=-1))
    return reward, policy

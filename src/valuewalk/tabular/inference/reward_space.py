"""What the reward-space samplers (PolicyWalk, PolicyWalk-HMC) share: a starting point.

Their log posterior is the prior plus :func:`valuewalk.tabular.model.boltzmann_log_likelihood`
at ``Q*_R``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from valuewalk.tabular.inference.valuewalk import (
    DENSE_DETERMINANT_MAX_STATES,
    ValueWalkConfig,
    build_target,
)
from valuewalk.tabular.model import ModelConfig
from valuewalk.tabular.priors import RewardLogPrior

__all__ = ["starting_reward"]


def starting_reward(mdp, demos, model: ModelConfig, log_prior: RewardLogPrior | None = None):
    """``(reward, greedy policy [S])`` at the MAP of ValueWalk's smooth (no-Jacobian) density.

    Both reward-space samplers start their chains around it, as the ValueWalk chains do, so
    that none of the compared methods pays for a burn-in the others skip.
    """
    # Only the MAP is used: the policy whitening is one dense solve where that is cheap; on
    # larger MDPs (successor lists, no dense transitions) the target is built without the
    # Jacobian, whose MAP is the same, and its default whitening.
    small = mdp.num_states <= DENSE_DETERMINANT_MAX_STATES
    config = ValueWalkConfig(preconditioner="policy") if small else ValueWalkConfig(jacobian=False)
    target = build_target(mdp, demos, model, config, log_prior)
    position = target.position_fn(target.map_variable)
    reward = np.asarray(target.reward_fn(position))
    policy = np.asarray(jnp.argmax(target.q_values_fn(position), axis=-1))
    return reward, policy

"""Tabular ValueWalk log densities.

The chain variable is the state values ``V [S]`` (state rewards), Q-values ``Q [S, A]``
(state-action rewards) or transition values ``U [E]`` on the support entries (state-action-state
rewards, see :func:`valuewalk.tabular.mdp.bellman.reward_from_transition_values`); the reward
follows
from the inverse Bellman map. NUTS moves over a
whitened position ``u`` of the same shape, related to the chain variable by a fixed linear map
(a fixed linear change of variables has a constant Jacobian, so the target is unchanged):

* ``laplace`` (default): ``V = V_map + L^-T u`` with ``L L^T`` the negative Hessian of the smooth
  density at its MAP, so that ``u`` is about standard normal near the MAP;
* ``policy``: ``V = (I - diag(c) P_pi0)^-1 z`` with pi0 the MAP's greedy policy, so that ``z = R``
  wherever the greedy policy is pi0 (for Q the same map by Woodbury).

Both remove the strong prior correlation of values (scales from sigma/(1+gamma) to
sigma/(1-gamma)) that makes NUTS crawl in raw value space; Laplace also whitens the likelihood.

Targets (see :class:`ValueWalkConfig`):

* exact (hard greedy policy + Jacobian): the induced draws of ``R`` follow
  ``p(R | D) ∝ p(R) prod_n softmax(alpha Q*_R(s_n, .))[a_n]`` exactly, the PolicyWalk posterior.
  The Jacobian ``log|det(I - diag(c) P_pi)|`` is piecewise constant in ``V``: its gradient is zero
  and its value jumps where the greedy policy changes. ``logdensity_fn`` returns the exact value
  with the gradient of a smooth guide (the target without the Jacobian, plus a smooth surrogate
  of it); see :mod:`valuewalk.core.kernels.nuts` for why NUTS stays exact.
* soft policy (``policy_temperature`` = beta) and/or no Jacobian: the paper's cheaper
  approximations; with the soft policy the Jacobian term ``log det(I - diag(c) P_soft)`` is
  smooth and differentiated.
"""

from __future__ import annotations

from valuewalk.tabular.inference.valuewalk.config import (
    BANDED_JUMP_MIN_STATES,
    BANDED_MAX_BLOCK_FRACTION,
    BANDED_MIN_STATES,
    CORRECTIONS,
    DENSE_DETERMINANT_MAX_STATES,
    DENSE_WHITENING_MAX_DIMENSION,
    POLICIES,
    PRECONDITIONERS,
    REFRACTION_AUTO_MAX_STATES,
    REFRACTION_MAX_STATES,
    SOFT_DETERMINANT_MIN_STATES,
    SURROGATE_TEMPERATURES,
    SURROGATES,
    Resolved,
    ValueWalkConfig,
    resolve,
)
from valuewalk.tabular.inference.valuewalk.surrogates import (
    logit_spread,
    surrogate_logits_fn,
    surrogate_temperatures,
)
from valuewalk.tabular.inference.valuewalk.target import (
    ValueWalkModel,
    ValueWalkTarget,
    build_target,
    map_estimate,
    prepare,
    target_functions,
)
from valuewalk.tabular.inference.valuewalk.whitening import bellman_factor_affordable

__all__ = [
    "ValueWalkConfig", "resolve", "Resolved", "ValueWalkTarget", "ValueWalkModel", "prepare",
    "target_functions", "build_target",
    "map_estimate", "logit_spread", "surrogate_logits_fn", "surrogate_temperatures",
    "bellman_factor_affordable", "BANDED_JUMP_MIN_STATES", "BANDED_MAX_BLOCK_FRACTION",
    "BANDED_MIN_STATES", "CORRECTIONS", "DENSE_DETERMINANT_MAX_STATES",
    "DENSE_WHITENING_MAX_DIMENSION", "POLICIES", "PRECONDITIONERS", "REFRACTION_AUTO_MAX_STATES",
    "REFRACTION_MAX_STATES", "SOFT_DETERMINANT_MIN_STATES", "SURROGATE_TEMPERATURES",
    "SURROGATES",
]

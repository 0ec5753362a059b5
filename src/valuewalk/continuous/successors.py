"""Successor sets beyond the one recorded successor: from a simulator, or importance-sampled.

The rewards at an evaluation point ``(s, a)`` need ``E_{s' ~ p(. | s, a)}[V(s')]``. Three
estimates (``--successors``):

* ``empirical``: the one successor each demonstration pair happened to have (no set needed);
* ``simulator``: ``K`` successors drawn by stepping a simulator set to ``s``
  (:mod:`valuewalk.continuous.simulators`);
* ``importance`` (the paper's Section 3.2, when the dynamics' density can be evaluated):
  ``K`` successors from a proposal ``q(. | s, a)`` with weights ``w = p(s' | s, a) / q(s' | s, a)``,
  ``E[V(s')] ≈ mean_k w_k V(s'_k)``, unbiased for any proposal that covers ``p``. It needs no
  simulator that can be set to a state, only the density and a proposal
  (:data:`TRANSITION_DENSITIES`).

The evaluation points are every demonstrated state with every action for Discrete actions, and
the demonstrated pairs for Box actions (a continuum of actions has no "every").
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from valuewalk.continuous.data import Transitions
from valuewalk.core.errors import InputError

SUCCESSOR_SETS = ("empirical", "simulator", "importance")


class TransitionDensity(NamedTuple):
    """What the importance-sampled set needs of an environment.

    ``log_density(states [M, d], actions [M, k], next_states [M, K, d]) -> [M, K]``,
    ``propose(states, actions, K, rng) -> (next_states [M, K, d], log q [M, K])`` and
    ``terminates(next_states [..., d]) -> [...] bool``.
    """

    log_density: Callable
    propose: Callable
    terminates: Callable


def _navigation_density() -> TransitionDensity:
    from valuewalk.continuous import navigation

    return TransitionDensity(navigation.transition_log_density, navigation.propose_successors,
                             navigation.in_goal)


TRANSITION_DENSITIES: dict[str, Callable[[], TransitionDensity]] = {
    "valuewalk/SafeNavigation-v0": _navigation_density,
}


def evaluation_pairs(data: Transitions, num_actions: int | None):
    """``(state_index [M], actions [M] or [M, k])`` of the successor sets' evaluation points."""
    size = len(data)
    if num_actions is None:  # Box actions: the demonstrated pairs
        return np.arange(size), data.actions
    return np.repeat(np.arange(size), num_actions), np.tile(np.arange(num_actions), size)


def importance_successor_set(env_id: str, data: Transitions, num_actions: int | None,
                             num_successors: int = 16, seed: int = 0):
    """The importance-sampled set: ``K = num_successors`` proposals per evaluation point with
    their weights ``p / q`` (``num_actions`` None for Box actions)."""
    from valuewalk.continuous.valuewalk import SuccessorSet

    if env_id not in TRANSITION_DENSITIES:
        raise InputError(f"--successors importance needs the transition density of the "
                         f"environment; valuewalk has it for {', '.join(TRANSITION_DENSITIES)}, "
                         f"not {env_id}")
    if num_successors < 1:
        raise InputError(f"successors per pair must be at least 1, got {num_successors}")
    density = TRANSITION_DENSITIES[env_id]()
    state_index, actions = evaluation_pairs(data, num_actions)
    states = data.observations[state_index]
    proposed, log_q = density.propose(states, actions, num_successors,
                                      np.random.default_rng(seed))
    weights = np.exp(density.log_density(states, actions, proposed) - log_q)
    return SuccessorSet(state_index, actions, proposed, ~density.terminates(proposed),
                        weights, "importance")


def weight_effective_size(weights: np.ndarray) -> np.ndarray:
    """``[M]``: Kish's effective sample size ``(sum w)^2 / sum w^2`` of each point's weights."""
    return weights.sum(axis=1) ** 2 / np.maximum((weights**2).sum(axis=1), 1e-300)


def box_simulator_successor_set(env_id: str, data: Transitions, num_successors: int = 16,
                                seed: int = 0):
    """The simulator set for Box actions: each demonstrated pair stepped ``K`` times from its
    state with its action."""
    from valuewalk.continuous.simulators import simulate_steps
    from valuewalk.continuous.valuewalk import SuccessorSet

    following, terminated = simulate_steps(env_id, data.observations, data.actions,
                                           num_successors, seed)
    size = len(data)
    return SuccessorSet(np.arange(size), data.actions, following, ~terminated, None, "simulator")


def successor_set(kind: str, env_id: str, data: Transitions, num_actions: int | None,
                  num_successors: int, seed: int = 0):
    """The set named ``kind`` (None for ``empirical``)."""
    if kind not in SUCCESSOR_SETS:
        raise InputError(f"successors must be one of {', '.join(SUCCESSOR_SETS)}, got {kind!r}")
    if kind == "empirical":
        return None
    if kind == "importance":
        return importance_successor_set(env_id, data, num_actions, num_successors, seed)
    if num_actions is None:
        return box_simulator_successor_set(env_id, data, num_successors, seed)
    from valuewalk.continuous.valuewalk import simulator_successor_set

    return simulator_successor_set(env_id, data, num_actions, num_successors, seed)

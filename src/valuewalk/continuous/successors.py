"""Successor sets beyond the one recorded successor: from a simulator, or importance-sampled.

The rewards at an evaluation point ``(s, a)`` need ``E_{s' ~ p(. | s, a)}[V(s')]``. Three
estimates (``--successors``):

* ``empirical``: the one successor each demonstration pair happened to have (no set needed);
* ``simulator``: ``K`` successors drawn by stepping a simulator set to ``s``
  (:mod:`valuewalk.continuous.simulators`);
* ``importance`` (when the dynamics' density can be evaluated): ``K`` successors from a
  proposal ``q(. | s, a)`` with weights ``w = p(s' | s, a) / q(s' | s, a)``, self-normalised:
  ``E[V(s')] ≈ sum_k w_k V(s'_k) / sum_k w_k``. Biased by ``O(1/K)`` but with a far smaller
  error at small ``K``, and it keeps the effective discount ``gamma`` at every point;
* ``importance-unnormalised`` (the paper's equation, Section 3.2):
  ``E[V(s')] ≈ mean_k w_k V(s'_k)``, unbiased for any proposal that covers ``p``, but its
  effective discount ``gamma mean_k w_k`` varies between points (above 1 at some of them),
  which puts ``|V|``-sized errors into the rewards (measured by
  ``benchmarks/importance_successors.py``: section "importance successors" of
  ``benchmarks/RESULTS.md``).

Both need no simulator that can be set to a state, only the density and a proposal
(:data:`TRANSITION_DENSITIES`).

The evaluation points are every demonstrated state with every action for Discrete actions, and
the demonstrated pairs for Box actions (a continuum of actions has no "every").
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from valuewalk.core.errors import InputError
from valuewalk.data.transitions import Transitions

__all__ = [
    "SUCCESSOR_SETS", "DEFAULT_NUM_SUCCESSORS", "SuccessorSet", "TransitionDensity",
    "TRANSITION_DENSITIES", "evaluation_pairs", "importance_successor_set",
    "weight_effective_size", "box_simulator_successor_set", "simulator_successor_set",
    "successor_set",
]

SUCCESSOR_SETS = ("empirical", "simulator", "importance", "importance-unnormalised")
# successors per point when none is given: one simulated successor (the paper's model-based
# variant); 16 importance-sampled ones (RESULTS.md, "importance successors")
DEFAULT_NUM_SUCCESSORS = {"simulator": 1, "importance": 16, "importance-unnormalised": 16}


class SuccessorSet(NamedTuple):
    """Evaluation points at demonstrated states and their successors:
    ``R_m = Q(s_m, a_m) - gamma mean_k weights_mk continues_mk max_a' Q(s'_mk, a')``.

    Attributes
    ----------
    state_index : ``[M]`` each point's state, an index into the demonstrations' observations
        (so Q at the points comes from the Q-values the likelihood computes anyway).
    actions : ``[M]`` their actions (``[M, k]`` for Box actions).
    next_observations : ``[M, K, d]`` K successors of each.
    continues : ``[M, K]`` False where the successor ended the episode (terminated).
    weights : ``[M, K]`` importance weights of the successors (None: all 1, the successors
        were drawn from the dynamics themselves): ``p / q`` for ``importance-unnormalised``,
        ``(p / q) / mean_k (p / q)`` for the self-normalised ``importance``.
    kind : where the successors came from (one of :data:`SUCCESSOR_SETS` but ``empirical``).
    """

    state_index: np.ndarray
    actions: np.ndarray
    next_observations: np.ndarray
    continues: np.ndarray
    weights: np.ndarray | None = None
    kind: str = "simulator"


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
                             num_successors: int = 16, seed: int = 0,
                             self_normalised: bool = True) -> SuccessorSet:
    """The importance-sampled set: ``K = num_successors`` proposals per evaluation point with
    their weights ``p / q``, divided by their mean over the K where ``self_normalised``
    (``num_actions`` None for Box actions)."""
    if env_id not in TRANSITION_DENSITIES:
        raise InputError(f"successors importance needs the environment's transition density; "
                         f"valuewalk has it for {', '.join(TRANSITION_DENSITIES)}, not {env_id}",
                         field="successors")
    if num_successors < 1:
        raise InputError(f"successors per pair must be at least 1, got {num_successors}")
    density = TRANSITION_DENSITIES[env_id]()
    state_index, actions = evaluation_pairs(data, num_actions)
    states = data.observations[state_index]
    proposed, log_q = density.propose(states, actions, num_successors,
                                      np.random.default_rng(seed))
    log_weights = density.log_density(states, actions, proposed) - log_q
    if self_normalised:  # w / mean_k w, computed stably in logs
        log_weights = log_weights - (np.logaddexp.reduce(log_weights, axis=1, keepdims=True)
                                     - np.log(num_successors))
    return SuccessorSet(state_index, actions, proposed, ~density.terminates(proposed),
                        np.exp(log_weights),
                        "importance" if self_normalised else "importance-unnormalised")


def weight_effective_size(weights: np.ndarray) -> np.ndarray:
    """``[M]``: Kish's effective sample size ``(sum w)^2 / sum w^2`` of each point's weights."""
    return weights.sum(axis=1) ** 2 / np.maximum((weights**2).sum(axis=1), 1e-300)


def box_simulator_successor_set(env_id: str, data: Transitions, num_successors: int = 16,
                                seed: int = 0):
    """The simulator set for Box actions: each demonstrated pair stepped ``K`` times from its
    state with its action."""
    from valuewalk.continuous.simulators import simulate_steps

    following, terminated = simulate_steps(env_id, data.observations, data.actions,
                                           num_successors, seed)
    size = len(data)
    return SuccessorSet(np.arange(size), data.actions, following, ~terminated, None, "simulator")


def simulator_successor_set(env_id: str, data: Transitions, num_actions: int,
                            num_successors: int = 1, seed: int = 0) -> SuccessorSet:
    """Every demonstrated state with every action, successors from the simulator (the paper's
    model-based variant, Section 3.2); see :mod:`valuewalk.continuous.simulators`."""
    from valuewalk.continuous.simulators import simulator_successors

    next_observations, terminated = simulator_successors(
        env_id, data.observations, num_actions, num_successors, seed)
    size, dimension = data.observations.shape
    return SuccessorSet(
        np.repeat(np.arange(size), num_actions),
        np.tile(np.arange(num_actions), size),
        next_observations.reshape(size * num_actions, num_successors, dimension),
        ~terminated.reshape(size * num_actions, num_successors))


def successor_set(kind: str, env_id: str, data: Transitions, num_actions: int | None,
                  num_successors: int | None = None, seed: int = 0) -> SuccessorSet | None:
    """The set named ``kind`` (None for ``empirical``) with ``num_successors`` per point
    (None: :data:`DEFAULT_NUM_SUCCESSORS`)."""
    if kind not in SUCCESSOR_SETS:
        raise InputError(f"successors must be one of {', '.join(SUCCESSOR_SETS)}, got {kind!r}")
    if kind == "empirical":
        return None
    num_successors = num_successors or DEFAULT_NUM_SUCCESSORS[kind]
    if kind.startswith("importance"):
        return importance_successor_set(env_id, data, num_actions, num_successors, seed,
                                        self_normalised=kind == "importance")
    if num_actions is None:
        return box_simulator_successor_set(env_id, data, num_successors, seed)
    return simulator_successor_set(env_id, data, num_actions, num_successors, seed)

"""Finite MDPs and the forward Bellman maps (reward -> optimal Q-values).

Conventions
-----------
- ``transitions [S, A, S]``: ``transitions[s, a, s']`` = P(s' | s, a), rows sum to one.
- ``discount``: gamma in (0, 1).
- ``terminal [S]`` bool: in a terminal state the reward is received and the episode ends,
  so ``Q(s, a) = R(s)`` (or ``R(s, a)``) with no continuation.
- A reward is either state-only ``reward [S]`` or state-action ``reward [S, A]``.

The forward maps here are plain NumPy (policy iteration, exact to round-off); they are used to
make demonstrations and as references in tests. The inverse maps that the sampler differentiates
live in :mod:`valuewalk.tabular.bellman`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from valuewalk.core.errors import InputError

ROW_SUM_TOLERANCE = 1e-6


@dataclass(frozen=True)
class TabularMDP:
    """A finite MDP, validated on construction.

    Attributes
    ----------
    transitions : float array [S, A, S]
        ``transitions[s, a, s']`` = P(s' | s, a).
    discount : float
        Discount factor gamma, strictly between 0 and 1.
    terminal : bool array [S]
        Terminal-state mask (all False when the MDP has no terminal states).
    """

    transitions: np.ndarray
    discount: float
    terminal: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        transitions = np.asarray(self.transitions)
        if transitions.ndim != 3 or transitions.shape[0] != transitions.shape[2]:
            raise InputError(
                f"transitions must have shape (S, A, S), got {transitions.shape}"
            )
        if transitions.shape[0] == 0 or transitions.shape[1] == 0:
            raise InputError(f"transitions must be non-empty, got shape {transitions.shape}")
        if not np.issubdtype(transitions.dtype, np.number) or np.issubdtype(
            transitions.dtype, np.complexfloating
        ):
            raise InputError(f"transitions must be real numbers, got dtype {transitions.dtype}")
        transitions = transitions.astype(np.float64)
        if not np.all(np.isfinite(transitions)):
            raise InputError("transitions contain NaN or infinite values")
        if np.any(transitions < 0):
            s, a, t = np.argwhere(transitions < 0)[0]
            raise InputError(f"transitions has a negative probability at [{s}, {a}, {t}]")
        row_sums = transitions.sum(axis=2)
        bad = np.abs(row_sums - 1.0) > ROW_SUM_TOLERANCE
        if np.any(bad):
            s, a = np.argwhere(bad)[0]
            raise InputError(
                f"transitions[{s}, {a}, :] sums to {row_sums[s, a]:.9g}, not 1 "
                f"(tolerance {ROW_SUM_TOLERANCE:g})"
            )
        discount = _checked_discount(self.discount)
        terminal = _checked_terminal(self.terminal, transitions.shape[0])
        object.__setattr__(self, "transitions", transitions)
        object.__setattr__(self, "discount", discount)
        object.__setattr__(self, "terminal", terminal)

    @property
    def num_states(self) -> int:
        return self.transitions.shape[0]

    @property
    def num_actions(self) -> int:
        return self.transitions.shape[1]

    @property
    def continuation(self) -> np.ndarray:
        """``[S]`` float: ``discount * (1 - terminal)``, the weight of the next state's value."""
        return self.discount * (~self.terminal).astype(np.float64)


def _checked_discount(value) -> float:
    discount_array = np.asarray(value)
    if discount_array.shape != () or not np.issubdtype(discount_array.dtype, np.number):
        raise InputError(f"gamma must be a scalar number, got {value!r}")
    discount = float(discount_array)
    if not np.isfinite(discount) or not 0.0 < discount < 1.0:
        raise InputError(f"gamma must lie strictly between 0 and 1, got {discount:g}")
    return discount


def _checked_terminal(value, num_states: int) -> np.ndarray:
    if value is None:
        return np.zeros(num_states, dtype=bool)
    terminal = np.asarray(value)
    if terminal.shape != (num_states,):
        raise InputError(f"terminal must have shape ({num_states},), got {terminal.shape}")
    if terminal.dtype != bool:
        if not np.issubdtype(terminal.dtype, np.number) or not np.all(np.isin(terminal, (0, 1))):
            raise InputError("terminal must be a boolean mask (or 0/1 integers)")
        terminal = terminal.astype(bool)
    return terminal


@dataclass(frozen=True)
class MDPStructure:
    """What is known of an MDP whose transition probabilities are not: sizes, discount,
    terminal states and optionally a support.

    Attributes
    ----------
    num_states, num_actions : sizes.
    discount : gamma in (0, 1).
    terminal : bool [S].
    support : bool [S, A, S] or None; where given, ``support[s, a, s']`` says that s' may follow
        (s, a) (the non-zeros of a known MDP's transitions).
    """

    num_states: int
    num_actions: int
    discount: float
    terminal: np.ndarray = field(default=None)  # type: ignore[assignment]
    support: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in ("num_states", "num_actions"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise InputError(f"{name} must be a positive integer, got {value}")
            object.__setattr__(self, name, int(value))
        object.__setattr__(self, "discount", _checked_discount(self.discount))
        object.__setattr__(self, "terminal", _checked_terminal(self.terminal, self.num_states))
        if self.support is not None:
            support = np.asarray(self.support, dtype=bool)
            shape = (self.num_states, self.num_actions, self.num_states)
            if support.shape != shape:
                raise InputError(f"support must have shape {shape}, got {support.shape}")
            if not support.any(axis=2).all():
                s, a = np.argwhere(~support.any(axis=2))[0]
                raise InputError(f"support of ({s}, {a}) is empty")
            object.__setattr__(self, "support", support)

    @classmethod
    def from_mdp(cls, mdp: TabularMDP) -> MDPStructure:
        """The structure of ``mdp``, with its transitions' non-zeros as the support."""
        return cls(mdp.num_states, mdp.num_actions, mdp.discount, mdp.terminal,
                   mdp.transitions > 0)

    @property
    def continuation(self) -> np.ndarray:
        return self.discount * (~self.terminal).astype(np.float64)


def sparse_successors(transitions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pad each row of ``transitions`` to its K largest entries (K = most non-zeros in a row).

    Returns
    -------
    indices : int array [S, A, K]
        Successor states; padding entries point at state 0 with probability 0.
    probabilities : float array [S, A, K]
        ``probabilities[s, a, k]`` = P(indices[s, a, k] | s, a).

    ``sum_k probabilities[s, a, k] * V[indices[s, a, k]]`` equals ``transitions[s, a] @ V``
    exactly; for a gridworld K is 5 instead of S.
    """
    nonzero = transitions > 0
    width = max(int(nonzero.sum(axis=2).max()), 1)
    order = np.argsort(~nonzero, axis=2, kind="stable")[..., :width]
    probabilities = np.take_along_axis(transitions, order, axis=2)
    indices = np.where(probabilities > 0, order, 0)
    return indices.astype(np.int32), probabilities


def state_action_reward(mdp: TabularMDP, reward: np.ndarray) -> np.ndarray:
    """Broadcast a state reward ``[S]`` to ``[S, A]``; a state-action reward passes through."""
    reward = np.asarray(reward, dtype=np.float64)
    if reward.shape == (mdp.num_states,):
        return np.repeat(reward[:, None], mdp.num_actions, axis=1)
    if reward.shape == (mdp.num_states, mdp.num_actions):
        return reward
    raise InputError(
        f"reward must have shape ({mdp.num_states},) or "
        f"({mdp.num_states}, {mdp.num_actions}), got {reward.shape}"
    )


def policy_q_values(mdp: TabularMDP, reward: np.ndarray, policy: np.ndarray) -> np.ndarray:
    """Q-values ``[S, A]`` of the deterministic ``policy [S]`` (one linear solve).

    Solves ``Q(s,a) = R(s,a) + c(s) sum_s' P(s'|s,a) Q(s', policy(s'))`` with
    ``c = discount * (1 - terminal)``.
    """
    reward_sa = state_action_reward(mdp, reward)
    states = np.arange(mdp.num_states)
    continuation = mdp.continuation
    policy_transitions = mdp.transitions[states, policy]  # [S, S]
    policy_reward = reward_sa[states, policy]
    values = np.linalg.solve(
        np.eye(mdp.num_states) - continuation[:, None] * policy_transitions, policy_reward
    )
    return reward_sa + continuation[:, None] * (mdp.transitions @ values)


def optimal_q_values(
    mdp: TabularMDP,
    reward: np.ndarray,
    initial_policy: np.ndarray | None = None,
    max_iterations: int = 10_000,
) -> tuple[np.ndarray, np.ndarray]:
    """Optimal Q-values by policy iteration.

    Parameters
    ----------
    reward : [S] or [S, A]
    initial_policy : optional int [S], a warm start.

    Returns
    -------
    q_values : [S, A], the fixed point of the Bellman optimality equation.
    policy : int [S], a greedy policy of ``q_values``.
    """
    policy = (
        np.zeros(mdp.num_states, dtype=np.int64)
        if initial_policy is None
        else np.asarray(initial_policy, dtype=np.int64)
    )
    for _ in range(max_iterations):
        q_values = policy_q_values(mdp, reward, policy)
        current = q_values[np.arange(mdp.num_states), policy]
        best = q_values.max(axis=1)
        # Only switch where the improvement is beyond round-off, so ties cannot cycle.
        improve = best > current + 1e-10 * (1.0 + np.abs(best))
        if not improve.any():
            return q_values, policy
        policy = np.where(improve, q_values.argmax(axis=1), policy)
    raise RuntimeError("policy iteration did not converge")  # pragma: no cover


def boltzmann_policy(q_values: np.ndarray, rationality: float) -> np.ndarray:
    """``[S, A]`` action probabilities ``softmax(rationality * Q(s, .))``."""
    logits = rationality * (q_values - q_values.max(axis=1, keepdims=True))
    weights = np.exp(logits)
    return weights / weights.sum(axis=1, keepdims=True)

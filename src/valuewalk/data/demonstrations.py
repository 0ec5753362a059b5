"""Tabular demonstrations: (state, action) pairs, optionally with next states, validated on
construction, and their files.

File format (``.npz``, pinned: other tools depend on these names)
-----------------------------------------------------------------
``states`` int (N,), ``actions`` int (N,), optional ``episode`` int (N,), optional
``next_states`` int (N,) (``-1`` where not recorded). Other keys are ignored.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field

import numpy as np

from valuewalk.core.errors import InputError, ValueWalkWarning
from valuewalk.core.npz import read_npz, require_keys, write_npz

__all__ = ["Demonstrations", "load_demonstrations", "save_demonstrations"]


def _as_index_array(values, name: str) -> np.ndarray:
    array = np.asarray(values)
    if array.ndim != 1:
        raise InputError(f"{name} must be one-dimensional, got shape {array.shape}")
    if array.dtype == bool or not np.issubdtype(array.dtype, np.number):
        raise InputError(f"{name} must hold integers, got dtype {array.dtype}")
    if not np.issubdtype(array.dtype, np.integer):
        if not np.all(np.isfinite(array)):
            raise InputError(f"{name} contains NaN or infinite values")
        if not np.all(array == np.round(array)):
            raise InputError(f"{name} must hold integers, found non-integer values")
    return array.astype(np.int64)


@dataclass(frozen=True)
class Demonstrations:
    """Expert (state, action) pairs.

    Attributes
    ----------
    states : int array [N]
    actions : int array [N]
    episode : int array [N], optional episode index of each pair.
    next_states : int array [N], optional state reached after each pair; ``-1`` marks a pair
        whose next state was not recorded (fine with known dynamics; the unknown-dynamics modes
        refuse it, see :meth:`transition_counts`).
    """

    states: np.ndarray
    actions: np.ndarray
    episode: np.ndarray | None = field(default=None)
    next_states: np.ndarray | None = field(default=None)

    def __post_init__(self) -> None:
        states = _as_index_array(self.states, "states")
        actions = _as_index_array(self.actions, "actions")
        if states.shape != actions.shape:
            raise InputError(
                f"states and actions differ in length: {states.shape[0]} vs {actions.shape[0]}"
            )
        if states.shape[0] == 0:
            raise InputError("demonstrations are empty")
        episode = None
        if self.episode is not None:
            episode = _as_index_array(self.episode, "episode")
            if episode.shape != states.shape:
                raise InputError(
                    f"episode has length {episode.shape[0]}, states has {states.shape[0]}"
                )
        next_states = None
        if self.next_states is not None:
            next_states = _as_index_array(self.next_states, "next_states")
            if next_states.shape != states.shape:
                raise InputError(
                    f"next_states has length {next_states.shape[0]}, states has {states.shape[0]}"
                )
        object.__setattr__(self, "states", states)
        object.__setattr__(self, "actions", actions)
        object.__setattr__(self, "episode", episode)
        object.__setattr__(self, "next_states", next_states)

    def __len__(self) -> int:
        return int(self.states.shape[0])

    def check_against(self, num_states: int, num_actions: int) -> None:
        """Raise :class:`InputError` when an index is out of range for the MDP."""
        checks = [("state", self.states, num_states), ("action", self.actions, num_actions)]
        if self.next_states is not None:  # -1: not recorded
            recorded = self.next_states[self.next_states != -1]
            checks.append(("next state", recorded, num_states))
        for name, values, bound in checks:
            bad = (values < 0) | (values >= bound)
            if np.any(bad):
                raise InputError(
                    f"{name} index {values[bad][0]} out of range [0, {bound}) "
                    f"(MDP has {num_states} states and {num_actions} actions)"
                )

    def counts(self, num_states: int, num_actions: int, terminal: np.ndarray) -> np.ndarray:
        """``[S, A]`` number of demonstrated pairs; pairs in terminal states are dropped (with a
        warning).

        The Boltzmann likelihood depends on the data only through these counts.
        """
        self.check_against(num_states, num_actions)
        in_terminal = terminal[self.states]
        if np.any(in_terminal):
            warnings.warn(
                f"ignoring {int(in_terminal.sum())} demonstration pair(s) in terminal states",
                ValueWalkWarning, stacklevel=2,
            )
        counts = np.zeros((num_states, num_actions))
        np.add.at(counts, (self.states[~in_terminal], self.actions[~in_terminal]), 1.0)
        return counts

    def transition_counts(self, num_states: int, num_actions: int,
                          terminal: np.ndarray) -> np.ndarray:
        """``[S, A, S]`` number of observed transitions ``(s, a, s')``.

        Pairs in terminal states (whose "next state" carries no dynamics) are left out. Raises
        :class:`InputError` when the demonstrations carry no next states, or when a pair outside
        a terminal state lacks its next state (``-1``).
        """
        if self.next_states is None:
            raise InputError("the demonstrations carry no next_states: unknown dynamics are "
                             "estimated from observed (state, action, next state) triples")
        self.check_against(num_states, num_actions)
        keep = ~terminal[self.states]
        missing = keep & (self.next_states == -1)
        if missing.any():
            index = int(np.flatnonzero(missing)[0])
            raise InputError(
                f"pair {index} (state {self.states[index]}, action {self.actions[index]}) has no "
                f"next state (-1), and {int(missing.sum())} pair(s) in all: unknown dynamics need "
                "the next state of every pair outside terminal states")
        counts = np.zeros((num_states, num_actions, num_states))
        np.add.at(counts, (self.states[keep], self.actions[keep], self.next_states[keep]), 1.0)
        return counts


def load_demonstrations(path: str | os.PathLike, mdp=None) -> Demonstrations:
    """Read and validate a demonstrations file; with ``mdp`` (anything with ``num_states`` and
    ``num_actions``, e.g. a :class:`~valuewalk.tabular.mdp.TabularMDP`), check indices against
    it."""
    data = read_npz(path, "demonstrations")
    require_keys(data, ("states", "actions"), "demonstrations", path)
    try:
        demos = Demonstrations(data["states"], data["actions"], data.get("episode"),
                               data.get("next_states"))
        if mdp is not None:
            demos.check_against(mdp.num_states, mdp.num_actions)
    except InputError as error:
        raise InputError(f"demonstrations file {path}: {error}") from None
    return demos


def save_demonstrations(path: str | os.PathLike, demos: Demonstrations) -> None:
    """Write ``demos`` (the module docstring's format), atomically."""
    arrays = {"states": demos.states, "actions": demos.actions}
    if demos.episode is not None:
        arrays["episode"] = demos.episode
    if demos.next_states is not None:
        arrays["next_states"] = demos.next_states
    write_npz(path, **arrays)

"""Continuous-state demonstrations: flat transitions, validated on load, and the paper's splits.

File format (``.npz``, pinned; Minari datasets are read too, see
:mod:`valuewalk.data.minari`)
------------------------------
``observations`` float (T, obs_dim), ``actions`` int (T,) for a Discrete action space or
float (T, action_dim) for a Box, ``next_observations`` float
(T, obs_dim), ``terminated`` bool (T,), ``truncated`` bool (T,), ``episode`` int (T,) (episodes
contiguous, numbered 0, 1, ...), ``returns`` float (n_episodes,).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from valuewalk.core.errors import InputError
from valuewalk.core.npz import read_npz, require_keys, write_npz

__all__ = [
    "KEYS", "NUM_TEST_TRAJECTORIES", "NUM_SPLITS", "Transitions", "load_transitions",
    "save_transitions", "paper_splits", "training_and_test",
]

KEYS = ("observations", "actions", "next_observations", "terminated", "truncated", "episode",
        "returns")
NUM_TEST_TRAJECTORIES = 100
NUM_SPLITS = 5


@dataclass(frozen=True)
class Transitions:
    """Expert transitions; see the module docstring for shapes. Validated on construction."""

    observations: np.ndarray
    actions: np.ndarray
    next_observations: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    episode: np.ndarray
    returns: np.ndarray
    rewards: np.ndarray | None = None  # [N] the environment's per-step rewards, where known

    def __post_init__(self) -> None:
        observations = _float_array(self.observations, "observations", 2)
        length, dimension = observations.shape
        if length == 0:
            raise InputError("observations are empty")
        next_observations = _float_array(self.next_observations, "next_observations", 2)
        if next_observations.shape != observations.shape:
            raise InputError(f"next_observations has shape {next_observations.shape}, "
                             f"observations {observations.shape}")
        actions = _actions_array(self.actions, length)
        episode = _int_array(self.episode, "episode", length)
        if episode[0] != 0 or np.any(np.diff(episode) < 0) or np.any(np.diff(episode) > 1):
            raise InputError("episode must number contiguous episodes 0, 1, 2, ... in order")
        flags = {name: _flag_array(getattr(self, name), name, length)
                 for name in ("terminated", "truncated")}
        if np.any(flags["terminated"] & flags["truncated"]):
            raise InputError("a transition is marked both terminated and truncated")
        returns = _float_array(self.returns, "returns", 1)
        if returns.shape[0] != episode[-1] + 1:
            raise InputError(f"returns has {returns.shape[0]} entries for {episode[-1] + 1} "
                             "episodes")
        rewards = None if self.rewards is None else _float_array(self.rewards, "rewards", 1)
        if rewards is not None and rewards.shape[0] != length:
            raise InputError(f"rewards has {rewards.shape[0]} entries for {length} transitions")
        for name, value in (("observations", observations), ("next_observations",
                                                             next_observations),
                            ("actions", actions), ("episode", episode),
                            ("returns", returns), ("rewards", rewards), *flags.items()):
            object.__setattr__(self, name, value)
        del dimension

    @property
    def num_episodes(self) -> int:
        return int(self.episode[-1]) + 1

    @property
    def action_dim(self) -> int | None:
        """The dimension of Box actions; None for Discrete actions."""
        return None if self.actions.ndim == 1 else int(self.actions.shape[1])

    @property
    def observation_dim(self) -> int:
        return int(self.observations.shape[1])

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    def select_episodes(self, episodes: np.ndarray) -> Transitions:
        """The transitions of ``episodes`` (in the given order), renumbered 0, 1, ..."""
        episodes = np.asarray(episodes, dtype=np.int64)
        parts = [np.flatnonzero(self.episode == e) for e in episodes]
        index = np.concatenate(parts)
        renumbered = np.concatenate([np.full(len(p), i) for i, p in enumerate(parts)])
        return Transitions(self.observations[index], self.actions[index],
                           self.next_observations[index], self.terminated[index],
                           self.truncated[index], renumbered, self.returns[episodes],
                           None if self.rewards is None else self.rewards[index])

    def check_actions(self, num_actions: int) -> None:
        """Discrete actions in ``[0, num_actions)``."""
        if self.action_dim is not None:
            raise InputError(f"these demonstrations have {self.action_dim}-dimensional "
                             "continuous actions; the environment's are Discrete")
        if self.actions.max() >= num_actions:
            raise InputError(f"action {self.actions.max()} out of range for an environment with "
                             f"{num_actions} actions")

    def check_action_box(self, low: np.ndarray, high: np.ndarray) -> None:
        """Box actions of the box's dimension, inside ``[low, high]``."""
        if self.action_dim is None:
            raise InputError("these demonstrations have Discrete actions; the environment's "
                             "are continuous (Box)")
        if self.action_dim != len(low):
            raise InputError(f"actions are {self.action_dim}-dimensional, the environment's "
                             f"{len(low)}-dimensional")
        outside = np.any((self.actions < low - 1e-9) | (self.actions > high + 1e-9), axis=1)
        if np.any(outside):
            raise InputError(f"action {np.flatnonzero(outside)[0]} lies outside the action box "
                             f"[{low.tolist()}, {high.tolist()}]")


def _float_array(values, name: str, ndim: int) -> np.ndarray:
    array = np.asarray(values)
    if array.ndim != ndim:
        raise InputError(f"{name} must be {ndim}-dimensional, got shape {array.shape}")
    if not np.issubdtype(array.dtype, np.number) or np.issubdtype(array.dtype, np.complexfloating):
        raise InputError(f"{name} must be real numbers, got dtype {array.dtype}")
    array = array.astype(np.float64)
    if not np.all(np.isfinite(array)):
        raise InputError(f"{name} contain NaN or infinite values")
    return array


def _int_array(values, name: str, length: int) -> np.ndarray:
    array = np.asarray(values)
    if array.shape != (length,):
        raise InputError(f"{name} must have shape ({length},), got {array.shape}")
    if array.dtype == bool or not np.issubdtype(array.dtype, np.number):
        raise InputError(f"{name} must hold integers, got dtype {array.dtype}")
    if not np.issubdtype(array.dtype, np.integer):
        if not np.all(np.isfinite(array)) or not np.all(array == np.round(array)):
            raise InputError(f"{name} must hold integers")
    return array.astype(np.int64)


def load_transitions(path: str | os.PathLike, env_id: str | None = None) -> Transitions:
    """Read and validate demonstrations: an ``.npz`` file (the module docstring), or a Minari
    dataset (a directory, or ``minari:DATASET_ID``; see
    :mod:`valuewalk.data.minari`), which must then have been recorded in ``env_id``
    when that is given."""
    from valuewalk.data.minari import is_minari_source, read_minari

    if is_minari_source(path):
        try:
            return Transitions(**read_minari(path, env_id))
        except InputError as error:
            message = str(error)
            if message.startswith(("Minari dataset", "cannot read")):
                raise
            raise InputError(f"Minari dataset {path}: {message}") from None
    data = read_npz(path, "demonstrations")
    require_keys(data, KEYS, "demonstrations", path)
    try:
        return Transitions(**{key: data[key] for key in KEYS})
    except InputError as error:
        raise InputError(f"demonstrations file {path}: {error}") from None


def save_transitions(path: str | os.PathLike, data: Transitions | dict) -> None:
    """Write ``data`` (the module docstring's format), atomically."""
    arrays = data if isinstance(data, dict) else {key: getattr(data, key) for key in KEYS}
    write_npz(path, **{key: arrays[key] for key in KEYS})


def paper_splits(data: Transitions, num_test: int = NUM_TEST_TRAJECTORIES,
                 num_splits: int = NUM_SPLITS) -> tuple[np.ndarray, list[np.ndarray]]:
    """``(test episodes, [training episodes of split k])``, as in the paper.

    The last ``num_test`` episodes are held out; the others are dealt into ``num_splits``
    contiguous training splits. A run with ``n`` trajectories on split ``k`` uses the first ``n``
    episodes of split ``k``.
    """
    if data.num_episodes <= num_test:
        raise InputError(f"{data.num_episodes} trajectories: need more than the {num_test} "
                         f"held out for testing (set held_out below {data.num_episodes}, or "
                         "generate more)", field="held_out")
    episodes = np.arange(data.num_episodes)
    test = episodes[-num_test:]
    return test, np.array_split(episodes[:-num_test], num_splits)


def training_and_test(data: Transitions, trajectories: int, split: int,
                      num_test: int = NUM_TEST_TRAJECTORIES) -> tuple[Transitions, Transitions]:
    test, splits = paper_splits(data, num_test)
    if not 0 <= split < len(splits):
        raise InputError(f"split must lie in [0, {len(splits)}), got {split}", field="split")
    if not 1 <= trajectories <= len(splits[split]):
        raise InputError(f"trajectories must lie in [1, {len(splits[split])}] for split "
                         f"{split}, got {trajectories}", field="trajectories")
    return data.select_episodes(splits[split][:trajectories]), data.select_episodes(test)


def _actions_array(actions, length: int) -> np.ndarray:
    """Box actions ``[N, action_dim]`` as floats, or Discrete ones ``[N]`` as non-negative
    ints."""
    if np.ndim(actions) == 2:  # a Box action space
        actions = _float_array(actions, "actions", 2)
        if actions.shape[0] != length or actions.shape[1] == 0:
            raise InputError(f"actions has shape {actions.shape} for {length} observations")
        return actions
    actions = _int_array(actions, "actions", length)
    if np.any(actions < 0):
        raise InputError(f"actions must be non-negative, found {actions.min()}")
    return actions


def _flag_array(flag, name: str, length: int) -> np.ndarray:
    """A ``[N]`` bool array from bools or 0/1 numbers."""
    flag = np.asarray(flag)
    if flag.shape != (length,):
        raise InputError(f"{name} must have shape ({length},), got {flag.shape}")
    if flag.dtype != bool:
        if not np.issubdtype(flag.dtype, np.number) or not np.all(np.isin(flag, (0, 1))):
            raise InputError(f"{name} must be boolean")
        flag = flag.astype(bool)
    return flag

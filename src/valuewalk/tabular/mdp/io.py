"""Reading and writing MDP files, with one-line errors (demonstration files:
:mod:`valuewalk.data.demonstrations`).

File formats (pinned: other tools depend on these names)
--------------------------------------------------------
MDP ``.npz``: ``transitions`` float (S, A, S), ``gamma`` scalar, optional ``terminal`` bool (S,);
or, for a large sparse MDP, ``successor_indices`` int (S, A, K) and ``successor_probabilities``
float (S, A, K) instead of ``transitions`` (see :class:`~valuewalk.tabular.mdp.TabularMDP`).
Optional ``true_reward`` float (S,) or (S, A): the reward a simulated expert acted on.
When the dynamics are unknown (``--transitions empirical|bayesian``) the file needs only ``gamma``,
``num_states`` and ``num_actions`` (int scalars), optional ``terminal``, and optionally
``transitions``, whose non-zeros then serve as the support of the unknown dynamics.
Other keys are ignored. Posterior files are ArviZ netCDF, see :mod:`valuewalk.core.results`.
"""

from __future__ import annotations

import os

import numpy as np

from valuewalk.core.errors import InputError
from valuewalk.core.npz import read_npz, require_keys, write_npz
from valuewalk.tabular.mdp import MDPStructure, TabularMDP

__all__ = [
    "SUCCESSOR_KEYS", "DENSE_FILE_MAX_STATES", "load_mdp", "load_mdp_structure", "save_mdp",
]

SUCCESSOR_KEYS = ("successor_indices", "successor_probabilities")
DENSE_FILE_MAX_STATES = 1024


def load_mdp(path: str | os.PathLike) -> TabularMDP:
    """Read and validate an MDP file."""
    data = read_npz(path, "MDP")
    sparse = "transitions" not in data and SUCCESSOR_KEYS[0] in data
    require_keys(data, (*SUCCESSOR_KEYS, "gamma") if sparse else ("transitions", "gamma"), "MDP",
             path)
    for key in SUCCESSOR_KEYS if sparse else ("transitions",):
        if data[key].dtype == object:
            raise InputError(f"MDP file {path}: {key} must be a numeric array")
    try:
        if sparse:
            return TabularMDP.from_successors(*(data[key] for key in SUCCESSOR_KEYS),
                                              data["gamma"], data.get("terminal"))
        return TabularMDP(data["transitions"], data["gamma"], data.get("terminal"))
    except InputError as error:
        raise InputError(f"MDP file {path}: {error}") from None


def load_mdp_structure(path: str | os.PathLike) -> MDPStructure:
    """Read an MDP file for unknown dynamics: sizes, ``gamma``, terminal states and, when the file
    has ``transitions``, their non-zeros as the support."""
    data = read_npz(path, "MDP")
    require_keys(data, ("gamma",), "MDP", path)
    try:
        if "transitions" in data:
            if data["transitions"].dtype == object:
                raise InputError("transitions must be a numeric array")
            mdp = TabularMDP(data["transitions"], data["gamma"], data.get("terminal"))
            for key, size in (("num_states", mdp.num_states), ("num_actions", mdp.num_actions)):
                if key in data and _scalar_int(data[key], key) != size:
                    raise InputError(f"{key} is {int(data[key])} but transitions has {size}")
            return MDPStructure.from_mdp(mdp)
        missing = [key for key in ("num_states", "num_actions") if key not in data]
        if missing:
            raise InputError(f"lacks key(s) {', '.join(missing)} (or transitions)")
        return MDPStructure(_scalar_int(data["num_states"], "num_states"),
                            _scalar_int(data["num_actions"], "num_actions"),
                            data["gamma"], data.get("terminal"))
    except InputError as error:
        raise InputError(f"MDP file {path}: {error}") from None


def _scalar_int(value, name: str) -> int:
    array = np.asarray(value)
    if (array.shape != () or not np.issubdtype(array.dtype, np.number)
            or not np.isfinite(array) or array != np.round(array)):
        raise InputError(f"{name} must be an integer scalar, got {value!r}")
    return int(array)


def save_mdp(path: str | os.PathLike, mdp: TabularMDP,
             true_reward: np.ndarray | None = None) -> None:
    """Write ``mdp``: dense ``transitions`` up to ``DENSE_FILE_MAX_STATES`` states, successor
    lists above; ``true_reward`` ([S] or [S, A], where known: a simulated expert's) as the key
    ``true_reward``, which ``valuewalk apprentice`` scores apprentices against."""
    extra = {} if true_reward is None else {"true_reward": np.asarray(true_reward)}
    if mdp.num_states <= DENSE_FILE_MAX_STATES:
        write_npz(path, transitions=mdp.transitions, gamma=mdp.discount, terminal=mdp.terminal,
                  **extra)
    else:
        write_npz(path, **dict(zip(SUCCESSOR_KEYS, mdp.successors)), gamma=mdp.discount,
                  terminal=mdp.terminal, **extra)

"""Reading and writing MDP and demonstration files, with one-line errors.

File formats (pinned: other tools depend on these names)
--------------------------------------------------------
MDP ``.npz``: ``transitions`` float (S, A, S), ``gamma`` scalar, optional ``terminal`` bool (S,).
Demonstrations ``.npz``: ``states`` int (N,), ``actions`` int (N,), optional ``episode`` int (N,).
Other keys are ignored. Posterior files are ArviZ netCDF, see :mod:`valuewalk.core.results`.
"""

from __future__ import annotations

import os
import zipfile

import numpy as np

from valuewalk.core.errors import InputError
from valuewalk.tabular.demos import Demonstrations
from valuewalk.tabular.mdp import TabularMDP


def _read_npz(path: str | os.PathLike, kind: str) -> dict[str, np.ndarray]:
    if not os.path.exists(path):
        raise InputError(f"{kind} file {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            if not hasattr(data, "files"):
                raise InputError(f"{kind} file {path} is not an .npz archive")
            return {key: np.asarray(data[key]) for key in data.files}
    except InputError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise InputError(f"cannot read {kind} file {path}: {reason}") from None


def _require(data: dict, keys: tuple[str, ...], kind: str, path) -> None:
    missing = [key for key in keys if key not in data]
    if missing:
        raise InputError(f"{kind} file {path} lacks key(s) {', '.join(missing)}")


def load_mdp(path: str | os.PathLike) -> TabularMDP:
    """Read and validate an MDP file."""
    data = _read_npz(path, "MDP")
    _require(data, ("transitions", "gamma"), "MDP", path)
    if data["transitions"].dtype == object:
        raise InputError(f"MDP file {path}: transitions must be a numeric array")
    try:
        return TabularMDP(data["transitions"], data["gamma"], data.get("terminal"))
    except InputError as error:
        raise InputError(f"MDP file {path}: {error}") from None


def save_mdp(path: str | os.PathLike, mdp: TabularMDP) -> None:
    np.savez(path, transitions=mdp.transitions, gamma=mdp.discount, terminal=mdp.terminal)


def load_demonstrations(path: str | os.PathLike, mdp: TabularMDP | None = None) -> Demonstrations:
    """Read and validate a demonstrations file; with ``mdp``, check indices against it."""
    data = _read_npz(path, "demonstrations")
    _require(data, ("states", "actions"), "demonstrations", path)
    try:
        demos = Demonstrations(data["states"], data["actions"], data.get("episode"))
        if mdp is not None:
            demos.check_against(mdp.num_states, mdp.num_actions)
    except InputError as error:
        raise InputError(f"demonstrations file {path}: {error}") from None
    return demos


def save_demonstrations(path: str | os.PathLike, demos: Demonstrations) -> None:
    arrays = {"states": demos.states, "actions": demos.actions}
    if demos.episode is not None:
        arrays["episode"] = demos.episode
    np.savez(path, **arrays)

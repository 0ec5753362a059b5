"""Checkpoint files: atomic ``.npz`` writes, and a fingerprint so a run resumes only its own file."""

from __future__ import annotations

import hashlib
import os

import numpy as np

from valuewalk.errors import InputError


def digest(*parts) -> str:
    """Hash of ``parts``: arrays by their bytes, shape and dtype, anything else by ``repr``."""
    hasher = hashlib.sha256()
    for part in parts:
        if isinstance(part, np.ndarray):
            hasher.update(repr((part.shape, part.dtype.str)).encode())
            hasher.update(np.ascontiguousarray(part).tobytes())
        else:
            hasher.update(repr(part).encode())
    return hasher.hexdigest()


def fingerprint(mdp, demos, *settings) -> str:
    """Hash of a tabular MDP, its demonstrations and ``settings``."""
    return digest(mdp.transitions, mdp.terminal, demos.states, demos.actions, mdp.discount,
                  *settings)


def save_checkpoint(path: str | os.PathLike, fingerprint: str, **arrays) -> None:
    """Write ``arrays`` and the fingerprint; a partial file never carries the final name."""
    temporary = str(path) + ".partial"
    with open(temporary, "wb") as handle:
        np.savez(handle, fingerprint=np.array(fingerprint), **arrays)
    os.replace(temporary, path)


def load_checkpoint(path: str | os.PathLike | None, fingerprint: str) -> dict | None:
    """The arrays of the checkpoint at ``path``, or None when there is none.

    Raises :class:`InputError` when the file was written by a run with another fingerprint.
    """
    if path is None or not os.path.exists(path):
        return None
    try:
        with np.load(path) as data:
            arrays = {key: data[key] for key in data.files}
    except (OSError, ValueError, EOFError) as error:
        raise InputError(f"cannot read checkpoint {path}: {type(error).__name__}") from None
    if str(arrays.get("fingerprint")) != fingerprint:
        raise InputError(
            f"checkpoint {path} was written by a run with other settings; remove it to start over"
        )
    return arrays

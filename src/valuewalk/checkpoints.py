"""Checkpoint files: atomic ``.npz`` writes, and a fingerprint so a run resumes only its own file."""

from __future__ import annotations

import hashlib
import os

import numpy as np

from valuewalk.errors import InputError


def fingerprint(mdp, demos, *settings) -> str:
    """Hash of the MDP, the demonstrations and ``settings`` (their ``repr``)."""
    digest = hashlib.sha256()
    for array in (mdp.transitions, mdp.terminal, demos.states, demos.actions):
        digest.update(np.ascontiguousarray(array).tobytes())
    digest.update(repr((mdp.discount, settings)).encode())
    return digest.hexdigest()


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

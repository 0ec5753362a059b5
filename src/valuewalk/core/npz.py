"""``.npz`` archives: read with one-line errors, written atomically. The data files of both
kinds of problem (:mod:`valuewalk.tabular.mdp.io`, :mod:`valuewalk.data`) go through these."""

from __future__ import annotations

import os
import zipfile

import numpy as np

from valuewalk.core.atomic import replacing
from valuewalk.core.errors import InputError

__all__ = ["read_npz", "require_keys", "write_npz"]


def read_npz(path: str | os.PathLike, kind: str) -> dict[str, np.ndarray]:
    """Every array of the archive at ``path`` (no pickles), or a one-line error naming the
    ``kind`` of file ("MDP", "demonstrations", ...) and the problem."""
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


def require_keys(data: dict, keys: tuple[str, ...], kind: str, path) -> None:
    """A one-line error naming the missing ``keys`` of a ``kind`` file."""
    missing = [key for key in keys if key not in data]
    if missing:
        raise InputError(f"{kind} file {path} lacks key(s) {', '.join(missing)}")


def write_npz(path: str | os.PathLike, **arrays) -> str:
    """``arrays`` as an uncompressed ``.npz`` archive, atomically (see
    :func:`valuewalk.core.atomic.replacing`); returns the name written: ``path``, with ``.npz``
    appended when it lacks it (as :func:`numpy.savez` does)."""
    path = os.fspath(path)
    if not path.endswith(".npz"):
        path += ".npz"
    with replacing(path) as temporary, open(temporary, "wb") as handle:
        np.savez(handle, **arrays)
    return path

"""Checkpoint files: atomic ``.npz`` writes, a key so a run resumes only its own file, and a lock
so two runs never write the same file; a waiting lock for files that several runs update in
turn (generated sections, benchmark records)."""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import os
import warnings
import zipfile

import numpy as np

from valuewalk.core.atomic import replacing
from valuewalk.core.errors import InputError, ValueWalkWarning

__all__ = ["digest", "save_checkpoint", "load_checkpoint", "held_lock", "waiting_lock"]


def _differs(value, default) -> bool:
    if default is dataclasses.MISSING:
        return True
    try:
        return bool(value != default)
    except (TypeError, ValueError):  # e.g. an array against a scalar
        return True


def digest(*parts) -> str:
    """Hash of ``parts``: arrays by their bytes, shape and dtype, anything else by ``repr``
    (tuples, lists and dicts element by element, so arrays inside them count by value). A
    dataclass counts by its name and the fields that differ from their defaults, so that a new
    option, at its default, keeps the keys of checkpoints written before it."""
    hasher = hashlib.sha256()

    def update(part):
        if dataclasses.is_dataclass(part) and not isinstance(part, type):
            hasher.update(f"{type(part).__name__}(".encode())
            update({field.name: getattr(part, field.name) for field in dataclasses.fields(part)
                    if _differs(getattr(part, field.name), field.default)})
        elif isinstance(part, np.ndarray) or type(part).__module__.startswith("jax"):
            array = np.asarray(part)
            hasher.update(repr((array.shape, array.dtype.str)).encode())
            hasher.update(np.ascontiguousarray(array).tobytes())
        elif isinstance(part, (tuple, list)):
            hasher.update(f"{type(part).__name__}[{len(part)}]".encode())
            for item in part:
                update(item)
        elif isinstance(part, dict):
            hasher.update(f"dict[{len(part)}]".encode())
            for name in sorted(part, key=repr):
                update(name)
                update(part[name])
        else:
            hasher.update(repr(part).encode())

    for part in parts:
        update(part)
    return hasher.hexdigest()


def save_checkpoint(path: str | os.PathLike, key: str, **arrays) -> None:
    """Write ``arrays`` and the key, atomically: a partial file never carries the final name."""
    with replacing(path) as temporary, open(temporary, "wb") as handle:
        np.savez(handle, checkpoint_key=np.array(key), **arrays)


def _read_checkpoint(path, required: tuple[str, ...]) -> tuple[dict | None, str | None]:
    """``(arrays, None)`` of a readable checkpoint holding ``checkpoint_key`` and ``required``,
    else ``(None, why not)``."""
    try:
        with np.load(path, allow_pickle=False) as data:
            if not hasattr(data, "files"):
                return None, "not an .npz archive"
            arrays = {name: data[name] for name in data.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as error:
        return None, (str(error).splitlines() or [type(error).__name__])[0]
    missing = [name for name in ("checkpoint_key", *required) if name not in arrays]
    if missing:
        return None, f"lacks {', '.join(missing)}"
    return arrays, None


def load_checkpoint(path: str | os.PathLike | None, key: str,
                    required: tuple[str, ...] = ()) -> dict | None:
    """The arrays of the checkpoint at ``path``, or None when there is none.

    A file that cannot be read (truncated, as a full disk leaves it; not an ``.npz``; without
    the key or an array of ``required``) is set aside as ``PATH.corrupt`` with one
    :class:`ValueWalkWarning`, and None is returned: the run starts afresh. Raises
    :class:`InputError` when the file is a readable checkpoint of a run with another key (it
    may be another run's work, so it is never moved).
    """
    if path is None or not os.path.exists(path):
        return None
    arrays, problem = _read_checkpoint(path, required)
    if arrays is None:
        os.replace(path, f"{path}.corrupt")
        warnings.warn(f"checkpoint {path} cannot be read ({problem}); set aside as "
                      f"{path}.corrupt, starting afresh", ValueWalkWarning, stacklevel=2)
        return None
    if str(arrays["checkpoint_key"]) != key:
        raise InputError(
            f"checkpoint {path} was written by a run with other settings; remove it to start over"
        )
    return arrays


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextlib.contextmanager
def held_lock(path: str | os.PathLike):
    """Hold ``PATH.lock`` while the block runs; refuse if a live process holds it.

    A lock left by a process that no longer exists (killed) is taken over. The same process
    may hold a lock twice (nested calls); only the outer one removes it. A missing folder of
    ``path`` is created.
    """
    lock = f"{path}.lock"
    os.makedirs(os.path.dirname(os.path.abspath(lock)), exist_ok=True)
    for _ in range(2):
        try:
            descriptor = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            try:
                with open(lock) as handle:
                    owner = int(handle.read().strip() or 0)
            except (OSError, ValueError):
                owner = 0
            if owner == os.getpid():
                yield
                return
            if owner and _process_alive(owner):
                raise InputError(f"another run (process {owner}) is writing {path}; wait for it "
                                 f"to finish or choose another output") from None
            with contextlib.suppress(FileNotFoundError):
                os.remove(lock)  # stale: its process is gone
            continue
        with os.fdopen(descriptor, "w") as handle:
            handle.write(str(os.getpid()))
        try:
            yield
        finally:
            with contextlib.suppress(FileNotFoundError):
                os.remove(lock)
        return
    raise InputError(f"cannot take the lock {lock}")


@contextlib.contextmanager
def waiting_lock(path: str | os.PathLike):
    """Hold an exclusive ``flock`` on ``PATH.lock``, waiting while another process holds it.

    For read-modify-write updates of a file shared by runs that may overlap (two benchmarks
    rewriting their sections of one RESULTS.md). Where the OS has no ``flock`` (Windows) it
    only yields: the writers' atomic renames still keep the file whole, but one update may be
    lost.
    """
    try:
        import fcntl
    except ImportError:
        yield
        return
    with open(f"{path}.lock", "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)

"""Files written atomically: a reader (or a second run) sees the old file or the whole new one,
never a part, and two processes writing the same name never share a temporary file."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator

__all__ = ["replacing", "write_json"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def replacing(path: str | os.PathLike, suffix: str = "") -> Iterator[str]:
    """Yield a temporary name beside ``path`` (ending in ``suffix``, for writers that read the
    format from it, e.g. ``".png"``); when the block ends normally the temporary file replaces
    ``path`` in one rename, otherwise it is removed. The file gets the permissions a plain
    ``open`` would give it."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    handle, temporary = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.",
                                         suffix=f".partial{suffix}", dir=directory)
    os.close(handle)
    try:
        yield temporary
        os.chmod(temporary, 0o666 & ~_umask())
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.remove(temporary)
        raise


def write_json(path: str | os.PathLike, value) -> None:
    """``value`` as indented JSON at ``path``, atomically."""
    with replacing(path) as temporary, open(temporary, "w") as handle:
        json.dump(value, handle, indent=2)

"""Files written atomically: a reader (or a second run) sees the old file or the whole new one,
never a part, and two processes writing the same name never share a temporary file."""

from __future__ import annotations

import contextlib
import json
import os
import secrets
from collections.abc import Iterator

__all__ = ["replacing", "write_json"]


@contextlib.contextmanager
def replacing(path: str | os.PathLike, suffix: str = "") -> Iterator[str]:
    """Yield a temporary name beside ``path``, of this process and call alone (its pid and a
    random token; ending in ``suffix``, for writers that read the format from it, e.g.
    ``".png"``); when the block ends normally the temporary file replaces ``path`` in one
    rename, otherwise it is removed. The writer creates the file, so it gets the permissions a
    plain ``open`` gives."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    temporary = os.path.join(directory, f".{os.path.basename(path)}.{os.getpid()}."
                                        f"{secrets.token_hex(4)}.partial{suffix}")
    try:
        yield temporary
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.remove(temporary)
        raise


def write_json(path: str | os.PathLike, value) -> None:
    """``value`` as indented JSON at ``path``, atomically."""
    with replacing(path) as temporary, open(temporary, "w") as handle:
        json.dump(value, handle, indent=2)

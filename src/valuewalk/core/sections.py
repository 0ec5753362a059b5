"""Generated sections of hand-written Markdown files (``benchmarks/RESULTS.md``, experiment
READMEs): a script rewrites only the text between its own markers.

    <!-- begin NAME -->
    ...generated...
    <!-- end NAME -->

Text outside the markers is never touched. A file without the markers gets the section
appended at its end. Two scripts that rewrite sections of the same file at the same time take
turns (:func:`~valuewalk.core.checkpoints.waiting_lock`), so neither loses the other's section.
"""

from __future__ import annotations

import os

from valuewalk.core.atomic import replacing
from valuewalk.core.checkpoints import waiting_lock
from valuewalk.core.errors import InputError

__all__ = ["markers", "replace_section", "write_section"]


def markers(name: str) -> tuple[str, str]:
    return f"<!-- begin {name} -->", f"<!-- end {name} -->"


def replace_section(document: str, name: str, text: str) -> str:
    """``document`` with the section ``name`` replaced by ``text`` (or appended)."""
    begin, end = markers(name)
    body = f"{begin}\n{text.rstrip()}\n{end}"
    if begin not in document:
        return document.rstrip() + ("\n\n" if document.strip() else "") + body + "\n"
    before, rest = document.split(begin, 1)
    if end not in rest:
        raise InputError(f"section {name!r} has a begin marker but no end marker")
    return before + body + rest.split(end, 1)[1]


def write_section(path: str | os.PathLike, name: str, text: str) -> None:
    """Rewrite section ``name`` of the file at ``path`` (atomically, one writer at a time)."""
    with waiting_lock(path):
        document = open(path).read() if os.path.exists(path) else ""
        with replacing(path) as temporary, open(temporary, "w") as handle:
            handle.write(replace_section(document, name, text))

"""Rows of a benchmark that runs in pieces, kept in a JSON file beside RESULTS.md."""

from __future__ import annotations

import json
import os

from valuewalk.core.atomic import replacing
from valuewalk.core.checkpoints import waiting_lock


def load_records(path: str, key: str) -> dict:
    """``row[key] -> row`` for the rows recorded at ``path`` (empty when there is none)."""
    if not os.path.exists(path):
        return {}
    with open(path) as handle:
        return {row[key]: row for row in json.load(handle)}


def save_records(path: str, records: dict) -> None:
    """Write the rows atomically (a temporary file per process, then a rename)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with replacing(path) as temporary, open(temporary, "w") as handle:
        json.dump(list(records.values()), handle, indent=1)


def record_row(path: str, key: str, row: dict) -> dict:
    """Add (or replace) ``row`` in the file at ``path`` and return all its rows by ``key``.

    The file is read again under a lock, so rows that another run of the same benchmark
    recorded meanwhile are kept.
    """
    with waiting_lock(path):
        records = load_records(path, key)
        records[row[key]] = row
        save_records(path, records)
    return records

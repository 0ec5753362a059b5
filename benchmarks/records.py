"""Rows of a benchmark that runs in pieces, kept in a JSON file beside RESULTS.md."""

from __future__ import annotations

import json
import os


def load_records(path: str, key: str) -> dict:
    """``row[key] -> row`` for the rows recorded at ``path`` (empty when there is none)."""
    if not os.path.exists(path):
        return {}
    with open(path) as handle:
        return {row[key]: row for row in json.load(handle)}


def save_records(path: str, records: dict) -> None:
    """Write the rows atomically (a temporary file per process, then a rename)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    temporary = f"{path}.partial.{os.getpid()}"
    with open(temporary, "w") as handle:
        json.dump(list(records.values()), handle, indent=1)
    os.replace(temporary, path)

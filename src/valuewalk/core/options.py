"""Configuration fields that carry their default, their help and their allowed values.

Every setting is stated once, as a dataclass field with its default and a one-line help; the
CLI builds its options from the fields (:mod:`valuewalk.cli.options`, which also holds the
command line's own names for them, its ``FLAGS``), so a default or a help text cannot differ
between the library and the command line.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

__all__ = ["option"]


def option(default: Any, help: str, *, choices: tuple | dict | Callable[[], tuple] | None = None,
           cli: bool = True) -> Any:
    """A dataclass field with its help and allowed values.

    Parameters
    ----------
    default : the one default, used by the library and the CLI.
    help : the help text (the CLI appends the default).
    choices : allowed values, a dict from the CLI's word to the field's value, or a function
        giving the allowed values when the CLI is built (a registry's names, which code may
        add to after this module is imported).
    cli : False for fields the command line does not offer.
    """
    return dataclasses.field(default=default, metadata={
        "help": help, "choices": choices, "cli": cli})

"""Configuration fields that carry their own command-line form.

Every setting is stated once, as a dataclass field with its default and its help; the CLI
builds its options from the fields (:mod:`valuewalk.cli.options`), so a default or a help text
cannot differ between the library and the command line.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

__all__ = ["option"]


def option(default: Any, help: str, *, flag: str | None = None,
           choices: tuple | dict | Callable[[], tuple] | None = None,
           cli: bool = True) -> Any:
    """A dataclass field with command-line metadata.

    Parameters
    ----------
    default : the one default, used by the library and the CLI.
    help : the help text (the CLI appends the default).
    flag : the option's name (default ``--field-name``); for a boolean that defaults to True,
        a ``--no-...`` flag switches it off.
    choices : allowed values, a dict from the CLI's word to the field's value, or a function
        giving the allowed values when the CLI is built (a registry's names, which code may
        add to after this module is imported).
    cli : False for fields the command line does not offer.
    """
    return dataclasses.field(default=default, metadata={
        "help": help, "flag": flag, "choices": choices, "cli": cli})

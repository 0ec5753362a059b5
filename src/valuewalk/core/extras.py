"""The optional dependencies: the tabular library needs none of them; the continuous side
(gymnasium environments, Box2D, Minari datasets) installs with ``pip install -e ".[control]"``
from a checkout (``pip install 'valuewalk[control]'`` once valuewalk is on a package index),
and without it says so in one line."""

from __future__ import annotations

import importlib
from types import ModuleType

from valuewalk.core.errors import InputError

__all__ = ["EXTRAS", "import_optional"]

# module -> the extra that installs it
EXTRAS = {"gymnasium": "control", "minari": "control", "Box2D": "control", "ray": "ray"}


def import_optional(module: str) -> ModuleType:
    """``import module``, or an :class:`InputError` naming the extra to install."""
    try:
        return importlib.import_module(module)
    except ImportError:
        extra = EXTRAS.get(module.split(".")[0], "control")
        raise InputError(f"this needs {module}, which is not installed: pip install -e "
                         f"\".[{extra}]\" from a checkout of valuewalk") from None

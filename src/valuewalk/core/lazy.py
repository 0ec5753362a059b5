"""Namespaces whose names load on first use: ``import valuewalk.tabular`` stays light, and a
name's module is imported when the name is first read."""

from __future__ import annotations

import importlib
from collections.abc import Callable

__all__ = ["lazy_names"]


def lazy_names(namespace: str, api: dict[str, str], public: list[str], *,
               submodules: tuple[str, ...] | dict[str, str] = (),
               ) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for the module ``namespace``: a name of ``api`` (name ->
    module defining it) is imported from its module on first access and kept in the
    namespace's globals, as is a submodule named in ``submodules`` (a name of
    ``namespace``'s own, or a dict from the name to the module's full path); other names
    raise AttributeError."""
    module = importlib.import_module(namespace)

    def __getattr__(name: str):
        if name in api:
            value = getattr(importlib.import_module(api[name]), name)
        elif name in submodules:
            value = importlib.import_module(submodules[name] if isinstance(submodules, dict)
                                            else f"{namespace}.{name}")
        else:
            raise AttributeError(f"module {namespace!r} has no attribute {name!r}")
        setattr(module, name, value)
        return value

    def __dir__():
        return sorted(public)

    return __getattr__, __dir__

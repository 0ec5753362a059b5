"""Namespaces whose names load on first use: ``import valuewalk.tabular`` stays light, and a
name's module is imported when the name is first read."""

from __future__ import annotations

import importlib
from collections.abc import Callable

__all__ = ["lazy_names", "moved_module"]


def lazy_names(namespace: str, api: dict[str, str], public: list[str], *,
               submodules: tuple[str, ...] = (),
               deprecated: dict[str, tuple[str, str]] | None = None,
               ) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for the module ``namespace``: a name of ``api`` (name ->
    module defining it) is imported from its module on first access and kept in the
    namespace's globals, as is a subpackage named in ``submodules``; a name of ``deprecated``
    (name -> (module defining it, where to find it now)) is returned with a
    DeprecationWarning on every access; other names raise AttributeError."""
    module = importlib.import_module(namespace)
    deprecated = deprecated or {}

    def __getattr__(name: str):
        if name in api:
            value = getattr(importlib.import_module(api[name]), name)
        elif name in submodules:
            value = importlib.import_module(f"{namespace}.{name}")
        elif name in deprecated:
            import warnings

            home, new_home = deprecated[name]
            short = namespace.replace("valuewalk", "vw", 1)
            warnings.warn(f"{short}.{name} is deprecated and goes in the next release; use "
                          f"{new_home}", DeprecationWarning, stacklevel=2)
            return getattr(importlib.import_module(home), name)
        else:
            raise AttributeError(f"module {namespace!r} has no attribute {name!r}")
        setattr(module, name, value)
        return value

    def __dir__():
        return sorted(public)

    return __getattr__, __dir__


def moved_module(old: str, new: str) -> Callable[[str], object]:
    """``__getattr__`` for the module path ``old`` that a module left for ``new``: each name
    read through ``old`` warns (DeprecationWarning) and comes from ``new``."""

    def __getattr__(name: str):
        if name.startswith("__"):
            raise AttributeError(name)
        import warnings

        warnings.warn(f"{old} moved to {new}; the old path goes in the next release",
                      DeprecationWarning, stacklevel=2)
        return getattr(importlib.import_module(new), name)

    return __getattr__

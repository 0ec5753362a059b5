"""Moved to :mod:`valuewalk.data.demonstrations`; this path still resolves,
with a DeprecationWarning, for one release."""

from valuewalk.core.lazy import moved_module

__getattr__ = moved_module("valuewalk.tabular.demos", "valuewalk.data.demonstrations")

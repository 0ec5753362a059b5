"""Moved to :mod:`valuewalk.data.transitions`; this path still resolves,
with a DeprecationWarning, for one release."""

from valuewalk.core.lazy import moved_module

__getattr__ = moved_module("valuewalk.continuous.data", "valuewalk.data.transitions")

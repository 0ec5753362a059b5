"""Moved to :mod:`valuewalk.data.minari`; this path still resolves,
with a DeprecationWarning, for one release."""

from valuewalk.core.lazy import moved_module

__getattr__ = moved_module("valuewalk.continuous.minari_format", "valuewalk.data.minari")

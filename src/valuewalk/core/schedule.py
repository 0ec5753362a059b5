"""When the driver's chunks end: their sizes, the run's deadline, and the clock that times both.

A run draws (and warms up) in chunks, each one compiled call; between chunks come progress,
checkpoints and convergence checks. :class:`Schedule` sizes the chunks from the last chunk's
rate and the time left, and holds the clock, so that a test can drive the budget with a clock
of its own instead of sleeping and bounding wall time.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["Clock", "Schedule"]

Clock = Callable[[], float]  # seconds, monotonic


@dataclass(frozen=True)
class Schedule:
    """How chunks are sized.

    Attributes
    ----------
    clock : the run's clock (seconds, monotonic): budgets, chunk rates and the recorded warmup
        and sampling seconds all read it.
    chunk_seconds : once the rate is known, a chunk is cut to about this much work, so that
        progress, checkpoints and convergence checks come at least that often however slow a
        draw is.
    probe_fraction : while no rate is known, a chunk is this fraction of a full one ...
    min_chunk : ... but no fewer draws than this (or the chunk, where smaller), so that a slow
        first chunk cannot overrun a budget, or go without progress, for a whole chunk.
    """

    clock: Clock = time.perf_counter
    chunk_seconds: float = 120.0
    probe_fraction: int = 10
    min_chunk: int = 10

    def deadline(self, start: float, max_minutes: float | None, spent_seconds: float) -> float:
        """The clock's reading at which a run begun at ``start`` has used ``max_minutes``
        (``inf`` without a budget), ``spent_seconds`` of it spent by earlier invocations."""
        if max_minutes is None:
            return math.inf
        return start + 60 * max_minutes - spent_seconds

    def next_chunk_size(self, size: int, seconds_per_draw: float | None,
                        deadline: float) -> int:
        """``size`` cut to about ``chunk_seconds`` of work at ``seconds_per_draw`` (the last
        chunk's rate) and to the draws that fit before ``deadline``; one at least. While no
        rate is known (``None``), ``size / probe_fraction``, ``min_chunk`` at least."""
        if seconds_per_draw is None:
            return min(size, max(self.min_chunk, size // self.probe_fraction))
        seconds_per_draw = max(seconds_per_draw, 1e-9)
        size = min(size, max(1, int(self.chunk_seconds / seconds_per_draw)))
        if math.isfinite(deadline):
            size = min(size, max(1, int((deadline - self.clock()) / seconds_per_draw)))
        return size

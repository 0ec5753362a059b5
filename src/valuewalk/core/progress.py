"""The driver's progress bars: what a run is doing, with an estimate that tells the truth.

A bar starts as ``NAME (compiling)``: its first chunk includes JAX's compilation, so no rate
is shown until that chunk is done. After each chunk the bar shows the chunk's own rate (its
draws over its seconds, compilation excluded from the second chunk on), the time left at that
rate, capped by the time budget (marked ``budget``), and the sampler's state where the chunk
recorded it: median step size, mean acceptance rate, divergences so far. tqdm's own estimate
(which averages over the whole bar, compilation included, and knows no budget) is not shown.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["progress_bar", "advance", "tick", "sampler_stats", "eta_text"]

_FORMAT = "{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]"


def progress_bar(total: int, description: str, enabled: bool):
    """A tqdm bar of ``total`` steps named ``description`` (shown as compiling until its first
    :func:`advance`), or None when disabled."""
    if not enabled or total <= 0:
        return None
    from tqdm.auto import tqdm

    bar = tqdm(total=total, desc=f"{description} (compiling)", unit="it", leave=True,
               bar_format=_FORMAT)
    bar.valuewalk_name = description
    return bar


def eta_text(remaining: int, seconds_per_step: float, seconds_left: float) -> str:
    """``"ETA 2m 05s"`` for ``remaining`` steps at ``seconds_per_step``, or the budget's
    ``"budget ends in 1m 10s"`` where that comes first."""
    at_rate = remaining * seconds_per_step
    if seconds_left < at_rate:
        return f"budget ends in {_duration(seconds_left)}"
    return f"ETA {_duration(at_rate)}"


def _duration(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    hours, rest = divmod(seconds, 3600)
    minutes, seconds = divmod(rest, 60)
    if hours:
        return f"{hours}h {minutes:02d}m"
    return f"{minutes}m {seconds:02d}s" if minutes else f"{seconds}s"


def sampler_stats(chunk: dict[str, np.ndarray], divergences: int) -> str:
    """``"step 0.031, accept 0.81, 2 divergences"`` from a chunk's records (``[C, n]`` arrays by
    info name; the fields a kernel does not record are left out). ``divergences``: the run's so
    far, this chunk's included."""
    parts = []
    if "step_size" in chunk:
        parts.append(f"step {float(np.median(chunk['step_size'])):.3g}")
    if "acceptance_rate" in chunk:
        parts.append(f"accept {float(np.mean(chunk['acceptance_rate'])):.2f}")
    if "diverging" in chunk:
        parts.append(f"{divergences} divergence{'' if divergences == 1 else 's'}")
    return ", ".join(parts)


def advance(bar, size: int, seconds_per_step: float, remaining: int | None,
            seconds_left: float, details: str = "", compiled: bool = False) -> None:
    """Move ``bar`` (None: nothing) on by ``size`` steps done at ``seconds_per_step``, with
    ``remaining`` steps to go (None: unknown, drawing on towards a target ESS) and
    ``seconds_left`` of the budget (``inf``: none), and ``details`` (e.g.
    :func:`sampler_stats`) after the rate. ``compiled``: the chunk included the compilation,
    so its rate says nothing about the next ones and neither rate nor ETA is shown."""
    if bar is None:
        return
    bar.set_description_str(bar.valuewalk_name, refresh=False)
    parts = []
    if not compiled:
        parts.append(f"{1 / seconds_per_step:.3g} it/s" if seconds_per_step > 0 else "instant")
    if remaining is not None and remaining > 0 and not compiled:
        parts.append(eta_text(remaining, seconds_per_step, seconds_left))
    elif (remaining is None or remaining > 0) and math.isfinite(seconds_left):
        parts.append(f"budget ends in {_duration(seconds_left)}")
    if details:
        parts.append(details)
    bar.set_postfix_str(", ".join(parts), refresh=False)
    bar.update(size)


def tick(bar) -> None:
    """One step of a warmup that runs in one compiled call and reports each step from inside
    it (no chunks, so no rate; the bar stops saying compiling at the first step)."""
    if bar.desc != bar.valuewalk_name:
        bar.set_description_str(bar.valuewalk_name, refresh=False)
    bar.update(1)

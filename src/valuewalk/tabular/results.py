"""The posterior file of a tabular run: ``reward`` ``[chain, draw, state(, action)]``, the chain
variable (``value`` [.., state] or ``q`` [.., state, action]) and the sampler's statistics."""

from __future__ import annotations

import numpy as np

from valuewalk.core.driver import ChainRun
from valuewalk.core.results import convergence_attrs, inference_data, sample_stats_of


def _dims(array: np.ndarray) -> list[str]:
    return ["state"] if array.ndim == 3 else ["state", "action"]


def tabular_inference_data(
    run: ChainRun | None,
    rewards: np.ndarray,
    chain_variable: np.ndarray | None,
    chain_variable_name: str | None,
    *,
    method: str,
    configs: dict,
    seed: int,
    setup_seconds: float = 0.0,
    sample_stats: dict | None = None,
    extra_attrs: dict | None = None,
):
    """InferenceData of a tabular run.

    Parameters
    ----------
    run : the driver's run (its non-position records become ``sample_stats``), or None for a
        method that is not a chain (AVRIL: pass ``sample_stats`` and no run).
    rewards : [C, N, S] or [C, N, S, A].
    chain_variable : [C, N, S] or [C, N, S, A], or None.
    """
    posterior, dims = {"reward": rewards}, {"reward": _dims(rewards)}
    if chain_variable is not None:
        posterior[chain_variable_name] = chain_variable
        dims[chain_variable_name] = _dims(chain_variable)
    stats = sample_stats_of(run.draws) if run is not None else sample_stats
    warmup = setup_seconds + (run.warmup_seconds if run is not None else 0.0)
    draws = run.sampling_seconds if run is not None else 0.0
    return inference_data(posterior, dims, sample_stats=stats, method=method, configs=configs,
                          seed=seed, warmup_seconds=warmup, draw_seconds=draws,
                          extra_attrs={**convergence_attrs(run), **(extra_attrs or {})})

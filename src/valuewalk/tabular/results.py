"""The posterior file of a tabular run: ``reward`` ``[chain, draw, state(, action(, next_state))]``,
the chain variable (``value`` [.., state], ``q`` [.., state, action] or ``transition_value``
[.., state, action, next_state]) and the sampler's statistics.

State-action-state arrays are dense ``(state, action, next_state)`` with NaN where
``P(s'|s,a) = 0`` (such a reward never enters the model); ArviZ's reductions skip them.
"""

from __future__ import annotations

import numpy as np

from valuewalk.core.driver import ChainRun
from valuewalk.core.results import inference_data, run_attrs, sample_stats_of

__all__ = ["DIMS", "dense_transition_array", "tabular_inference_data"]

DIMS = {3: ["state"], 4: ["state", "action"], 5: ["state", "action", "next_state"]}


def _dims(array: np.ndarray) -> list[str]:
    return DIMS[array.ndim]


def dense_transition_array(mdp, entries_next_states, flat: np.ndarray) -> np.ndarray:
    """``[C, N, E]`` values on the support entries -> ``[C, N, S, A, S]``, NaN off the support.

    ``entries_next_states`` is ``(s, a, s')`` int arrays [E] of the entries.
    """
    s, a, t = entries_next_states
    dense = np.full(flat.shape[:2] + (mdp.num_states, mdp.num_actions, mdp.num_states), np.nan)
    dense[:, :, s, a, t] = flat
    return dense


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
    constant_data: dict | None = None,
    constant_dims: dict | None = None,
    likelihood: dict | None = None,
):
    """InferenceData of a tabular run.

    Parameters
    ----------
    run : the driver's run (its non-position records become ``sample_stats``), or None for a
        method that is not a chain (AVRIL: pass ``sample_stats`` and no run).
    rewards : [C, N, S], [C, N, S, A] or [C, N, S, A, S].
    chain_variable : of the same kind, or None.
    constant_data, constant_dims : extra per-run arrays (no chain or draw axis) and their dims.
    likelihood : the ``observed_data`` and ``log_likelihood`` groups
        (:func:`valuewalk.tabular.likelihood.likelihood_groups`).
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
                          extra_attrs={**run_attrs(run), **(extra_attrs or {})},
                          constant_data=constant_data, constant_dims=constant_dims,
                          **(likelihood or {}))

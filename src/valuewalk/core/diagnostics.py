"""Thin wrappers over ArviZ: summaries, minimum ESS, and the warnings a user should see."""

from __future__ import annotations

import json

import arviz as az
import numpy as np

RHAT_LIMIT = 1.01
ESS_PER_CHAIN_LIMIT = 100


def reward_summary(data: az.InferenceData):
    """ArviZ summary table (mean, sd, HDI, MCSE, ESS, R-hat) of the posterior rewards."""
    return az.summary(data, var_names=["reward"], round_to=3)


def min_bulk_ess(data: az.InferenceData, var_name: str = "reward") -> float:
    """Smallest bulk ESS over all entries of ``var_name``."""
    return float(az.ess(data, var_names=[var_name], method="bulk")[var_name].min())


def max_rhat(data: az.InferenceData, var_name: str = "reward") -> float:
    return float(az.rhat(data, var_names=[var_name])[var_name].max())


def max_rhat_and_min_ess(values: np.ndarray) -> tuple[float, float]:
    """``(max rank-normalised split R-hat, min bulk ESS)`` over the entries of ``values [C, N,
    ...]`` (R-hat NaN for one chain)."""
    values = np.asarray(values, dtype=np.float64)
    dataset = az.convert_to_dataset({"x": values.reshape(values.shape[:2] + (-1,))})
    ess = float(az.ess(dataset, method="bulk")["x"].min())
    rhat = float(az.rhat(dataset)["x"].max()) if values.shape[0] > 1 else float("nan")
    return rhat, ess


def sampler_warnings(data: az.InferenceData) -> list[str]:
    """Human-readable warnings: R-hat above 1.01, low ESS, divergences, saturated trees."""
    notes = []
    posterior = data.posterior
    num_chains = posterior.sizes["chain"]
    if num_chains > 1:
        rhat = max_rhat(data)
        if not np.isfinite(rhat) or rhat > RHAT_LIMIT:
            notes.append(f"max R-hat of rewards is {rhat:.3f} (> {RHAT_LIMIT}): chains disagree")
    ess = min_bulk_ess(data)
    if not np.isfinite(ess) or ess < ESS_PER_CHAIN_LIMIT * num_chains:
        notes.append(
            f"min bulk ESS of rewards is {ess:.0f} (< {ESS_PER_CHAIN_LIMIT} per chain): "
            "estimates are noisy, draw more samples"
        )
    stats = data.get("sample_stats")
    divergences = int(stats["diverging"].sum()) if stats is not None and "diverging" in stats else 0
    if divergences:
        notes.append(f"{divergences} divergent transition(s)")
    attrs = posterior.attrs
    configuration = json.loads(attrs.get("configuration", "{}"))
    rule = configuration.get("chains", {})
    if rule.get("target_ess") is not None and not attrs.get("converged", 1):
        notes.insert(0, f"NOT CONVERGED: stopped after {posterior.sizes['draw']} draws per chain "
                        f"(max R-hat {attrs['max_rhat']:.3f}, target {rule['max_rhat']}; min "
                        f"ESS {attrs['min_ess']:.0f}, target {rule['target_ess']:g})")
    return notes


def thinned_to_ess(data: az.InferenceData, index: tuple) -> np.ndarray:
    """Draws of ``reward[index]`` (chains pooled) thinned to about one per effective sample."""
    reward = data.posterior["reward"]
    draws = reward.values[(slice(None), slice(None)) + index]  # [C, N]
    ess = float(az.ess(draws))
    if not np.isfinite(ess) or ess <= 0:
        ess = 1.0
    step = max(1, int(draws.size // ess))
    return draws.ravel()[::step]


def ks_table(first: az.InferenceData, second: az.InferenceData):
    """Two-sample Kolmogorov-Smirnov test per reward entry between two posteriors' draws.

    Each side is thinned to about its ESS first (:func:`thinned_to_ess`), as the test assumes
    independent draws. Returns a DataFrame: ``state`` (and ``action``), ``statistic``,
    ``p_value``, ``n_first``, ``n_second``.
    """
    import pandas as pd
    from scipy.stats import ks_2samp

    shape = first.posterior["reward"].shape[2:]
    if second.posterior["reward"].shape[2:] != shape:
        raise ValueError("the two posteriors have rewards of different shapes")
    rows = []
    for index in np.ndindex(*shape):
        a, b = thinned_to_ess(first, index), thinned_to_ess(second, index)
        test = ks_2samp(a, b)
        names = {"state": index[0]} if len(index) == 1 else {"state": index[0],
                                                              "action": index[1]}
        rows.append({**names, "statistic": float(test.statistic), "p_value": float(test.pvalue),
                     "n_first": a.size, "n_second": b.size})
    return pd.DataFrame(rows)

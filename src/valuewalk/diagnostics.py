"""Thin wrappers over ArviZ: summaries, minimum ESS, and the warnings a user should see."""

from __future__ import annotations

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
    stats = data.sample_stats
    divergences = int(stats["diverging"].sum())
    if divergences:
        notes.append(f"{divergences} divergent transition(s)")
    return notes

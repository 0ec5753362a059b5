"""Convergence diagnostics: ArviZ's summary table, the minimum bulk ESS and maximum R-hat, and
the warnings a user should see.

The rank-normalised split R-hat and bulk ESS of many quantities at once (the convergence rule,
checked after every chunk on every reward) are computed here, vectorised over the quantities,
by ArviZ's own formulas (Vehtari et al. 2021, ``arviz.stats.diagnostics`` 0.23): ArviZ loops
over the quantities in Python, which at thousands of rewards is several times slower (timed by
``benchmarks/diagnostics_speed.py``). ``tests/core/test_diagnostics.py`` holds them equal to
ArviZ's.
"""

from __future__ import annotations

import json
import math
from typing import Any, NamedTuple

import arviz as az
import numpy as np
import scipy.fft
import scipy.special

from valuewalk.core.posterior import inference_data_of

__all__ = [
    "BLOM_OFFSET", "RHAT_LIMIT", "ESS_PER_CHAIN_LIMIT", "reward_summary",
    "split_rhat_and_bulk_ess", "rhat_and_ess", "min_bulk_ess", "max_rhat", "max_rhat_and_min_ess",
    "sampler_warnings", "Diagnosis", "diagnose", "thinned_to_ess", "ks_table",
]

BLOM_OFFSET = 3 / 8  # the ranks' fractional offset in the normal scores (ArviZ's)

RHAT_LIMIT = 1.01
ESS_PER_CHAIN_LIMIT = 100


def reward_summary(data: az.InferenceData):
    """ArviZ summary table (mean, sd, HDI, MCSE, ESS, R-hat) of the posterior rewards."""
    return az.summary(data, var_names=["reward"], round_to=3)


def _split_chains(chains: np.ndarray) -> np.ndarray:
    """``[K, 2C, N // 2]``: each chain of ``chains [K, C, N]`` split in halves (the middle
    draw of an odd count dropped)."""
    half = chains.shape[2] // 2
    return np.concatenate([chains[:, :, :half], chains[:, :, chains.shape[2] - half:]], axis=1)


def _average_ranks(rows: np.ndarray) -> np.ndarray:
    """``[K, n]``: the 1-based ranks of each row of ``rows [K, n]``, ties given their mean rank
    (``scipy.stats.rankdata(method="average")``; an unstable sort gives the same averages as
    a stable one, and is faster)."""
    count = rows.shape[1]
    order = np.argsort(rows, axis=1)
    ordered = np.take_along_axis(rows, order, axis=1)
    positions = np.broadcast_to(np.arange(count, dtype=np.float64), rows.shape)
    starts = np.ones(rows.shape, dtype=bool)
    starts[:, 1:] = ordered[:, 1:] != ordered[:, :-1]
    ranks = np.empty(rows.shape)
    ends = np.ones(rows.shape, dtype=bool)
    ends[:, :-1] = starts[:, 1:]
    first = np.maximum.accumulate(np.where(starts, positions, 0), axis=1)
    last = np.minimum.accumulate(np.where(ends, positions, count)[:, ::-1], axis=1)[:, ::-1]
    np.put_along_axis(ranks, order, 0.5 * (first + last) + 1.0, axis=1)
    return ranks


def _normal_scores(chains: np.ndarray) -> np.ndarray:
    """``chains [K, M, n]`` replaced, per quantity ``k``, by the normal scores of the ranks of
    all its ``M n`` draws (ties averaged)."""
    ranks = _average_ranks(chains.reshape(chains.shape[0], -1))
    size = ranks.shape[1]
    scores = scipy.special.ndtri((ranks - BLOM_OFFSET) / (size - 2 * BLOM_OFFSET + 1))
    return scores.reshape(chains.shape)


def _potential_scale_reduction(chains: np.ndarray) -> np.ndarray:
    """``[K]``: the classic R-hat of ``chains [K, M, n]``."""
    num_draws = chains.shape[2]
    between = num_draws * np.var(chains.mean(axis=2), axis=1, ddof=1)
    within = np.mean(np.var(chains, axis=2, ddof=1), axis=1)
    return np.sqrt((between / within + num_draws - 1) / num_draws)


def _effective_sample_size(chains: np.ndarray) -> np.ndarray:
    """``[K]``: the ESS of ``chains [K, M, n]`` by Geyer's initial monotone sequence of
    autocorrelations, as ``arviz.stats.diagnostics._ess`` (its loops unrolled into array
    operations: the positive pairs are counted, then their running minimum is summed)."""
    count, num_chains, num_draws = chains.shape
    centred = chains - chains.mean(axis=2, keepdims=True)
    length = scipy.fft.next_fast_len(2 * num_draws)
    transform = np.fft.rfft(centred, n=length, axis=2)
    autocovariance = np.fft.irfft(transform * np.conjugate(transform), n=length,
                                  axis=2)[:, :, :num_draws] / num_draws
    mean_variance = autocovariance[:, :, 0].mean(axis=1) * num_draws / (num_draws - 1.0)
    variance_plus = mean_variance * (num_draws - 1.0) / num_draws
    if num_chains > 1:
        variance_plus = variance_plus + np.var(chains.mean(axis=2), axis=1, ddof=1)
    rho = 1.0 - (mean_variance[:, None] - autocovariance.mean(axis=1)) / variance_plus[:, None]
    rho[:, 0] = 1.0  # [K, n]
    # pair sums P_j = rho_2j + rho_2j+1 for j = 0 .. last: ArviZ reads pair j >= 1 only while
    # 2j - 1 < n - 3, that is for j <= (n - 3) // 2
    last = max((num_draws - 3) // 2, 0)
    pairs = rho[:, 0:2 * last + 2:2] + rho[:, 1:2 * last + 2:2]  # [K, last + 1]
    # pairs read: J, the count of leading j = 1 .. last with P_(j-1) > 0
    read = np.sum(np.cumprod(pairs[:, :-1] > 0.0, axis=1), axis=1).astype(int)
    running_minimum = np.minimum.accumulate(pairs, axis=1)
    counted = np.arange(last + 1)[None, :] < read[:, None]
    rows = np.arange(count)
    tail = rho[rows, 2 * read]  # rho_2J enters once: where pair J was kept, or it is positive
    kept = (pairs[rows, read] >= 0.0) | (tail > 0.0)
    tau = (-1.0 + 2.0 * np.sum(np.where(counted, running_minimum, 0.0), axis=1)
           + np.where(kept, tail, 0.0))
    total = num_chains * num_draws
    tau = np.maximum(tau, 1.0 / np.log10(total))
    ess = total / tau
    ess[np.isnan(rho).any(axis=1)] = np.nan
    return ess


def split_rhat_and_bulk_ess(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(rank-normalised split R-hat [K], bulk ESS [K])`` of ``values [C, N, K]``, equal to
    ``arviz.rhat`` and ``arviz.ess(method="bulk")`` per quantity: NaN where a quantity has a
    NaN or fewer than 4 draws, R-hat NaN for one chain, and the ESS of a constant quantity is
    ``C N``."""
    values = np.asarray(values, dtype=np.float64)
    num_chains, num_draws, count = values.shape
    rhat, ess = np.full(count, np.nan), np.full(count, np.nan)
    valid = ~np.isnan(values).any(axis=(0, 1))
    if num_draws < 4 or not valid.any():
        return rhat, ess
    # quantities first, draws last: every sort, sum and transform below runs along contiguous
    # memory (along the strided axis they were several times slower)
    split = _split_chains(np.ascontiguousarray(np.moveaxis(values[:, :, valid], 2, 0)))
    scores = _normal_scores(split)
    constant = np.ptp(scores, axis=(1, 2)) < np.finfo(float).resolution
    ess_valid = np.where(constant, float(scores.shape[1] * scores.shape[2]), 0.0)
    if (~constant).any():
        ess_valid[~constant] = _effective_sample_size(scores[~constant])
    ess[valid] = ess_valid
    if num_chains > 1:
        folded = np.abs(split - np.median(split.reshape(split.shape[0], -1), axis=1)[:, None,
                                                                                      None])
        with np.errstate(invalid="ignore", divide="ignore"):
            rhat[valid] = np.maximum(_potential_scale_reduction(scores),
                                     _potential_scale_reduction(_normal_scores(folded)))
    return rhat, ess


def rhat_and_ess(data: az.InferenceData, var_name: str = "reward") -> tuple[float, float]:
    """``(largest rank-normalised split R-hat, smallest bulk ESS)`` over all entries of
    ``var_name``, in one pass (at thousands of rewards each costs seconds)."""
    return max_rhat_and_min_ess(data.posterior[var_name].values)


def min_bulk_ess(data: az.InferenceData, var_name: str = "reward") -> float:
    """Smallest bulk ESS over all entries of ``var_name``."""
    return rhat_and_ess(data, var_name)[1]


def max_rhat(data: az.InferenceData, var_name: str = "reward") -> float:
    """Largest rank-normalised split R-hat over all entries of ``var_name``."""
    return rhat_and_ess(data, var_name)[0]


def max_rhat_and_min_ess(values: np.ndarray) -> tuple[float, float]:
    """``(max rank-normalised split R-hat, min bulk ESS)`` over the entries of ``values [C, N,
    ...]``, skipping entries where they are NaN, as the maximum and minimum of ArviZ's
    datasets do (R-hat NaN for one chain; NaN where no entry has a value)."""
    values = np.asarray(values, dtype=np.float64)
    rhat, ess = split_rhat_and_bulk_ess(values.reshape(values.shape[:2] + (-1,)))

    def extreme(reduce, array):
        return float(reduce(array[~np.isnan(array)])) if (~np.isnan(array)).any() else math.nan

    return extreme(np.max, rhat), extreme(np.min, ess)


def sampler_warnings(data: az.InferenceData,
                     extremes: tuple[float, float] | None = None) -> list[str]:
    """Human-readable warnings: R-hat above 1.01, low ESS, divergences, saturated trees, an
    ``empirical``-dynamics run whose greedy policies lean on filled transition rows.
    ``extremes``: the rewards' ``(max R-hat, min ESS)`` where already computed."""
    notes = []
    posterior = data.posterior
    num_chains = posterior.sizes["chain"]
    rhat, ess = extremes if extremes is not None else rhat_and_ess(data)
    if num_chains > 1 and (not np.isfinite(rhat) or rhat > RHAT_LIMIT):
        notes.append(f"max R-hat of rewards is {rhat:.3f} (> {RHAT_LIMIT}): chains disagree")
    if not np.isfinite(ess) or ess < ESS_PER_CHAIN_LIMIT * num_chains:
        notes.append(
            f"min bulk ESS of rewards is {ess:.0f} (< {ESS_PER_CHAIN_LIMIT} per chain): "
            "estimates are noisy, draw more samples"
        )
    stats = data.get("sample_stats")
    divergences = int(stats["diverging"].sum()) if stats is not None and "diverging" in stats else 0
    if divergences:
        notes.append(f"{divergences} divergent transition(s)")
    truncated = int(stats["truncated_drift"].sum()) if stats is not None and (
        "truncated_drift" in stats) else 0
    if truncated:
        notes.append(f"{truncated} trajectory(ies) ended at a refraction drift that met more "
                     "than MAX_CROSSINGS boundaries (counted among the divergences; such a "
                     "state is never drawn)")
    attrs = posterior.attrs
    filled = float(attrs.get("filled_greedy_share", 0.0))
    if filled > 0:
        notes.append(f"--transitions empirical: in {filled:.0%} of the draws the greedy policy "
                     "at a demonstrated state takes an action never observed there, whose "
                     "transition row is a uniform fill, not data; --transitions bayesian "
                     "treats those rows as unknown")
    configuration = json.loads(attrs.get("configuration", "{}"))
    rule = configuration.get("chains", {})
    if rule.get("target_ess") is not None and not attrs.get("converged", 1):
        notes.insert(0, f"NOT CONVERGED: stopped after {posterior.sizes['draw']} draws per chain "
                        f"(max R-hat {attrs['max_rhat']:.3f}, target {rule['max_rhat']}; min "
                        f"ESS {attrs['min_ess']:.0f}, target {rule['target_ess']:g})")
    return notes


class Diagnosis(NamedTuple):
    """What :func:`diagnose` says of a posterior's rewards.

    Attributes
    ----------
    max_rhat, min_ess : the largest rank-normalised split R-hat and the smallest bulk ESS.
    converged : whether they meet the rule: R-hat at most ``max_rhat`` (of :func:`diagnose`;
        not checked for one chain) and ESS at least ``target_ess``.
    warnings : :func:`sampler_warnings`, the lines a user should see.
    summary : ArviZ's table (:func:`reward_summary`).
    """

    max_rhat: float
    min_ess: float
    converged: bool
    warnings: list[str]
    summary: Any


def diagnose(data, max_rhat: float = RHAT_LIMIT, target_ess: float = 400.0) -> Diagnosis:
    """The diagnostics of a posterior's rewards in one call (R-hat, ESS, the verdict of the
    rule, the warnings and the summary table); ``data`` a
    :class:`~valuewalk.core.posterior.Posterior` or a posterior file's InferenceData."""
    data = inference_data_of(data)
    rhat, ess = rhat_and_ess(data)
    single_chain = data.posterior.sizes["chain"] == 1
    converged = bool(np.isfinite(ess) and ess >= target_ess
                     and (single_chain or (np.isfinite(rhat) and rhat <= max_rhat)))
    return Diagnosis(rhat, ess, converged, sampler_warnings(data, (rhat, ess)),
                     reward_summary(data))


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

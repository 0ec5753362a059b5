"""One results object per run: an ArviZ InferenceData with draws, sampler statistics, metadata.

``posterior`` holds the draws; ``sample_stats`` what the kernel recorded per draw (by name);
``posterior.attrs`` the ``method``, the configuration (JSON), ``seed``, package versions and
``sampling_time`` (seconds of set-up, warmup and sampling, compilation included), with
``warmup_time`` and ``draw_time`` apart.
"""

from __future__ import annotations

import json
import os
import platform
from dataclasses import asdict
from importlib.metadata import PackageNotFoundError, version

import numpy as np

from valuewalk.core.atomic import replacing
from valuewalk.core.errors import InputError

__all__ = [
    "package_versions", "sample_stats_of", "run_attrs", "inference_data", "save_posterior",
    "load_posterior",
]

_PACKAGES = ("valuewalk", "jax", "jaxlib", "blackjax", "arviz", "numpy")


def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def sample_stats_of(draws: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Every recorded array but the position, integers as int64."""
    return {name: value.astype(np.int64) if np.issubdtype(value.dtype, np.integer) else value
            for name, value in draws.items() if name != "position"}


def run_attrs(run) -> dict:
    """``chain_devices`` (the devices the chains were split over), ``warmup_done`` (warmup
    iterations run: fewer than asked where the time budget ended the warmup),
    ``resumed_time`` (seconds of ``sampling_time`` spent by earlier, interrupted invocations)
    and ``converged``, ``max_rhat``, ``min_ess`` of a driver run (1 / 0 for netCDF)."""
    if run is None:
        return {}
    devices = {"chain_devices": int(run.num_devices), "warmup_done": int(run.warmup_done),
               "resumed_time": float(run.resumed_seconds)}
    if run.convergence is None:
        return devices
    return {**devices, "converged": int(run.convergence.converged),
            "max_rhat": float(run.convergence.max_rhat),
            "min_ess": float(run.convergence.min_ess)}


def inference_data(posterior: dict, dims: dict, *, sample_stats: dict | None, method: str,
                   configs: dict, seed: int, warmup_seconds: float, draw_seconds: float,
                   extra_attrs: dict | None = None, constant_data: dict | None = None,
                   constant_dims: dict | None = None, observed_data: dict | None = None,
                   log_likelihood: dict | None = None, observed_dims: dict | None = None):
    """Assemble the InferenceData of one run.

    Parameters
    ----------
    posterior : name -> [C, N, ...] draws; dims : name -> dimension names after (chain, draw).
    sample_stats : name -> [C, N] per-draw statistics, or None.
    configs : name -> dataclass, stored as JSON in the attrs.
    constant_data, constant_dims : name -> array (no chain or draw axis) and its dimension names.
    observed_data : name -> the data the likelihood conditions on, ``[pair, ...]``;
        observed_dims : name -> its dimension names (``["pair", ...]``).
    log_likelihood : name (an ``observed_data`` name) -> ``[C, N, pair]`` log-likelihood of
        each observation in each draw (what ``az.loo`` and ``az.compare`` read).
    """
    import arviz as az
    import xarray as xr

    data = az.from_dict(posterior=posterior, sample_stats=sample_stats or None,
                        dims={**dims, **(constant_dims or {})},
                        constant_data=constant_data or None)
    groups = {}
    if observed_data:
        groups["observed_data"] = xr.Dataset({
            name: ((observed_dims or {}).get(name, ["pair"]), np.asarray(value))
            for name, value in observed_data.items()})
    if log_likelihood:
        groups["log_likelihood"] = xr.Dataset({
            name: (("chain", "draw", "pair"), np.asarray(value))
            for name, value in log_likelihood.items()})
    if groups:
        data.add_groups(groups)
    data.posterior.attrs.update({
        "method": method,
        "sampling_time": float(warmup_seconds + draw_seconds),
        "warmup_time": float(warmup_seconds),
        "draw_time": float(draw_seconds),
        "configuration": json.dumps({k: asdict(v) for k, v in configs.items()}),
        "package_versions": json.dumps(package_versions()),
        "seed": int(seed),
        **(extra_attrs or {}),
    })
    return data


def save_posterior(path: str | os.PathLike, data) -> None:
    """Write ``data`` atomically (a partial file never carries the final name)."""
    with replacing(path) as temporary:
        data.to_netcdf(temporary)


def load_posterior(path: str | os.PathLike):
    import arviz as az

    if not os.path.exists(path):
        raise InputError(f"posterior file {path} does not exist")
    try:
        data = az.from_netcdf(path)
    except Exception as error:  # netCDF/HDF5 raise many types; all mean "not a posterior file"
        raise InputError(f"cannot read posterior file {path}: {type(error).__name__}") from None
    if "posterior" not in data.groups() or "reward" not in data.posterior:
        raise InputError(f"posterior file {path} has no posterior reward")
    return data

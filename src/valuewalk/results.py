"""One results object per run: an ArviZ InferenceData with draws, NUTS statistics and metadata.

``posterior`` holds ``reward`` with dims ``(chain, draw, state)`` or ``(chain, draw, state,
action)`` and the chain variable (``value`` or ``q``); ``sample_stats`` the NUTS statistics;
``posterior.attrs`` the configuration (JSON), seed, package versions and ``sampling_time``
(seconds of warmup + sampling, compilation included).
"""

from __future__ import annotations

import json
import os
import platform
from dataclasses import asdict
from importlib.metadata import PackageNotFoundError, version

import arviz as az
import numpy as np

from valuewalk.errors import InputError

_PACKAGES = ("valuewalk", "jax", "jaxlib", "blackjax", "arviz", "numpy")


def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def make_inference_data(
    run,
    rewards: np.ndarray,
    chain_variable: np.ndarray | None,
    chain_variable_name: str | None,
    configs: dict,
    extra_attrs: dict | None = None,
) -> az.InferenceData:
    """Assemble the InferenceData of a tabular run.

    Parameters
    ----------
    run : :class:`valuewalk.inference.NUTSRun` (or anything with ``stats``, ``warmup_seconds``,
        ``sampling_seconds``).
    rewards : [C, N, S] or [C, N, S, A].
    chain_variable : [C, N, S] (``value``) or [C, N, S, A] (``q``), or None (AVRIL).
    configs : name -> dataclass, stored as JSON in the attrs.
    """
    def dims_of(array):
        return ["state"] if array.ndim == 3 else ["state", "action"]

    posterior, dims = {"reward": rewards}, {"reward": dims_of(rewards)}
    if chain_variable is not None:
        posterior[chain_variable_name] = chain_variable
        dims[chain_variable_name] = dims_of(chain_variable)
    attrs = {
        "sampling_time": float(run.warmup_seconds + run.sampling_seconds),
        "warmup_time": float(run.warmup_seconds),
        "draw_time": float(run.sampling_seconds),
        "configuration": json.dumps({k: asdict(v) for k, v in configs.items()}),
        "package_versions": json.dumps(package_versions()),
        **(extra_attrs or {}),
    }
    sampler = configs.get("sampler")
    if sampler is not None:
        attrs["seed"] = int(sampler.seed)
    data = az.from_dict(posterior=posterior, sample_stats=dict(run.stats) or None, dims=dims)
    data.posterior.attrs.update(attrs)
    return data


def save_posterior(path: str | os.PathLike, data: az.InferenceData) -> None:
    """Write ``data`` atomically (a partial file never carries the final name)."""
    temporary = f"{path}.partial"
    data.to_netcdf(temporary)
    os.replace(temporary, path)


def load_posterior(path: str | os.PathLike) -> az.InferenceData:
    if not os.path.exists(path):
        raise InputError(f"posterior file {path} does not exist")
    try:
        data = az.from_netcdf(path)
    except Exception as error:  # netCDF/HDF5 raise many types; all mean "not a posterior file"
        raise InputError(f"cannot read posterior file {path}: {type(error).__name__}") from None
    if "posterior" not in data.groups() or "reward" not in data.posterior:
        raise InputError(f"posterior file {path} has no posterior reward")
    return data

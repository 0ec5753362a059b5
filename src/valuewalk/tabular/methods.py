"""Every tabular method behind one call, each writing the same posterior layout.

``METHODS`` is the registry the CLI's ``--method`` choices read: name -> what runs it.
``valuewalk`` (this package's sampler), ``policywalk``, ``policywalk-hmc`` (reward-space
samplers of the exact posterior), ``avril`` and ``mb-avril`` (variational baselines; their files
hold draws from the Gaussian variational posterior, so every downstream tool reads them alike).
Adding a method is a module with a ``sample_...`` function and its name here (and, for a new
MCMC sampler, a kernel run through :func:`valuewalk.core.driver.run_chains`).

This module imports the methods lazily, so that reading ``METHODS`` loads no JAX.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import os
from dataclasses import dataclass, field

# name -> (module, function, one line for --help)
METHODS = {
    "valuewalk": ("valuewalk.tabular.sampling", "sample_posterior",
                  "NUTS in value space (default)"),
    "policywalk": ("valuewalk.tabular.policywalk", "sample_policywalk",
                   "Metropolis on a reward grid, re-solving the MDP"),
    "policywalk-hmc": ("valuewalk.tabular.policywalk_hmc", "sample_policywalk_hmc",
                       "NUTS in reward space, re-solving the MDP"),
    "avril": ("valuewalk.tabular.avril", "sample_avril",
              "variational: draws from the fitted Gaussian"),
    "mb-avril": ("valuewalk.tabular.avril", "sample_avril",
                 "model-based AVRIL, variational"),
}


def _default(module: str, name: str):
    return field(default_factory=lambda: getattr(importlib.import_module(module), name)())


@dataclass(frozen=True)
class MethodConfigs:
    """Settings of every method; each method reads the model and its own."""

    model: object = _default("valuewalk.tabular.model", "ModelConfig")
    chains: object = _default("valuewalk.core.driver", "ChainConfig")
    valuewalk: object = _default("valuewalk.tabular.valuewalk", "ValueWalkConfig")
    nuts: object = _default("valuewalk.core.kernels.nuts", "NUTSConfig")
    policywalk: object = _default("valuewalk.tabular.policywalk", "PolicyWalkConfig")
    avril: object = _default("valuewalk.tabular.avril", "AvrilConfig")


def run_method(method: str, mdp, demos, configs: MethodConfigs | None = None, log_prior=None,
               checkpoint_path: str | os.PathLike | None = None):
    """Posterior draws of ``method`` as an InferenceData (see :mod:`valuewalk.tabular.results`)."""
    from valuewalk.core.errors import InputError

    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    c = configs or MethodConfigs()
    module, function, _ = METHODS[method]
    sample = getattr(importlib.import_module(module), function)
    if method == "valuewalk":
        return sample(mdp, demos, c.model, c.valuewalk, c.chains, c.nuts, log_prior,
                      checkpoint_path)
    if method == "policywalk":
        return sample(mdp, demos, c.model, c.policywalk, c.chains, log_prior, checkpoint_path)
    if method == "policywalk-hmc":
        return sample(mdp, demos, c.model, c.chains, c.nuts, log_prior, checkpoint_path)
    if log_prior is not None:
        raise InputError("AVRIL's KL is closed form for the normal and laplace priors only")
    avril = dataclasses.replace(c.avril, model_based=method == "mb-avril")
    return sample(mdp, demos, c.model, avril, c.chains)


def sample_to_file(method: str, mdp, demos, out_path: str | os.PathLike,
                   configs: MethodConfigs | None = None, log_prior=None,
                   checkpoint_path: str | os.PathLike | None = None):
    """Run ``method`` and write its posterior to ``out_path`` (ArviZ netCDF).

    While it runs, ``OUT.lock`` keeps a second run off the same file and ``OUT.ckpt.npz``
    (or ``checkpoint_path``) holds a checkpoint: after an interruption the same call resumes
    from it, and it is removed once the posterior is written.
    """
    from valuewalk.core.checkpoints import held_lock
    from valuewalk.core.results import save_posterior

    checkpoint = checkpoint_path or f"{out_path}.ckpt.npz"
    with held_lock(out_path):
        posterior = run_method(method, mdp, demos, configs, log_prior, checkpoint)
        save_posterior(out_path, posterior)
        with contextlib.suppress(FileNotFoundError):
            os.remove(checkpoint)
    return posterior

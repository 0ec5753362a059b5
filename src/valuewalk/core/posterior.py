"""What ``vw.tabular.sample`` and ``vw.continuous.sample`` return: one :class:`Posterior` type.

A :class:`Posterior` holds the run's ArviZ InferenceData (what its posterior file holds, see
:mod:`valuewalk.core.results`) and, for continuous ValueWalk, the run's in-memory model (the
Q-model, its parameters' draws and whitening) that the apprentice acts with. Functions that read
a posterior (``vw.diagnose``, the active queries, the reward GP) take a :class:`Posterior` or the
InferenceData of a posterior file alike (:func:`inference_data_of`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Posterior", "inference_data_of"]


@dataclass(frozen=True)
class Posterior:
    """One run's posterior.

    ``inference_data``: ``posterior`` (``reward [chain, draw, ...]`` always, the method's own
    draws beside it), ``sample_stats``, and where the method has them ``observed_data`` and
    ``log_likelihood``; ``posterior.attrs`` the run's record (``method``, ``configuration``,
    ``seed``, times, and for an MCMC run ``converged``, ``max_rhat``, ``min_ess``).
    ``run``: the domain's in-memory run (continuous ValueWalk: its
    :class:`~valuewalk.continuous.valuewalk.ContinuousRun`; None for the tabular methods).
    """

    inference_data: Any
    run: Any = field(default=None, repr=False, compare=False)

    @property
    def attrs(self) -> dict:
        return self.inference_data.posterior.attrs

    @property
    def method(self) -> str:
        return str(self.attrs["method"])

    @property
    def converged(self) -> bool | None:
        """The convergence rule's verdict on the monitored rewards; None where the method has
        no chains to judge (AVRIL's variational fit)."""
        value = self.attrs.get("converged")
        return None if value is None else bool(value)

    @property
    def max_rhat(self) -> float | None:
        value = self.attrs.get("max_rhat")
        return None if value is None else float(value)

    @property
    def min_ess(self) -> float | None:
        value = self.attrs.get("min_ess")
        return None if value is None else float(value)

    def draws(self, name: str = "reward") -> np.ndarray:
        """The draws of ``name`` as an array ``[chain, draw, ...]``."""
        return self.inference_data.posterior[name].values

    def save(self, path: str | os.PathLike) -> None:
        """Write the posterior file (ArviZ netCDF, atomically)."""
        from valuewalk.core.results import save_posterior

        save_posterior(path, self.inference_data)

    def __repr__(self) -> str:
        sizes = self.inference_data.posterior.sizes
        verdict = ("no convergence rule" if self.converged is None else
                   f"{'converged' if self.converged else 'NOT CONVERGED'}, "
                   f"max R-hat {self.max_rhat:.3f}, min ESS {self.min_ess:.0f}")
        return (f"Posterior({self.method}, {sizes['chain']} chains x {sizes['draw']} draws, "
                f"{verdict})")


def inference_data_of(posterior) -> Any:
    """The InferenceData of a :class:`Posterior`, or ``posterior`` itself (an InferenceData)."""
    return posterior.inference_data if isinstance(posterior, Posterior) else posterior

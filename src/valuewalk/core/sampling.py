"""The one sampling path: a model, its data, a sampler, chains -> draws and per-draw values.

Every MCMC sampler of the library goes through :func:`infer`: tabular ValueWalk in all its
modes, the joint posterior with Bayesian dynamics, PolicyWalk, PolicyWalk-HMC and continuous
ValueWalk. :func:`infer` takes a :class:`~valuewalk.core.model.Model` and its data (a pytree
of arrays, an argument of every compiled program, so runs of one model on data of one shape
compile once), builds the kernel by the sampler config's type from
:data:`~valuewalk.core.kernels.KERNELS` (or a model's own sampler's ``kernel_on``:
PolicyWalk's, elliptical slice's), runs the driver with the convergence rule on the monitored
values, and computes the per-draw values once. Each layer then writes its posterior file from
the result (both tabular and continuous use :func:`valuewalk.core.results.inference_data`).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.core.chain_map import FixedKernel
from valuewalk.core.driver import ChainConfig, ChainRun, run_chains
from valuewalk.core.kernels import Kernel, kernel_for
from valuewalk.core.model import KernelOf, Model, jit_with
from valuewalk.core.precision import require_x64

__all__ = ["Sampled", "infer", "kernel_for", "over_draws", "per_draw", "model_values"]


class Sampled(NamedTuple):
    """What :func:`infer` gives: the driver's run (``run.monitored``: the monitored values
    ``[C, N, ...]``), the derived values by name ``[C, N, ...]``, and the kernel."""

    run: ChainRun
    values: dict[str, np.ndarray]
    kernel: Kernel


PER_DRAW_BATCH = 256


def over_draws(fn: Callable[[Any], Any], positions) -> np.ndarray | dict:
    """``fn`` (compiled, over ``[C, B, ...]`` positions) over ``positions [C, N, ...]`` (an
    array, or a pytree of arrays that share ``[C, N]``), up to ``PER_DRAW_BATCH`` draws at a
    time (the last batch padded to the same shape), so that a value with large intermediates
    (a Q-network at thousands of pairs) never holds them for every draw at once."""
    positions = jax.tree.map(jnp.asarray, positions)
    count = jax.tree.leaves(positions)[0].shape[1]
    if count <= PER_DRAW_BATCH:
        return jax.tree.map(np.asarray, fn(positions))
    parts = []
    for first in range(0, count, PER_DRAW_BATCH):
        size = min(PER_DRAW_BATCH, count - first)

        def window(leaf, first=first, size=size):
            part = leaf[:, first:first + size]
            if size == PER_DRAW_BATCH:
                return part
            return jnp.concatenate([part, jnp.repeat(part[:, -1:], PER_DRAW_BATCH - size,
                                                     axis=1)], axis=1)

        parts.append(jax.tree.map(lambda leaf, size=size: np.asarray(leaf)[:, :size],
                                  fn(jax.tree.map(window, positions))))
    return jax.tree.map(lambda *leaves: np.concatenate(leaves, axis=1), *parts)


def per_draw(fn: Callable) -> Callable[[np.ndarray], np.ndarray]:
    """``fn`` of one position, over positions ``[C, N, ...]`` (:func:`over_draws`), jitted as
    it is: a closure's arrays are compiled into its program. Models give their values through
    :func:`model_values` instead, compiled once per model and shape."""
    mapped = jax.jit(jax.vmap(jax.vmap(fn)))
    return lambda positions: over_draws(mapped, positions)


def _model_values(positions, data, *, model, names):
    def one(position):
        values = model.values(position, data)
        return {name: values[name] for name in names}

    return jax.vmap(jax.vmap(one))(positions)


def model_values(model: Model, data, positions, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The values ``names`` of ``model`` at ``positions [C, N, ...]``, ``[C, N, ...]`` each:
    one compiled program per model, names and shapes, the data an argument."""
    values = jit_with(_model_values, model=model, names=names)
    return over_draws(lambda batch: values(batch, data), positions)


def infer(model: Model, data, initial_positions, sampler: Any, chains: ChainConfig,
          fingerprint: str, checkpoint_path: str | os.PathLike | None = None,
          split_vmapped_chains: bool = False, derived: tuple[str, ...] = (),
          initial_parameters: Any = None) -> Sampled:
    """Draw ``chains`` of ``model`` on ``data`` with ``sampler`` (a kernel config, e.g.
    :class:`~valuewalk.core.kernels.configs.NUTSConfig`, or a model's own kernel) from
    ``initial_positions [C, D]`` until ``chains``' rule (:class:`~valuewalk.core.driver.
    ChainConfig`) says stop, resumable from ``checkpoint_path`` (``fingerprint``: a digest of
    the data and model; a checkpoint of another is refused). The convergence rule is checked
    on ``model.values(...)[model.monitored]``; ``derived`` names the further values computed
    of every draw (``Sampled.values``). Every compiled program takes ``data`` as an argument:
    a second call with an equal model and sampler on data of the same shapes compiles
    nothing. ``initial_parameters``: a warm start's sampler parameters per chain
    (:func:`~valuewalk.core.driver.run_chains`)."""
    require_x64()
    if isinstance(sampler, Kernel):
        kernel_of = FixedKernel(sampler)
        kernel = sampler
    else:
        kernel_of = KernelOf(sampler, model)
        kernel = kernel_of(data)
    monitored = (model.monitored,)

    def monitor(draws):
        return model_values(model, data, draws["position"], monitored)[model.monitored]

    run = run_chains(kernel_of, initial_positions, chains, checkpoint_path=checkpoint_path,
                     fingerprint=fingerprint, monitor=monitor,
                     split_vmapped_chains=split_vmapped_chains, data=data,
                     initial_parameters=initial_parameters)
    values = (model_values(model, data, run.draws["position"], tuple(derived)) if derived
              else {})
    return Sampled(run, values, kernel)

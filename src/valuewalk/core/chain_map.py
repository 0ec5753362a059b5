"""Functions of one chain over all of a run's chains, compiled once per kernel and shape, with
the target's data as an argument; and the chains' random keys.

The driver never jits a closure over a target's arrays. A run's kernel comes from a *kernel
builder*: a hashable callable ``kernel_of(data) -> Kernel`` (:class:`KernelOf` builds a
registered sampler on a :class:`~valuewalk.core.model.Model`'s density; :class:`FixedKernel`
wraps a kernel that holds its own target). :func:`over_chains` calls it inside the compiled
function, on the traced ``data``, so the data enter the program as arguments (as NumPyro's
``MCMC(jit_model_args=True)``), and ``jax.jit``'s own cache, keyed on the static builder (by
equality) and on the arguments' shapes, gives two runs of equal builders on data of one shape
one compiled program (:func:`valuewalk.core.model.jit_with`, which keeps the most recent
ones).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.core.kernels import Kernel
from valuewalk.core.model import jit_with

__all__ = ["FixedKernel", "over_chains", "chain_keys"]


@dataclass(frozen=True, eq=False)
class FixedKernel:
    """The builder of a kernel that holds its own target (its density closes over its arrays;
    PolicyWalk's, a test's): it ignores the data. Equal to the builders of the same kernel
    object only, so runs of one kernel share their programs and other kernels compile their
    own."""

    kernel: Kernel

    def __call__(self, data) -> Kernel:
        return self.kernel

    def __eq__(self, other) -> bool:
        return isinstance(other, FixedKernel) and other.kernel is self.kernel

    def __hash__(self) -> int:
        return id(self.kernel)


def _mapped(kernel_of: Callable, body: Callable, extra: Any, shared: int, chain_map: str,
            devices: tuple):
    """``body(kernel, extra, *per_chain, *common)`` of one chain over the chains; the function
    returned takes ``(*per_chain, *common, data)``."""

    def on_one_device(*args):
        *args, data = args
        kernel = kernel_of(data)
        split = len(args) - shared
        per_chain, common = tuple(args[:split]), tuple(args[split:])

        def one(*xs):
            return body(kernel, extra, *xs, *common)

        if chain_map == "sequential":
            return jax.lax.map(lambda xs: one(*xs), per_chain)
        return jax.vmap(one)(*per_chain)

    if len(devices) <= 1:
        return on_one_device
    mesh = jax.sharding.Mesh(np.asarray(devices), ("chains",))
    chains, common = jax.sharding.PartitionSpec("chains"), jax.sharding.PartitionSpec()

    def split_over_devices(*args):
        specs = (chains,) * (len(args) - shared - 1) + (common,) * (shared + 1)
        return jax.shard_map(on_one_device, mesh=mesh, in_specs=specs, out_specs=chains,
                             check_vma=False)(*args)

    return split_over_devices


def _over_chains(*args, kernel_of, body, extra, shared, chain_map, devices):
    return _mapped(kernel_of, body, extra, shared, chain_map, devices)(*args)


def over_chains(kernel_of: Callable, body: Callable, *, chain_map: str, devices=(),
                shared: int = 0, extra: Any = None) -> Callable:
    """``body(kernel, extra, *per_chain, *common)`` over the chains, compiled: the returned
    function takes ``(*per_chain, *common, data)``, the leading axis of each per-chain
    argument the chain's, the last ``shared`` arguments and ``data`` common to all chains.
    ``kernel = kernel_of(data)`` inside the compiled program. ``vmap``, or one chain after
    another (``lax.map``) where ``chain_map`` is ``"sequential"``; over several ``devices``
    the chains are split evenly (``shard_map``; :mod:`valuewalk.core.devices`).

    ``kernel_of``, ``body`` and ``extra`` are static: hashable, and equal exactly when they
    compute the same function (module-level functions, frozen dataclasses of settings)."""
    return jit_with(_over_chains, kernel_of=kernel_of, body=body, extra=extra, shared=shared,
                    chain_map=chain_map, devices=tuple(devices))


def chain_keys(base_key, first: int, count: int, num_chains: int):
    """``[C, count]`` keys of draws ``first .. first + count - 1``: draw ``i`` of chain ``c``
    uses ``split(fold_in(base_key, i), C)[c]``."""
    draw_keys = jax.vmap(lambda i: jax.random.fold_in(base_key, i))(
        jnp.arange(first, first + count))
    return jnp.swapaxes(jax.vmap(lambda k: jax.random.split(k, num_chains))(draw_keys), 0, 1)

"""A model as the sampler sees it: pure functions of a position and the data, the data an argument.

A :class:`Model` is a hashable value (a frozen dataclass of its settings and sizes) whose
methods are pure functions of ``(position, data)``; ``data`` is a pytree of arrays (the
demonstrations' counts, the MDP's successor lists, a whitening's factor). Two equal models
compute the same functions, so the programs compiled for one serve the other on any data of
the same shapes: the driver jits its chunk as ``chunk(states, keys, parameters, data)`` with
the model (through its kernel builder, :class:`KernelOf`) static, and ``jax.jit``'s own cache
does the rest. Nothing is keyed on a printed program.

Rules for a model:

* equality and hashing say which models compute the same functions: every setting the
  functions read and that is not in ``data`` is a field (a frozen dataclass gives both);
  an object that cannot be compared by value (a host factorisation, a user's callable) is a
  field compared by identity, so a model holding one compiles its own programs;
* its methods read arrays only from ``data`` (never from a closure), and decide nothing in
  Python on their values (a branch on a value is a setting, a field);
* ``values(position, data)`` gives every per-draw quantity by name, ``monitored`` names the
  one whose convergence counts (the rewards).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from valuewalk.core.kernels import Kernel, kernel_for

__all__ = ["Model", "KernelOf", "ByIdentity", "jit_with", "bounded_jit", "MAX_JITTED_FUNCTIONS"]

MAX_JITTED_FUNCTIONS = 64


def bounded_jit(max_functions: int) -> Callable:
    """A ``jit_with`` that keeps the most recent ``max_functions`` jitted functions."""

    @functools.lru_cache(maxsize=max_functions)
    def jit_with(fn: Callable, **static) -> Callable:
        """``jax.jit`` of ``fn(*args, **static)``, one per ``fn`` and ``static`` values (equal
        static values, equal function, so ``jax.jit``'s cache serves a second call with
        arguments of the same shapes without compiling).

        The most recent ``max_functions`` are kept; an older one is dropped with its compiled
        programs. Each program holds its own memory maps (about 800 for a tabular run's
        programs), so a long process that kept every model's (a test suite, a sweep) would
        reach the kernel's limit on maps (``vm.max_map_count``, 65,530) and crash within about
        80 runs. This keys on the static values, never on a program's text."""
        import jax

        return jax.jit(functools.partial(fn, **static))

    return jit_with


jit_with = bounded_jit(MAX_JITTED_FUNCTIONS)


@dataclass(frozen=True, eq=False)
class ByIdentity:
    """A user's callable as a model's field: called as it is, equal only to itself (whatever
    its own ``__eq__`` and ``__hash__``, so an unhashable callable object can be a field)."""

    fn: Callable

    def __call__(self, *args, **kwargs):
        return self.fn(*args, **kwargs)


@runtime_checkable
class Model(Protocol):
    """What :func:`valuewalk.core.sampling.infer` needs of a model (module docstring)."""

    monitored: str

    def logdensity(self, position, data):
        """Position ``[D]`` -> scalar log density, up to a constant."""

    def values(self, position, data) -> dict[str, Any]:
        """Position ``[D]`` -> the per-draw quantities by name (``monitored`` among them)."""

    def kernel_options(self, data) -> dict[str, Callable | None]:
        """Keyword arguments of the kernel builder beyond the density (NUTS: a guide density,
        a per-draw correction, an integrator), as functions of the position."""


@dataclass(frozen=True)
class KernelOf:
    """The kernel builder of a sampler config on a model: ``KernelOf(sampler, model)(data)``
    is the registered kernel of ``sampler`` (:data:`valuewalk.core.kernels.KERNELS`) on
    ``model.logdensity(., data)`` and ``model.kernel_options(data)``, or, for a model's own
    sampler (a config with ``kernel_on(model, data) -> Kernel``, such as PolicyWalk's, whose
    chain carries a solved MDP), that kernel. Hashable and equal by value, so equal models and
    configs share compiled programs."""

    sampler: Any
    model: Model

    def __call__(self, data) -> Kernel:
        model = self.model
        kernel_on = getattr(self.sampler, "kernel_on", None)
        if kernel_on is not None:
            return kernel_on(model, data)

        def logdensity(position):
            return model.logdensity(position, data)

        return kernel_for(self.sampler, logdensity, **model.kernel_options(data))

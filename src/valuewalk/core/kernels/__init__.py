"""Samplers in the one shape the driver runs (:mod:`valuewalk.core.driver`), and their registry.

A kernel is a :class:`Kernel`: pure functions of one chain, in the shape BlackJAX uses
(``init``, ``step``, a State and an Info NamedTuple), plus an optional warmup that tunes the
step's parameters: a :class:`Tuning` (init/step/final, which the driver runs a chunk at a time,
with progress, a checkpoint and the time budget between chunks), or one function that runs the
whole warmup in one compiled call (for tuners, like BlackJAX's MAMS and MCLMC ones, that are
not built from steps). The driver maps them over chains, records ``position(state)`` and every Info
field by name, and checkpoints the states.

``KERNELS`` maps the name of each sampler that takes any log density to its config class
(:mod:`valuewalk.core.kernels.configs`), which carries the name and ``build(logdensity_fn,
**options) -> Kernel``; it is the only table of samplers (the CLI's ``--sampler`` choices, the
jobs and :func:`kernel_for` read it). Adding one is a config class
with a ``name`` and a ``build``, entered with :func:`register_kernel`. Model-specific chains
(PolicyWalk, whose state carries a solved MDP) are kernels too and run through the same
driver, but are built by their own module, since they take an MDP rather than a density.

This module imports nothing heavy, so the CLI can read the registry before loading JAX.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

__all__ = [
    "KERNELS", "Tuning", "Kernel", "host_tick", "register_kernel", "sampler_config",
    "kernel_for", "build_kernel",
]

class Tuning(NamedTuple):
    """A tuning warmup of ``num_steps`` iterations as pure functions of one chain.

    Attributes
    ----------
    init : position -> tuning state (a pytree of arrays, checkpointed between chunks).
    step : (rng_key, tuning state, step_index) -> tuning state; iteration ``step_index`` of
        ``0 .. num_steps - 1`` (schedules depend on it).
    final : tuning state -> (position, parameters). Called after the last iteration, or after
        fewer where the time budget ends the warmup (then the parameters are those tuned so
        far).
    parameters, adapt : optional, both or neither: ``step`` in two parts, so that the warmup
        runs the kernel's own ``step``, compiled once for warmup and sampling alike.
        ``parameters``: tuning state -> (chain state, parameters) the iteration steps from;
        ``adapt``: (tuning state, chain state after the kernel's ``step`` with the
        iteration's key, that step's info, step_index) -> tuning state. Together they must
        compute what ``step`` computes.
    start_from : optional, (position, parameters) -> tuning state: a warmup that starts from
        parameters an earlier run tuned (a warm start) and re-tunes what can move with the
        target's data (NUTS: the step size, by dual averaging from the given one, over all
        ``num_steps`` iterations; the mass matrix kept), for the same ``step`` and ``final``.
    """

    init: Callable[[Any], Any]
    step: Callable[[Any, Any, Any], Any]
    final: Callable[[Any], tuple[Any, Any]]
    parameters: Callable[[Any], tuple[Any, Any]] | None = None
    adapt: Callable[[Any, Any, Any, Any], Any] | None = None
    start_from: Callable[[Any, Any], Any] | None = None


class Kernel(NamedTuple):
    """A sampler as the driver runs it; every function acts on one chain.

    Attributes
    ----------
    name : the kernel's name (enters checkpoint keys).
    settings : everything besides the target that changes the draws (checkpoint keys).
    init : (position, rng_key) -> state; the driver gives each chain its own key (kernels
        whose state is a function of the position alone ignore it).
    step : (rng_key, state, parameters) -> (state, info), info a NamedTuple of arrays.
    position : state -> the array recorded as ``position`` at every draw.
    warmup : (rng_key, position, num_steps, tick) -> (position, parameters), or None: a tuning
        warmup in one compiled call. ``tick`` is a host function to call once per warmup step
        (``jax.debug.callback(tick)``) for live progress, or None when no progress is shown:
        then the compiled warmup holds no host callback (which also lets JAX's persistent
        compilation cache keep it). With neither ``warmup`` nor ``tuning`` the driver runs
        ``num_warmup`` discarded steps of ``step`` with ``default_parameters``.
    default_parameters : position -> parameters, used without warmup.
    tuning : num_steps -> :class:`Tuning`, or None: a tuning warmup the driver runs a chunk
        at a time (used instead of ``warmup`` where both are given).
    chain_map : ``"vmap"`` (default) or ``"sequential"`` (``lax.map``: for chains whose step
        branches, where ``vmap`` turns every branch into work for all chains).
    """

    name: str
    settings: dict
    init: Callable[[Any, Any], Any]
    step: Callable[[Any, Any, Any], tuple[Any, Any]]
    position: Callable[[Any], Any]
    warmup: Callable[[Any, Any, int, Callable[[], None] | None], tuple[Any, Any]] | None
    default_parameters: Callable[[Any], Any]
    chain_map: str = "vmap"
    tuning: Callable[[int], Tuning] | None = None


def host_tick(tick: Callable[[], None] | None) -> Callable[[], None]:
    """A function to call inside compiled code that calls ``tick`` on the host each time it
    runs (``jax.debug.callback``), or, for ``tick`` None, one that adds nothing to the program:
    a program holding a host callback is never taken from JAX's persistent compilation cache,
    so a warmup without progress must not compile one (see ``Kernel.warmup``)."""
    if tick is None:
        return lambda: None
    import jax

    return lambda: jax.debug.callback(tick)


def register_kernel(config_class: type) -> type:
    """Enter ``config_class`` (a frozen dataclass with a class attribute ``name`` and a method
    ``build(logdensity_fn, **options) -> Kernel``) in :data:`KERNELS` under its name; returns
    it, so it can decorate the class."""
    KERNELS[config_class.name] = config_class
    return config_class


def sampler_config(name: str, settings: Any = None) -> Any:
    """The settings of the registered sampler ``name``: ``settings`` (an instance of its
    config class) or, where None, the class's defaults. What the experiment configs and the
    CLI call with their ``sampler`` name."""
    from valuewalk.core.errors import InputError

    if name not in KERNELS:
        raise InputError(f"unknown sampler {name!r}; choose one of {', '.join(KERNELS)}",
                         field="sampler")
    if settings is None:
        return KERNELS[name]()
    if type(settings) is not KERNELS[name]:
        raise InputError(f"sampler {name} takes a {KERNELS[name].__name__}, got a "
                         f"{type(settings).__name__}", field="sampler")
    return settings


def kernel_for(sampler: Any, logdensity_fn: Callable, **options) -> Kernel:
    """The kernel of ``sampler``: a model's own :class:`Kernel` as it is, or the ``build`` of
    a config class in :data:`KERNELS` on ``logdensity_fn``."""
    from valuewalk.core.errors import InputError

    if isinstance(sampler, Kernel):
        return sampler
    if type(sampler) in KERNELS.values():
        return sampler.build(logdensity_fn, **options)
    raise InputError(f"no sampler takes a {type(sampler).__name__}; give one of "
                     + ", ".join(config.__name__ for config in KERNELS.values()))


def build_kernel(name: str, logdensity_fn: Callable, config: Any = None, **options) -> Kernel:
    """Build the registered kernel ``name`` on ``logdensity_fn`` (flat position -> scalar)."""
    from valuewalk.core.errors import InputError

    if name not in KERNELS:
        raise InputError(f"unknown sampler {name!r}; choose one of {', '.join(KERNELS)}")
    return (config or KERNELS[name]()).build(logdensity_fn, **options)


from valuewalk.core.kernels.configs import (  # noqa: E402
    DHMCConfig,
    MAMSConfig,
    MCLMCConfig,
    NUTSConfig,
)

# name -> config class; MCLMC is unadjusted, so biased (see valuewalk.core.kernels.mclmc)
KERNELS: dict[str, type] = {config.name: config for config in (NUTSConfig, MAMSConfig,
                                                                MCLMCConfig, DHMCConfig)}

"""The sampler configs: one frozen dataclass per registered sampler, with its ``name`` and its
``build``; :data:`valuewalk.core.kernels.KERNELS` maps the names to these classes.

This module imports nothing heavy (no JAX, no BlackJAX), so the CLI can read the registry and
the configs' options before loading JAX; ``build`` imports the sampler's module.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

from valuewalk.core.errors import InputError
from valuewalk.core.options import option

if TYPE_CHECKING:
    from valuewalk.core.kernels import Kernel

__all__ = ["RegisteredSampler", "NUTSConfig", "MAMSConfig", "MCLMCConfig", "DHMCConfig"]


class RegisteredSampler:
    """What a sampler config carries besides its settings: its ``name`` and ``build``, which
    by default calls ``build_kernel(logdensity_fn, config, **options)`` of the module
    ``valuewalk.core.kernels.NAME`` (imported on first use: it loads JAX). A sampler defined
    elsewhere overrides ``build``."""

    name: ClassVar[str]
    # gradient evaluations of the log density per recorded integration step (``n_steps``):
    # leapfrog reuses its last gradient, the MCLMC integrators take two
    gradients_per_step: ClassVar[int] = 1

    def build(self, logdensity_fn: Callable, **options) -> Kernel:
        """The kernel on ``logdensity_fn`` (flat position -> scalar); ``options``: the
        sampler's keyword arguments beyond the density."""
        import importlib

        module = importlib.import_module(f"valuewalk.core.kernels.{self.name}")
        return module.build_kernel(logdensity_fn, self, **options)


@dataclass(frozen=True)
class NUTSConfig(RegisteredSampler):
    """NUTS settings.

    Attributes
    ----------
    dense_mass : adapt a dense mass matrix (default diagonal).
    max_tree_depth : maximum number of trajectory doublings (1023 leapfrog steps at 10).
    target_acceptance_rate : of the step-size adaptation.
    """

    name: ClassVar[str] = "nuts"

    dense_mass: bool = option(False, "mass matrix adapted in warmup",
                              choices={"diagonal": False, "dense": True})
    max_tree_depth: int = option(10, "NUTS maximum tree depth")
    target_acceptance_rate: float = option(0.8, "target acceptance rate of the step-size "
                                           "adaptation")

    def __post_init__(self) -> None:
        if int(self.max_tree_depth) < 1:
            raise InputError("max tree depth must be at least 1")
        if not 0 < self.target_acceptance_rate < 1:
            raise InputError("target acceptance rate must lie in (0, 1)")


@dataclass(frozen=True)
class MAMSConfig(RegisteredSampler):
    """MAMS settings; see :mod:`valuewalk.core.kernels.mams`.

    Attributes
    ----------
    target_acceptance_rate : of the step-size dual averaging.
    target_num_integration_steps : average integration steps per proposal during tuning.
    max_integration_steps : cap on the steps of one proposal.
    """

    name: ClassVar[str] = "mams"
    gradients_per_step: ClassVar[int] = 2

    target_acceptance_rate: float = option(0.9, "target acceptance rate of the MAMS tuner")
    target_num_integration_steps: float = option(
        32.0, "average integration steps per MAMS proposal the tuner calibrates at")
    max_integration_steps: int = option(1024, "cap on the integration steps of one proposal",
                                        cli=False)

    def __post_init__(self) -> None:
        if not 0 < self.target_acceptance_rate < 1:
            raise InputError("MAMS target acceptance rate must lie in (0, 1)")
        if not 1.1 < self.target_num_integration_steps <= self.max_integration_steps:
            raise InputError(f"MAMS integration steps must lie in (1.1, "
                             f"{self.max_integration_steps}], got "
                             f"{self.target_num_integration_steps}")


@dataclass(frozen=True)
class MCLMCConfig(RegisteredSampler):
    """Unadjusted MCLMC settings; see :mod:`valuewalk.core.kernels.mclmc`.

    Attributes
    ----------
    desired_energy_variance : target variance of the energy error per dimension (BlackJAX's
        ``desired_energy_var``, whose default is 5e-4); smaller is less biased and, per
        integrator step, slower. The default 1e-4 is where the bias on CartPole's reward
        marginals was measured negligible (``benchmarks/RESULTS.md``, "mclmc bias").
    tuning_steps_per_warmup : tuning integrator steps per warmup iteration.
    max_steps_per_draw : cap on the integrator steps between recorded draws.
    """

    name: ClassVar[str] = "mclmc"
    gradients_per_step: ClassVar[int] = 2

    desired_energy_variance: float = option(
        1e-4, "energy error variance per dimension the unadjusted MCLMC tuner aims at "
        "(BlackJAX's default is 5e-4; 1e-4 is where the bias was measured negligible)")
    tuning_steps_per_warmup: int = option(32, "tuning steps per warmup iteration", cli=False)
    max_steps_per_draw: int = option(1024, "cap on integrator steps per draw", cli=False)

    def __post_init__(self) -> None:
        if not 0 < self.desired_energy_variance < 1:
            raise InputError("MCLMC energy variance must lie in (0, 1), got "
                             f"{self.desired_energy_variance}")
        if int(self.tuning_steps_per_warmup) < 1 or int(self.max_steps_per_draw) < 1:
            raise InputError("MCLMC step counts must be at least 1")


@dataclass(frozen=True)
class DHMCConfig(RegisteredSampler):
    """Discontinuous HMC settings; see :mod:`valuewalk.core.kernels.dhmc`.

    Attributes
    ----------
    path_length : how far a trajectory moves each coordinate, in units of its scale (the
        number of integration steps is about ``path_length / step_size``).
    target_acceptance_rate : the share of coordinate moves taken (not flipped) the step-size
        adaptation aims at.
    max_steps : cap on the integration steps of one draw (each costs D density evaluations).
    """

    name: ClassVar[str] = "dhmc"
    gradients_per_step: ClassVar[int] = 0  # values only: a step is D density evaluations

    path_length: float = option(2.0, "DHMC: how far a trajectory moves each coordinate, in "
                                "units of its adapted scale")
    target_acceptance_rate: float = option(0.7, "DHMC: share of coordinate moves taken that "
                                           "the step-size adaptation aims at")
    max_steps: int = option(256, "DHMC: cap on the integration steps of one draw", cli=False)

    def __post_init__(self) -> None:
        if not self.path_length > 0:
            raise InputError(f"DHMC path length must be positive, got {self.path_length}")
        if not 0 < self.target_acceptance_rate < 1:
            raise InputError("DHMC target acceptance rate must lie in (0, 1)")
        if int(self.max_steps) < 1:
            raise InputError("DHMC max steps must be at least 1")

"""ValueWalkConfig: the tabular sampler's settings, their checks, and the ``auto`` choices
resolved for an MDP by size (the thresholds are fields, their defaults measured in
``benchmarks/RESULTS.md``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np

from valuewalk.core.errors import InputError
from valuewalk.core.options import option
from valuewalk.tabular.mdp import TabularMDP
from valuewalk.tabular.mdp.banded import BlockLayout, block_layout
from valuewalk.tabular.mdp.determinant import DETERMINANTS

__all__ = [
    "POLICIES", "DENSE_DETERMINANT_MAX_STATES", "BANDED_MIN_STATES", "BANDED_MAX_BLOCK_FRACTION",
    "PRECONDITIONERS", "SURROGATES", "SURROGATE_TEMPERATURES", "SOFT_DETERMINANT_MIN_STATES",
    "CORRECTIONS", "REFRACTION_MAX_STATES", "BANDED_JUMP_MIN_STATES", "REFRACTION_AUTO_MAX_STATES",
    "DENSE_WHITENING_MAX_DIMENSION", "require_choice", "require_positive", "ValueWalkConfig",
    "Resolved", "resolve",
]

POLICIES = ("hard", "soft")
DENSE_DETERMINANT_MAX_STATES = 300  # dense LU vs host sparse LU (RESULTS.md, "determinant")
BANDED_MIN_STATES = 100  # blocks vs dense LU (RESULTS.md, "determinant")
BANDED_MAX_BLOCK_FRACTION = 0.25  # block size / states beyond which blocks lose to a dense LU
PRECONDITIONERS = ("laplace", "policy")
SURROGATES = ("auto", "self-loop", "soft-determinant", "none")
SURROGATE_TEMPERATURES = {"self-loop": 2.0, "soft-determinant": 5.0}  # RESULTS.md, "Exact target"
SOFT_DETERMINANT_MIN_STATES = 100  # auto's threshold (RESULTS.md, "convergence")
CORRECTIONS = ("auto", "trajectory", "draw", "refraction")
REFRACTION_MAX_STATES = 1000  # its cache is a dense S x S inverse per chain
# above it refraction keeps the banded cache where the determinant is banded (RESULTS.md,
# "boundary cost": there a boundary costs less than with the dense inverse)
BANDED_JUMP_MIN_STATES = DENSE_DETERMINANT_MAX_STATES
REFRACTION_AUTO_MAX_STATES = DENSE_DETERMINANT_MAX_STATES  # RESULTS.md: "convergence", "scaling"
DENSE_WHITENING_MAX_DIMENSION = 1024


def require_choice(field: str, value, choices) -> None:
    """A one-line error naming ``field`` unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise InputError(f"{field} must be one of {', '.join(map(str, choices))}, "
                         f"got {value!r}", field)


def require_positive(field: str, value: float | None) -> None:
    """A one-line error naming ``field`` unless ``value`` is None or positive and finite."""
    if value is not None and not (np.isfinite(value) and value > 0):
        raise InputError(f"{field} must be positive and finite, got {value}", field)


@dataclass(frozen=True)
class ValueWalkConfig:
    """ValueWalk's own options (the model is a :class:`~valuewalk.tabular.model.ModelConfig`).

    Attributes
    ----------
    policy : ``"hard"`` (greedy argmax, exact) or ``"soft"`` (softmax with ``policy_temperature``).
    policy_temperature : beta of the soft policy ``softmax(beta Q(s, .))`` (default 10). The
        authors' code uses ``softmax(beta P V)``; with state rewards ``Q = R + gamma P V``, so
        their beta is this option's ``beta / gamma``.
    jacobian : include ``log|det(I - diag(c) P_pi)|`` (needed for the exact posterior). With
        the soft policy this is the paper's term ``log|det(I - diag(c) P_soft)|``, which is not
        the log Jacobian of the soft inverse Bellman map: that one has a further term from the
        policy's dependence on V. The option computes the paper's term.
    surrogate : exact target only: the smooth approximation of the log Jacobian that the
        density NUTS moves on includes (the exact weighting removes it again, so the target is
        the same whatever the surrogate; only the guide's force field changes), under a softmax
        policy of inverse temperature ``surrogate_temperature``. ``self-loop`` (``O(S A)``: the
        self-loop terms ``sum_s log(1 - c(s) P_soft(s|s))``, the determinant of the diagonal),
        ``soft-determinant`` (``log|det(I - diag(c) P_soft)|`` itself, differentiated, by the
        chosen determinant: several times the cost per leapfrog step, better mixing per step),
        ``none``, or ``auto`` (the default, :meth:`surrogate_for`: ``soft-determinant`` from
        ``SOFT_DETERMINANT_MIN_STATES`` states on where the determinant is dense or banded,
        which converged on every seed where ``self-loop`` did not; ``self-loop`` on smaller
        MDPs, where both converged and it is cheaper, and where the determinant is the host's
        sparse LU, which has no gradient). Figures in ``benchmarks/RESULTS.md``, sections
        "convergence" and "tabular speed".
    surrogate_temperature : its inverse temperature; None: ``SURROGATE_TEMPERATURES`` of the
        surrogate (2 for ``self-loop``, 5 for ``soft-determinant``).
    surrogate_sharpness : instead of one temperature, ``b / spread(s)`` at each state, with
        ``spread(s)`` the sd of the state's action-value gaps under the whitening
        (:func:`logit_spread`), so that every state's surrogate is as smooth in the chain's
        coordinates. One temperature puts whitened curvatures of thousands into the guide from
        576 states on, where far states' gaps spread widely (``benchmarks/RESULTS.md``,
        section "guide curvature"). Not the default: it has not yet measured better per
        effective sample.
    guide_temperature : exact target only: the guide's inverse Bellman map (prior and
        likelihood) under ``softmax(guide_temperature Q)`` instead of the greedy max, which
        has kinks where the greedy action changes; the exact value is unchanged. Default:
        the greedy max.
    preconditioner : the fixed linear map from the chain's position to the chain variable:
        ``laplace`` whitens by the Cholesky factor of the negative Hessian of the smooth density
        at its MAP (likelihood and prior curvature; above ``DENSE_WHITENING_MAX_DIMENSION``
        dimensions, for state values, the same Hessian's banded Cholesky factor where its band
        is affordable (:mod:`valuewalk.tabular.inference.valuewalk.band_whitening`; built-in
        priors), else the MAP
        policy's Bellman operator by a sparse LU and the Laplace diagonal where that LU is
        affordable (:func:`bellman_factor_affordable`), else the Hessian's diagonal; see
        :func:`_whitening`); ``policy`` by the Bellman
        operator of the MAP's greedy policy, ``V = (I - diag(c) P_pi0)^-1 z`` (prior curvature
        only).
    correction : how the exact target's piecewise-constant Jacobian enters (see
        :mod:`valuewalk.core.kernels.nuts`): ``trajectory`` weights every point of every NUTS
        trajectory by the exact density; ``draw`` runs NUTS on the smooth guide and accepts
        each draw by a Metropolis step on the remainder (one determinant per draw, but the
        acceptance falls as the state space grows); ``refraction`` integrates the exact
        density itself, crossing each jump of the Jacobian at the greedy-policy boundary
        where it happens by refraction or reflection of the momentum
        (:mod:`valuewalk.core.kernels.refraction`; no surrogate, a rank-one determinant
        update a boundary: of a dense inverse, up to ``REFRACTION_MAX_STATES`` states, or with
        the ``banded`` determinant of a block factor and the rows changed since,
        :mod:`valuewalk.tabular.inference.valuewalk.jumps`); ``auto`` (the default,
        :meth:`correction_for`): ``refraction`` up to ``REFRACTION_AUTO_MAX_STATES`` states
        unless a guide option is given, else ``trajectory``. Figures in
        ``benchmarks/RESULTS.md``, section "convergence".
    determinant : how ``log|det(I - diag(c) P_pi)|`` is computed: ``dense`` (``slogdet`` in
        JAX), ``banded`` (block-tridiagonal elimination in JAX after a bandwidth-reducing
        ordering, :mod:`valuewalk.tabular.mdp.banded`), ``sparse`` (SuperLU on the host,
        :mod:`valuewalk.tabular.mdp.determinant`; hard policy only), or ``auto`` (the default,
        :meth:`determinant_for`). The value is the same either way (to rounding). The soft
        policy's differentiated term uses ``banded`` where chosen, else ``dense``.
    """

    policy: Literal["hard", "soft"] = option(
        "hard", "policy in the inverse Bellman map: hard argmax (exact) or softmax (the paper's "
        "cheaper variant)", choices=POLICIES)
    policy_temperature: float = option(10.0, "inverse temperature beta of the soft policy")
    jacobian: bool = option(
        True, "drop log|det(I - gamma P_pi)| (approximate; the exact posterior needs it)")
    surrogate: str = option(
        "auto", "smooth Jacobian surrogate of the exact target's guide: the self-loop "
        "terms (cheap), the soft policy's log determinant (costlier per step, mixes better per "
        "step), none, or auto (soft-determinant from "
        f"{SOFT_DETERMINANT_MIN_STATES} states on unless the determinant is the sparse LU, "
        "else self-loop)", choices=SURROGATES)
    surrogate_temperature: float | None = option(
        None, "inverse temperature of the surrogate's softmax policy (default: 2 for "
        "self-loop, 5 for soft-determinant)")
    surrogate_sharpness: float | None = option(
        None, "per-state inverse temperature of the surrogate's softmax: this number over the "
        "state's spread of action-value gaps under the whitening (Laplace), so the surrogate "
        "is as smooth at every state in the chain's coordinates; default: one temperature, "
        "--surrogate-temperature")
    guide_temperature: float | None = option(
        None, "exact target: inverse temperature of a softmax policy that replaces the greedy "
        "max in the guide's inverse Bellman map, smoothing the guide's kinks (the exact "
        "weighting removes it again); default: the greedy max")
    preconditioner: Literal["laplace", "policy"] = option(
        "laplace", "whitening of the chain: Laplace at the MAP, or the MAP policy's Bellman "
        "operator", choices=PRECONDITIONERS)
    correction: str = option(
        "auto", "exact target: weight every trajectory point by the exact density, "
        "Metropolis-correct each draw, cross each jump of the Jacobian exactly by "
        "refraction at the greedy-policy boundaries, or auto (refraction up to "
        f"{REFRACTION_AUTO_MAX_STATES} states unless a guide option is given, else "
        "trajectory)", choices=CORRECTIONS)
    determinant: str = option(
        "auto", "log determinant of the policy: dense LU in JAX, block-tridiagonal in JAX, "
        "sparse LU on the host (hard policy), or auto (banded where the MDP's bandwidth is "
        "small, else "
        f"dense up to {DENSE_DETERMINANT_MAX_STATES} states and sparse above)",
        choices=DETERMINANTS)
    # Size thresholds of the auto choices and of the whitening (defaults measured in
    # benchmarks/RESULTS.md; the library's, not the command line's).
    dense_determinant_max_states: int = option(
        DENSE_DETERMINANT_MAX_STATES, "auto determinant: dense LU up to this many states, "
        "sparse LU above (where not banded)", cli=False)
    banded_min_states: int = option(
        BANDED_MIN_STATES, "auto determinant: banded from this many states on", cli=False)
    banded_max_block_fraction: float = option(
        BANDED_MAX_BLOCK_FRACTION, "auto determinant: banded where the block size is at most "
        "this fraction of the states", cli=False)
    soft_determinant_min_states: int = option(
        SOFT_DETERMINANT_MIN_STATES, "auto surrogate: soft-determinant from this many states on",
        cli=False)
    refraction_auto_max_states: int = option(
        REFRACTION_AUTO_MAX_STATES, "auto correction: refraction up to this many states",
        cli=False)
    refraction_max_states: int = option(
        REFRACTION_MAX_STATES, "refraction without a banded determinant (a dense S x S inverse "
        "per chain) up to this many states", cli=False)
    banded_jump_min_states: int = option(
        BANDED_JUMP_MIN_STATES, "refraction keeps a banded factor instead of a dense inverse "
        "above this many states, where the determinant is banded", cli=False)
    dense_whitening_max_dimension: int = option(
        DENSE_WHITENING_MAX_DIMENSION, "Laplace whitening by a dense Cholesky factor up to this "
        "many dimensions (above: the Hessian's band, the Bellman operator or the diagonal)",
        cli=False)
    band_whitening: bool = option(
        True, "above dense_whitening_max_dimension, whiten by the Hessian's band where it is "
        "affordable (False: the Bellman operator or the diagonal)", cli=False)
    likelihood_rows: int = option(
        1, "the likelihood reads at least this many states' rows (a power of two, padded by "
        "zero counts): runs on growing data, an active loop's rounds, then share one "
        "compiled shape", cli=False)

    def __post_init__(self) -> None:
        for field, choices in (("policy", POLICIES), ("preconditioner", PRECONDITIONERS),
                               ("determinant", DETERMINANTS), ("surrogate", SURROGATES),
                               ("correction", CORRECTIONS)):
            require_choice(field, getattr(self, field), choices)
        for field in ("policy_temperature", "surrogate_temperature", "surrogate_sharpness",
                      "guide_temperature"):
            require_positive(field, getattr(self, field))
        if int(self.likelihood_rows) < 1:
            raise InputError(f"likelihood_rows must be at least 1, got {self.likelihood_rows}",
                             "likelihood_rows")
        if self.surrogate_sharpness is not None and self.surrogate_temperature is not None:
            raise InputError("give surrogate_temperature or surrogate_sharpness, not both")
        if self.correction != "refraction":
            return
        if self.surrogate not in ("auto", "none"):
            raise InputError("correction 'refraction' integrates the exact density and takes "
                             f"no surrogate (got surrogate {self.surrogate!r})")
        guide_fields = [field for field in ("guide_temperature", "surrogate_sharpness",
                                            "surrogate_temperature")
                        if getattr(self, field) is not None]
        if guide_fields:
            raise InputError("correction 'refraction' has no guide: leave "
                             f"{', '.join(guide_fields)} unset")

    def determinant_for(self, num_states: int, block_size: int | None = None) -> str:
        """``dense``, ``banded`` or ``sparse``: the determinant used at ``num_states`` states
        whose union pattern has ``block_size`` (:class:`~valuewalk.tabular.mdp.banded.BlockLayout`;
        None: not known). ``auto`` takes ``banded`` from ``BANDED_MIN_STATES`` states on where
        the block size is at most ``BANDED_MAX_BLOCK_FRACTION`` of the states, else ``dense``
        up to ``DENSE_DETERMINANT_MAX_STATES`` states and ``sparse`` above (the crossovers
        measured in ``benchmarks/RESULTS.md``, section "determinant")."""
        if self.determinant != "auto":
            return self.determinant
        if (block_size is not None and num_states >= self.banded_min_states
                and block_size <= self.banded_max_block_fraction * num_states):
            return "banded"
        return "dense" if num_states <= self.dense_determinant_max_states else "sparse"

    @property
    def has_guide_options(self) -> bool:
        """Whether an option of the guide (a surrogate other than auto, its temperature or
        sharpness, the guide temperature) was given: ``auto`` then keeps the guide."""
        return (self.surrogate != "auto" or self.surrogate_temperature is not None
                or self.surrogate_sharpness is not None or self.guide_temperature is not None)

    def correction_for(self, num_states: int) -> str:
        """``trajectory``, ``draw`` or ``refraction``: the correction used at ``num_states``
        states. ``auto`` takes ``refraction`` for the exact target up to
        ``REFRACTION_AUTO_MAX_STATES`` states (its dense inverse; measured against the guides in
        RESULTS.md, section "convergence") unless a guide option is given, else
        ``trajectory``."""
        if self.correction != "auto":
            return self.correction
        if (self.is_exact and not self.has_guide_options
                and num_states <= self.refraction_auto_max_states):
            return "refraction"
        return "trajectory"

    def surrogate_for(self, determinant: str, num_states: int) -> str:
        """``self-loop``, ``soft-determinant`` or ``none``: the surrogate used at ``num_states``
        states with the ``determinant`` that :meth:`determinant_for` chose. ``auto`` takes
        ``soft-determinant`` from ``SOFT_DETERMINANT_MIN_STATES`` states on where that
        determinant is ``dense`` or ``banded`` (differentiable in JAX), else ``self-loop``: below,
        both guides converged on every seed measured (9 and 36 states) and the self-loop one
        costs less per effective sample; with ``sparse`` a soft determinant would be a dense LU.
        (At 144 states only the soft-determinant guide converged on every seed; the threshold
        between 36 and 144 is not measured more finely.)"""
        if self.surrogate != "auto":
            return self.surrogate
        if self.correction_for(num_states) == "refraction":
            return "none"
        if determinant == "sparse" or num_states < self.soft_determinant_min_states:
            return "self-loop"
        return "soft-determinant"

    def determinant_layout(self, successor_indices: np.ndarray,
                           present: np.ndarray) -> tuple[str, BlockLayout | None]:
        """``(determinant, layout)`` for successor lists ``int [S, A, K]`` whose slots
        ``present`` (bool [S, A, K]) carry probability: the :meth:`determinant_for` choice
        and, for ``banded``, its block layout (None otherwise). Where the determinant must be
        differentiable (soft policy, Bayesian dynamics) ``sparse`` means the dense LU."""
        layout = None
        if self.jacobian and self.determinant in ("auto", "banded"):
            layout = block_layout(successor_indices, present)
        determinant = self.determinant_for(np.shape(successor_indices)[0],
                                           None if layout is None else layout.block_size)
        return determinant, layout if determinant == "banded" else None

    @property
    def temperature(self) -> float | None:
        return None if self.policy == "hard" else self.policy_temperature

    @property
    def is_exact(self) -> bool:
        return self.policy == "hard" and self.jacobian


class Resolved(NamedTuple):
    """The choices a config's ``auto`` settings take on one MDP.

    Attributes
    ----------
    determinant : ``dense``, ``banded`` or ``sparse``.
    layout : the block layout of ``banded`` (:class:`~valuewalk.tabular.mdp.banded.BlockLayout`),
        else None.
    surrogate : the guide's surrogate (``none`` for refraction and the approximate variants'
        targets that need none).
    correction : ``trajectory``, ``draw`` or ``refraction`` for the exact target, ``none``
        for the approximate variants.
    """

    determinant: str
    layout: BlockLayout | None
    surrogate: str
    correction: str


def resolve(config: ValueWalkConfig, mdp: TabularMDP) -> Resolved:
    """What ``config`` takes on ``mdp`` (its ``auto`` choices resolved by size and band), or a
    one-line error where the choices do not go together. Pure: the same config and MDP give
    the same choices."""
    indices, probabilities = mdp.successors
    determinant, layout = config.determinant_layout(indices, probabilities > 0)
    surrogate = config.surrogate_for(determinant, mdp.num_states)
    if config.is_exact and surrogate == "soft-determinant" and determinant == "sparse":
        raise InputError(f"surrogate 'soft-determinant' needs a banded or dense determinant, "
                         f"and this {mdp.num_states}-state MDP gets the sparse LU: use surrogate "
                         "'self-loop' or 'auto' (or determinant 'dense', an S x S LU per step)")
    correction = config.correction_for(mdp.num_states) if config.is_exact else "none"
    if (correction == "refraction" and layout is None
            and mdp.num_states > config.refraction_max_states):
        raise InputError(f"correction 'refraction' keeps a dense {mdp.num_states} x "
                         f"{mdp.num_states} inverse per chain without a banded determinant; "
                         f"it takes up to {config.refraction_max_states} states then (use "
                         "determinant 'banded' where the MDP's band is narrow, or correction "
                         "'trajectory')")
    return Resolved(determinant, layout, surrogate, correction)

"""Tabular ValueWalk log densities.

The chain variable is the state values ``V [S]`` (state rewards), Q-values ``Q [S, A]``
(state-action rewards) or transition values ``U [E]`` on the support entries (state-action-state
rewards, see :func:`valuewalk.tabular.bellman.reward_from_transition_values`); the reward follows
from the inverse Bellman map. NUTS moves over a
whitened position ``u`` of the same shape, related to the chain variable by a fixed linear map
(a fixed linear change of variables has a constant Jacobian, so the target is unchanged):

* ``laplace`` (default): ``V = V_map + L^-T u`` with ``L L^T`` the negative Hessian of the smooth
  density at its MAP, so that ``u`` is about standard normal near the MAP;
* ``policy``: ``V = (I - diag(c) P_pi0)^-1 z`` with pi0 the MAP's greedy policy, so that ``z = R``
  wherever the greedy policy is pi0 (for Q the same map by Woodbury).

Both remove the strong prior correlation of values (scales from sigma/(1+gamma) to
sigma/(1-gamma)) that makes NUTS crawl in raw value space; Laplace also whitens the likelihood.

Targets (see :class:`ValueWalkConfig`):

* exact (hard greedy policy + Jacobian): the induced draws of ``R`` follow
  ``p(R | D) ∝ p(R) prod_n softmax(alpha Q*_R(s_n, .))[a_n]`` exactly, the PolicyWalk posterior.
  The Jacobian ``log|det(I - diag(c) P_pi)|`` is piecewise constant in ``V``: its gradient is zero
  and its value jumps where the greedy policy changes. ``logdensity_fn`` returns the exact value
  with the gradient of a smooth guide (the target without the Jacobian, plus a smooth surrogate
  of it); see :mod:`valuewalk.core.kernels.nuts` for why NUTS stays exact.
* soft policy (``policy_temperature`` = beta) and/or no Jacobian: the paper's cheaper
  approximations; with the soft policy the Jacobian term ``log det(I - diag(c) P_soft)`` is
  smooth and differentiated.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize

from valuewalk.core.errors import InputError
from valuewalk.core.kernels.refraction import CellJump
from valuewalk.core.options import option
from valuewalk.tabular.band_whitening import (
    band_laplace_whitening,
    band_whitening_affordable,
    hessian_band_order,
)
from valuewalk.tabular.banded import BlockLayout, block_layout
from valuewalk.tabular.bellman import (
    SparseMDP,
    expected_next,
    log_abs_det_jacobian,
    policy_evaluation_matrix,
    reward_from_q_values,
    reward_from_state_values,
    reward_from_transition_values,
    support_entries,
)
from valuewalk.tabular.demos import Demonstrations
from valuewalk.tabular.determinant import DETERMINANTS, policy_log_abs_det_fn
from valuewalk.tabular.mdp import TabularMDP
from valuewalk.tabular.model import ModelConfig, boltzmann_log_likelihood_fn, log_prior_of
from valuewalk.tabular.priors import RewardLogPrior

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
# "boundary cost": a boundary costs 0.5-0.8x the dense inverse's at 576 states, 1.4-2.9x at 144)
BANDED_JUMP_MIN_STATES = DENSE_DETERMINANT_MAX_STATES
REFRACTION_AUTO_MAX_STATES = DENSE_DETERMINANT_MAX_STATES  # RESULTS.md: "convergence", "scaling"


def require_choice(field: str, value, choices) -> None:
    """A one-line error naming ``field`` unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise InputError(f"{field} must be one of {', '.join(map(str, choices))}, "
                         f"got {value!r}")


def require_positive(field: str, value: float | None) -> None:
    """A one-line error naming ``field`` unless ``value`` is None or positive and finite."""
    if value is not None and not (np.isfinite(value) and value > 0):
        raise InputError(f"{field.replace('_', ' ')} must be positive and finite, got {value}")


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
        is affordable (:mod:`valuewalk.tabular.band_whitening`; built-in priors), else the MAP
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
        :mod:`valuewalk.tabular.jumps`); ``auto`` (the default,
        :meth:`correction_for`): ``refraction`` up to ``REFRACTION_AUTO_MAX_STATES`` states
        unless a guide option is given, else ``trajectory``. Figures in
        ``benchmarks/RESULTS.md``, section "convergence".
    determinant : how ``log|det(I - diag(c) P_pi)|`` is computed: ``dense`` (``slogdet`` in
        JAX), ``banded`` (block-tridiagonal elimination in JAX after a bandwidth-reducing
        ordering, :mod:`valuewalk.tabular.banded`), ``sparse`` (SuperLU on the host,
        :mod:`valuewalk.tabular.determinant`; hard policy only), or ``auto`` (the default,
        :meth:`determinant_for`). The value is the same either way (to rounding). The soft
        policy's differentiated term uses ``banded`` where chosen, else ``dense``.
    """

    policy: Literal["hard", "soft"] = option(
        "hard", "policy in the inverse Bellman map: hard argmax (exact) or softmax (the paper's "
        "cheaper variant)", choices=POLICIES)
    policy_temperature: float = option(10.0, "inverse temperature beta of the soft policy")
    jacobian: bool = option(
        True, "drop log|det(I - gamma P_pi)| (approximate; the exact posterior needs it)",
        flag="--no-jacobian")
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

    def __post_init__(self) -> None:
        for field, choices in (("policy", POLICIES), ("preconditioner", PRECONDITIONERS),
                               ("determinant", DETERMINANTS), ("surrogate", SURROGATES),
                               ("correction", CORRECTIONS)):
            require_choice(field, getattr(self, field), choices)
        for field in ("policy_temperature", "surrogate_temperature", "surrogate_sharpness",
                      "guide_temperature"):
            require_positive(field, getattr(self, field))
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
        whose union pattern has ``block_size`` (:class:`~valuewalk.tabular.banded.BlockLayout`;
        None: not known). ``auto`` takes ``banded`` from ``BANDED_MIN_STATES`` states on where
        the block size is at most ``BANDED_MAX_BLOCK_FRACTION`` of the states, else ``dense``
        up to ``DENSE_DETERMINANT_MAX_STATES`` states and ``sparse`` above (the crossovers
        measured in ``benchmarks/RESULTS.md``, section "determinant")."""
        if self.determinant != "auto":
            return self.determinant
        if (block_size is not None and num_states >= BANDED_MIN_STATES
                and block_size <= BANDED_MAX_BLOCK_FRACTION * num_states):
            return "banded"
        return "dense" if num_states <= DENSE_DETERMINANT_MAX_STATES else "sparse"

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
                and num_states <= REFRACTION_AUTO_MAX_STATES):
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
        if determinant == "sparse" or num_states < SOFT_DETERMINANT_MIN_STATES:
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


class ValueWalkTarget(NamedTuple):
    """Everything a sampler and a results writer need, as pure functions of the position ``z``.

    Attributes
    ----------
    logdensity_fn : z -> scalar, the target log density (up to a constant).
    guide_logdensity_fn : z -> scalar, smooth density NUTS moves on (for the exact target).
    log_correction_fn : z -> scalar, ``logdensity - guide`` up to a constant, or None when the
        target is smooth itself; NUTS moves on the guide are Metropolis-corrected by it.
    chain_variable_fn : z -> V [S] or Q [S, A].
    position_fn : chain variable -> z (the inverse of ``chain_variable_fn``).
    reward_fn : z -> reward [S] or [S, A].
    q_values_fn : z -> Q [S, A] (Q*_R for the exact target).
    reference_policy : int [S], the greedy policy of the MAP (used by the ``policy`` whitening).
    map_variable : V [S] or Q [S, A] at the MAP of the density without Jacobian.
    determinant, surrogate : what computes the log determinant (``dense``, ``banded``,
        ``sparse``; ``none`` without the Jacobian) and the exact target's guide surrogate
        (``none`` for the other targets), as resolved from ``auto``.
    whitening : the map from ``z`` to the chain variable: ``dense-laplace``, ``band-laplace``
        (:mod:`valuewalk.tabular.band_whitening`), ``bellman-diagonal``
        (:func:`_sparse_bellman_whitening`), ``diagonal`` (the Hessian's diagonal) or ``policy``.
    correction : the exact target's correction as resolved from ``auto``
        (:meth:`ValueWalkConfig.correction_for`; ``none`` for the other targets).
    smooth_logdensity_fn, jump : for the ``refraction`` correction (else None): the target as
        ``smooth(z) + jump(cell(z))``. ``smooth_logdensity_fn`` is z -> scalar, the density
        without the Jacobian; ``jump`` the log Jacobian as a
        :class:`~valuewalk.core.kernels.refraction.CellJump` on the *flat* position
        ``z.ravel()`` (its tabulated logit gradients are ``[S, A, z.size]``). The sampler
        integrates them with :func:`~valuewalk.core.kernels.refraction.refractive_leapfrog`.
    """

    logdensity_fn: Callable[[jax.Array], jax.Array]
    guide_logdensity_fn: Callable[[jax.Array], jax.Array]
    log_correction_fn: Callable[[jax.Array], jax.Array] | None
    chain_variable_fn: Callable[[jax.Array], jax.Array]
    position_fn: Callable[[jax.Array], jax.Array]
    reward_fn: Callable[[jax.Array], jax.Array]
    q_values_fn: Callable[[jax.Array], jax.Array]
    reference_policy: np.ndarray
    map_variable: jax.Array
    determinant: str = "dense"
    surrogate: str = "none"
    whitening: str = "dense-laplace"
    smooth_logdensity_fn: Callable[[jax.Array], jax.Array] | None = None
    jump: CellJump | None = None
    correction: str = "none"


def build_target(
    mdp: TabularMDP,
    demos: Demonstrations,
    model: ModelConfig = ModelConfig(),
    config: ValueWalkConfig = ValueWalkConfig(),
    log_prior: RewardLogPrior | None = None,
    reference_policy: np.ndarray | None = None,
) -> ValueWalkTarget:
    """Build the ValueWalk log density for ``mdp`` and ``demos``.

    Parameters
    ----------
    log_prior : optional ``reward -> scalar`` log density replacing the configured prior.
    reference_policy : optional int [S] policy for the whitening map; by default the greedy
        policy of a MAP estimate of the smooth guide density.
    """
    sparse = SparseMDP.from_mdp(mdp)
    prior = log_prior_of(model, log_prior)
    log_likelihood = boltzmann_log_likelihood_fn(mdp, demos, model)
    pieces = _pieces_fn(sparse, model, config)
    determinant, layout, surrogate_name, correction = _resolve_exact(config, mdp)

    def density_of(reward, q_values):
        return prior(reward) + log_likelihood(q_values)

    def smooth_logdensity_of(variable):
        reward, q_values, _ = pieces(variable)
        return density_of(reward, q_values)

    shape = model.reward_shape(mdp)
    map_variable = _map_estimate(smooth_logdensity_of, shape)
    if reference_policy is None:
        reference_policy = np.asarray(jnp.argmax(pieces(map_variable)[1], axis=-1))
    reference_policy = np.asarray(reference_policy, dtype=np.int64)
    whitening, maps = _whitening(mdp, sparse, model, config, reference_policy,
                                 smooth_logdensity_of, map_variable, custom_prior=log_prior
                                 is not None)
    chain_variable_fn, position_fn = maps
    surrogate = None
    if config.is_exact and surrogate_name != "none":
        logits_fn = surrogate_logits_fn(sparse, model)
        beta = surrogate_temperatures(config, surrogate_name, lambda: logit_spread(
            logits_fn, chain_variable_fn, map_variable.shape, reference_policy))
        surrogate = _jacobian_surrogate(mdp, sparse, surrogate_name, logits_fn, beta, layout)
    guide_and_correction = _guide_and_correction_fn(
        config, pieces, density_of, _log_det_fn(config, mdp, sparse, determinant, layout),
        surrogate)

    def logdensity_of(variable):
        # Value of the target, gradient of the guide: the remainder has zero gradient a.e. once
        # the surrogate's smooth part is taken out of it (see valuewalk.core.kernels.nuts).
        guide, correction = guide_and_correction(variable)
        return guide + jax.lax.stop_gradient(correction)

    smooth_z, jump = None, None
    if correction == "refraction":
        smooth_z = lambda z: smooth_logdensity_of(chain_variable_fn(z))  # noqa: E731
        jump = _refraction_jump(mdp, sparse, model, chain_variable_fn, shape, layout)

    return ValueWalkTarget(
        logdensity_fn=lambda z: logdensity_of(chain_variable_fn(z)),
        guide_logdensity_fn=lambda z: guide_and_correction(chain_variable_fn(z))[0],
        log_correction_fn=(
            (lambda z: guide_and_correction(chain_variable_fn(z))[1]) if config.is_exact else None
        ),
        chain_variable_fn=chain_variable_fn,
        position_fn=position_fn,
        reward_fn=lambda z: pieces(chain_variable_fn(z))[0],
        q_values_fn=lambda z: pieces(chain_variable_fn(z))[1],
        reference_policy=reference_policy,
        map_variable=map_variable,
        determinant=determinant if config.jacobian else "none",
        surrogate=surrogate_name if config.is_exact else "none",
        whitening=whitening,
        smooth_logdensity_fn=smooth_z,
        jump=jump,
        correction=correction,
    )


def _pieces_fn(sparse: SparseMDP, model: ModelConfig, config: ValueWalkConfig):
    """``(variable, temperature = config.temperature) -> (reward, q_values [S, A], policy
    weights [S, A])``: the inverse Bellman map of the model's reward type, with the hard
    policy where ``temperature`` is None."""
    temperature = config.temperature
    if model.reward_type == "state":

        def pieces(values, temperature=temperature):
            reward, q_values, weights = reward_from_state_values(sparse, values, temperature)
            return reward, q_values, weights

    elif model.reward_type == "state-action":

        def pieces(q_values, temperature=temperature):
            reward, weights = reward_from_q_values(sparse, q_values, temperature)
            return reward, q_values, weights

    else:
        entries = support_entries(sparse)
        if config.preconditioner == "policy":
            raise InputError("preconditioner 'policy' supports state and state-action "
                             "rewards; use 'laplace' for state-action-state")

        def pieces(transition_values, temperature=temperature):
            return reward_from_transition_values(sparse, transition_values, entries, temperature)

    return pieces


def _resolve_exact(config: ValueWalkConfig, mdp: TabularMDP):
    """``(determinant, layout, surrogate, correction)`` this config takes on this MDP (its
    ``auto`` choices resolved), or a one-line error where they do not go together."""
    indices, probabilities = mdp.successors
    determinant, layout = config.determinant_layout(indices, probabilities > 0)
    surrogate = config.surrogate_for(determinant, mdp.num_states)
    if config.is_exact and surrogate == "soft-determinant" and determinant == "sparse":
        raise InputError(f"surrogate 'soft-determinant' needs a banded or dense determinant, "
                         f"and this {mdp.num_states}-state MDP gets the sparse LU: use surrogate "
                         "'self-loop' or 'auto' (or determinant 'dense', an S x S LU per step)")
    correction = config.correction_for(mdp.num_states) if config.is_exact else "none"
    if correction == "refraction" and layout is None and mdp.num_states > REFRACTION_MAX_STATES:
        raise InputError(f"correction 'refraction' keeps a dense {mdp.num_states} x "
                         f"{mdp.num_states} inverse per chain without a banded determinant; "
                         f"it takes up to {REFRACTION_MAX_STATES} states then (use "
                         "determinant 'banded' where the MDP's band is narrow, or correction "
                         "'trajectory')")
    return determinant, layout, surrogate, correction


def _log_det_fn(config: ValueWalkConfig, mdp: TabularMDP, sparse: SparseMDP,
                determinant: str, layout):
    """``policy weights [S, A] -> log|det(I - diag(c) P_pi)|``: the sparse LU of the argmax
    policy on the host for the exact target with the sparse determinant, else in JAX."""
    if config.is_exact and determinant == "sparse":
        policy_log_det = policy_log_abs_det_fn(mdp)
        return lambda weights: policy_log_det(jnp.argmax(weights, axis=-1))
    return lambda weights: log_abs_det_jacobian(sparse, weights, layout)


def _guide_and_correction_fn(config: ValueWalkConfig, pieces, density_fn, log_det_fn,
                             surrogate):
    """``variable -> (guide, correction)``: the smooth density NUTS integrates and the
    piecewise-constant remainder of the target (zero for the approximate variants, whose
    Jacobian, where kept, is the soft policy's and differentiated in the guide).
    ``density_fn(reward, q_values)``: log prior plus log likelihood."""
    temperature = config.temperature

    def guide_and_correction(variable):
        reward, q_values, weights = pieces(variable)
        guide = density_fn(reward, q_values)
        correction = jnp.zeros(())
        if config.jacobian and temperature is not None:
            guide = guide + log_det_fn(weights)  # differentiated
        elif config.jacobian:
            correction = log_det_fn(weights)  # piecewise constant in V
            if config.guide_temperature is not None:  # the guide's greedy max made soft
                soft_reward, soft_q_values, _ = pieces(variable, config.guide_temperature)
                soft = density_fn(soft_reward, soft_q_values)
                guide, correction = soft, correction + guide - soft
            if surrogate is not None:
                smooth_part = surrogate(variable)
                guide, correction = guide + smooth_part, correction - smooth_part
        return guide, correction

    return guide_and_correction


def _refraction_jump(mdp, sparse, model, chain_variable_fn, shape, layout):
    """The greedy policy's log determinant as a :class:`~valuewalk.core.kernels.refraction.
    CellJump` of the chain's position, with the banded cache above ``BANDED_JUMP_MIN_STATES``
    states where there is a layout."""
    from valuewalk.tabular.jumps import greedy_log_det_jump

    logits_fn = surrogate_logits_fn(sparse, model)
    return greedy_log_det_jump(
        sparse, lambda flat: logits_fn(chain_variable_fn(flat.reshape(shape))),
        dimension=int(np.prod(shape)),
        layout=layout if mdp.num_states > BANDED_JUMP_MIN_STATES else None)


def _map_estimate(smooth_logdensity, shape) -> jax.Array:
    """MAP of the smooth density by L-BFGS from zero (SciPy driving a compiled gradient)."""
    value_and_grad = jax.jit(jax.value_and_grad(
        lambda flat: -smooth_logdensity(flat.reshape(shape))))

    def objective(flat):
        value, grad = value_and_grad(jnp.asarray(flat))
        return float(value), np.asarray(grad, dtype=np.float64)

    result = scipy.optimize.minimize(
        objective, np.zeros(int(np.prod(shape))), jac=True, method="L-BFGS-B",
        options={"maxiter": 2000},
    )
    return jnp.asarray(result.x).reshape(shape)


DENSE_WHITENING_MAX_DIMENSION = 1024


def _whitening(mdp, sparse, model, config, reference_policy, smooth_logdensity, map_variable,
               custom_prior: bool):
    """``(name, (chain_variable_fn, position_fn))``: the whitening ``config.preconditioner``
    asks for, at this size (``ValueWalkTarget.whitening`` names them). Laplace above
    ``DENSE_WHITENING_MAX_DIMENSION`` dimensions, for state values: the Hessian's band where it
    is affordable and positive definite and the prior is a built-in (separable) one, else the
    MAP policy's Bellman operator where its sparse LU is affordable, else the diagonal."""
    if config.preconditioner == "policy":
        return "policy", _policy_whitening(mdp, sparse, reference_policy, model.reward_type)
    shape = map_variable.shape
    if map_variable.size <= DENSE_WHITENING_MAX_DIMENSION or model.reward_type != "state":
        name = "dense-laplace" if map_variable.size <= DENSE_WHITENING_MAX_DIMENSION \
            else "diagonal"
        return name, _laplace_whitening(smooth_logdensity, map_variable, shape)
    if not custom_prior:
        indices, probabilities = mdp.successors
        order, half_bandwidth = hessian_band_order(indices, probabilities > 0)
        if band_whitening_affordable(mdp.num_states, half_bandwidth):
            maps = band_laplace_whitening(smooth_logdensity, map_variable, order,
                                          half_bandwidth)
            if maps is not None:
                return "band-laplace", maps
    if bellman_factor_affordable(mdp, reference_policy):
        return "bellman-diagonal", _sparse_bellman_whitening(
            mdp, sparse, reference_policy, smooth_logdensity, map_variable)
    return "diagonal", _laplace_whitening(smooth_logdensity, map_variable, shape)


def _laplace_whitening(smooth_logdensity, map_variable, shape):
    """``variable = map + L^-T u`` with ``L L^T`` the negative Hessian at the MAP.

    Above ``DENSE_WHITENING_MAX_DIMENSION`` dimensions only the Hessian's diagonal is used
    (computed by Hessian-vector products, never the dense Hessian): the dense map costs ``D^2``
    per gradient (5.3M multiply-adds at 2,304 states). (State values there get
    :func:`_sparse_bellman_whitening` where its sparse LU is affordable.)
    """
    flat_map = map_variable.ravel()

    def flat_density(flat):
        return smooth_logdensity(flat.reshape(shape))

    if flat_map.shape[0] > DENSE_WHITENING_MAX_DIMENSION:
        curvature = jnp.asarray(_curvature_diagonal(flat_density, flat_map))
        curvature = jnp.maximum(curvature, 1e-9 * jnp.max(curvature))
        scale = 1.0 / jnp.sqrt(curvature)

        def chain_variable_fn(u):
            return (flat_map + scale * u.ravel()).reshape(shape)

        def position_fn(variable):
            return ((variable.ravel() - flat_map) / scale).reshape(shape)

        return chain_variable_fn, position_fn
    hessian = jax.jit(jax.hessian(flat_density))(flat_map)  # jitted: eagerly it runs op by op
    # (timed in benchmarks/RESULTS.md, "Development measurements")
    precision = -0.5 * (hessian + hessian.T)
    eigenvalues, eigenvectors = jnp.linalg.eigh(precision)
    # A kink of the hard max can leave a direction flat at the MAP: floor its curvature.
    eigenvalues = jnp.maximum(eigenvalues, 1e-9 * jnp.max(eigenvalues))
    root = eigenvectors * jnp.sqrt(eigenvalues)  # precision = root root^T
    inverse_root = (eigenvectors / jnp.sqrt(eigenvalues)).T  # root^-1

    def chain_variable_fn(u):
        return (flat_map + inverse_root.T @ u.ravel()).reshape(shape)

    def position_fn(variable):
        return (root.T @ (variable.ravel() - flat_map)).reshape(shape)

    return chain_variable_fn, position_fn


WHITENING_BLOCK = 256
BELLMAN_FACTOR_MAX_BAND = 2**22  # states x bandwidth: the largest LU the whitening attempts


def _curvature_diagonal(density, at, directions_of=None) -> np.ndarray:
    """``-diag(J^T H J)`` for ``H`` the Hessian of ``density`` at ``at [D]``, by
    ``WHITENING_BLOCK`` Hessian-vector products at a time (D in all, no ``D x D`` array).

    ``directions_of(begin, end)`` gives the columns ``begin:end`` of ``J`` as an array
    ``[D, end - begin]``; by default ``J = I`` (the Hessian's own diagonal).
    """
    dimension = at.shape[0]
    gradient = jax.grad(density)
    hessian_products = jax.jit(jax.vmap(
        lambda direction: jax.jvp(gradient, (at,), (direction,))[1]))
    curvature = np.zeros(dimension)
    for begin in range(0, dimension, WHITENING_BLOCK):
        end = min(begin + WHITENING_BLOCK, dimension)
        if directions_of is None:
            columns = np.zeros((dimension, end - begin))
            columns[np.arange(begin, end), np.arange(end - begin)] = 1.0
        else:
            columns = directions_of(begin, end)
        products = np.asarray(hessian_products(jnp.asarray(columns.T)))
        curvature[begin:end] = -np.sum(products * columns.T, axis=1)
    return curvature


def bellman_factor_affordable(mdp: TabularMDP, policy: np.ndarray) -> bool:
    """Whether a sparse LU of ``I - diag(c) P_policy`` is cheap enough for the whitening: its
    bandwidth after a reverse Cuthill-McKee ordering, times the number of states, is at most
    ``BELLMAN_FACTOR_MAX_BAND``, a bound on the factor's fill.

    A ``w x w`` gridworld passes (its band is about ``w``); a random MDP with uniform
    successors does not (its LU fills in almost completely).
    """
    import scipy.sparse.csgraph

    matrix = mdp.policy_matrix(np.asarray(policy)) + scipy.sparse.identity(
        mdp.num_states, format="csr")
    order = scipy.sparse.csgraph.reverse_cuthill_mckee(matrix.tocsr(), symmetric_mode=False)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.shape[0])
    coordinates = matrix.tocoo()
    bandwidth = int(np.max(np.abs(rank[coordinates.row] - rank[coordinates.col])))
    return mdp.num_states * (bandwidth + 1) <= BELLMAN_FACTOR_MAX_BAND


def _sparse_bellman_whitening(mdp, sparse, reference_policy, smooth_logdensity, map_variable):
    """State values above ``DENSE_WHITENING_MAX_DIMENSION`` states:
    ``V = M0^-1 (z_map + d * u)`` with ``M0 = I - diag(c) P_pi0`` (pi0 the MAP's greedy policy)
    applied by a sparse LU (:mod:`valuewalk.tabular.policy_solve`), ``z_map = M0 V_map``, and
    ``d = 1 / sqrt(diag(-J^T H J))`` the Laplace scales in ``z`` (``J = M0^-1``, ``H`` the
    Hessian of the smooth density at the MAP in ``V``).

    ``z`` is the reward wherever the greedy policy is pi0, so this removes the prior's value
    correlations (the dense Laplace map's main work) at the cost of two sparse solves per
    gradient, and the diagonal scales the likelihood's curvature. ``diag(J^T H J)`` is computed
    from ``WHITENING_BLOCK`` columns of ``J`` at a time, by Hessian-vector products in ``V``.
    """
    from valuewalk.tabular.policy_solve import policy_solve_fn

    solve, host_solve = policy_solve_fn(mdp, reference_policy)
    num_states = mdp.num_states
    states = jnp.arange(num_states)
    pi0 = jnp.asarray(reference_policy)

    def bellman(values):  # M0 V, a sparse product
        return values - sparse.continuation * expected_next(sparse, values)[states, pi0]

    def columns_of_inverse(begin, end):  # [S, end - begin] columns of J = M0^-1
        unit = np.zeros((num_states, end - begin))
        unit[np.arange(begin, end), np.arange(end - begin)] = 1.0
        return host_solve(unit)

    curvature = _curvature_diagonal(smooth_logdensity, map_variable, columns_of_inverse)
    curvature = np.maximum(curvature, 1e-9 * curvature.max())
    scale = jnp.asarray(1.0 / np.sqrt(curvature))
    center = bellman(map_variable)

    def chain_variable_fn(u):
        return solve(center + scale * u)

    def position_fn(values):
        return (bellman(values) - center) / scale

    return chain_variable_fn, position_fn


def _policy_whitening(mdp, sparse, reference_policy, reward_type):
    """``V = (I - diag(c) P_pi0)^-1 z``, or its Woodbury form for Q (see the module docstring)."""
    evaluation = jnp.asarray(policy_evaluation_matrix(mdp, reference_policy))
    states = jnp.arange(mdp.num_states)
    pi0 = jnp.asarray(reference_policy)
    if reward_type == "state":

        def chain_variable_fn(z):
            return evaluation @ z

        def position_fn(values):
            return values - sparse.continuation * expected_next(sparse, values)[states, pi0]

    else:

        def chain_variable_fn(z):
            values = evaluation @ z[states, pi0]
            return z + sparse.continuation[:, None] * expected_next(sparse, values)

        def position_fn(q_values):
            return q_values - sparse.continuation[:, None] * expected_next(
                sparse, q_values[states, pi0]
            )

    return chain_variable_fn, position_fn


def surrogate_logits_fn(sparse: SparseMDP, model: ModelConfig):
    """Chain variable -> ``[S, A]`` logits of the surrogate's softmax policy (before its
    inverse temperature): ``c(s) EV(s, a)`` for state values, ``Q(s, a)`` otherwise (for state
    rewards both give the same policy). Linear in the chain variable."""
    if model.reward_type == "state":
        return lambda values: sparse.continuation[:, None] * expected_next(sparse, values)
    if model.reward_type == "state-action":
        return lambda q_values: q_values
    entries = support_entries(sparse)
    return lambda transition_values: reward_from_transition_values(
        sparse, transition_values, entries)[1]


def logit_spread(logits_fn, chain_variable_fn, shape: tuple[int, ...],
                 reference_policy: np.ndarray) -> np.ndarray:
    """``[S]``: the standard deviation, under the chain's whitening (``z`` standard normal, the
    Laplace approximation for ``laplace``), of each state's logit gaps
    ``logit(s, a) - logit(s, pi0(s))`` to the reference action, root mean square over the
    other actions (0 for a state whose gaps are fixed). ``logits_fn`` must be linear, so the
    gaps' gradients in ``z`` are the same everywhere; they are taken ``WHITENING_BLOCK``
    Jacobian-vector products at a time at ``z = 0`` (``shape``: the position's)."""
    reference = jnp.asarray(reference_policy)

    def gaps(z):
        logits = logits_fn(chain_variable_fn(z))
        return logits - jnp.take_along_axis(logits, reference[:, None], axis=-1)

    zero = jnp.zeros(shape)
    dimension = zero.size
    products = jax.jit(jax.vmap(lambda direction: jax.jvp(
        gaps, (zero,), (direction.reshape(shape),))[1]))
    squares = 0.0
    for begin in range(0, dimension, WHITENING_BLOCK):
        end = min(begin + WHITENING_BLOCK, dimension)
        directions = np.zeros((end - begin, dimension))
        directions[np.arange(end - begin), np.arange(begin, end)] = 1.0
        squares = squares + np.sum(np.asarray(products(jnp.asarray(directions))) ** 2, axis=0)
    num_actions = squares.shape[-1]
    return np.sqrt(np.sum(squares, axis=-1) / max(num_actions - 1, 1))


def surrogate_temperatures(config: ValueWalkConfig, name: str, spread_fn) -> jax.Array | float:
    """The surrogate's inverse temperature: ``config.surrogate_temperature`` (one for all
    states), else ``config.surrogate_sharpness / spread(s)`` per state (``[S]``, from
    ``spread_fn()``, see :func:`logit_spread`; a state with fixed gaps gets the largest
    temperature of the others), else ``SURROGATE_TEMPERATURES[name]``."""
    if config.surrogate_temperature is not None:
        return config.surrogate_temperature
    if config.surrogate_sharpness is None:
        return SURROGATE_TEMPERATURES[name]
    spread = spread_fn()
    moving = spread > 1e-9 * max(float(np.max(spread)), 1e-300)
    floor = float(np.min(spread[moving])) if np.any(moving) else 1.0
    return jnp.asarray(config.surrogate_sharpness / np.maximum(spread, floor))[:, None]


def _jacobian_surrogate(mdp: TabularMDP, sparse: SparseMDP, name: str, logits_fn, beta,
                        layout: BlockLayout | None = None):
    """Smooth approximation ``name`` of the log Jacobian under a softmax policy (chain variable
    -> scalar; see ``ValueWalkConfig.surrogate``; ``name`` is the resolved one, ``self-loop``
    or ``soft-determinant``). The policy is ``softmax(beta * logits_fn(variable))``, ``beta``
    a scalar or ``[S, 1]`` (:func:`surrogate_temperatures`).

    ``self-loop``: ``sum_s log(1 - c(s) sum_a pi(a|s) P(s|s,a))``, the exact log determinant of
    the diagonal, i.e. of the self-loops ("stay"), which carry most of the variation of the
    Jacobian on gridworlds; O(S A). (The 2x2 blocks of two-cycles were tried and not kept:
    little gain for their cost; the figures are in ``benchmarks/RESULTS.md``.)
    ``soft-determinant``: ``log|det(I - diag(c) P_pi)|`` for the softmax policy, by ``layout``
    (block-tridiagonal) or a dense LU.
    """
    indices, probabilities = mdp.successors
    stays = indices == np.arange(mdp.num_states)[:, None, None]
    # [S, A]: continuation times the probability of staying
    self_loop = jnp.asarray(np.sum(np.where(stays, probabilities, 0.0), axis=-1)
                            * mdp.continuation[:, None])

    def log_det_approximation(weights):
        if name == "soft-determinant":
            return log_abs_det_jacobian(sparse, weights, layout)
        return jnp.sum(jnp.log1p(-jnp.sum(weights * self_loop, axis=-1)))

    return lambda variable: log_det_approximation(
        jax.nn.softmax(beta * logits_fn(variable), axis=-1))

"""The tabular ValueWalk target: the log density of the chain variable (exact or the paper's
approximations), its guide and correction, the MAP and the whitened coordinates.

:func:`prepare` runs the host steps (the MAP, the whitening, the surrogate's temperatures) and
returns a :class:`ValueWalkModel` (a hashable :class:`~valuewalk.core.model.Model`: settings
and sizes) with its data (a dict of arrays); :func:`target_functions` builds the density and
its maps from the two, in pure JAX, so that the sampler compiles them once per model and
shape with the data as arguments. :func:`build_target` is both at once, for callers that want
the functions of the position alone.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize

from valuewalk.core.errors import InputError
from valuewalk.core.kernels.refraction import CellJump, refractive_leapfrog
from valuewalk.core.model import ByIdentity, jit_with
from valuewalk.data.demonstrations import Demonstrations
from valuewalk.tabular.inference.valuewalk.config import ValueWalkConfig, resolve
from valuewalk.tabular.inference.valuewalk.jumps import greedy_log_det_jump
from valuewalk.tabular.inference.valuewalk.surrogates import (
    jacobian_surrogate,
    logit_gap_product,
    logit_spread,
    self_loop_mass,
    surrogate_logits_fn,
    surrogate_temperatures,
)
from valuewalk.tabular.inference.valuewalk.whitening import whitening_functions, whitening_maps
from valuewalk.tabular.mdp import TabularMDP
from valuewalk.tabular.mdp.banded import BlockLayout
from valuewalk.tabular.mdp.bellman import (
    SparseMDP,
    log_abs_det_jacobian,
    reward_from_q_values,
    reward_from_state_values,
    reward_from_transition_values,
    support_entries,
)
from valuewalk.tabular.mdp.determinant import policy_log_abs_det_fn
from valuewalk.tabular.model import (
    ModelConfig,
    boltzmann_log_likelihood,
    demonstration_counts,
    likelihood_rows,
    log_prior_of,
)
from valuewalk.tabular.priors import RewardLogPrior

__all__ = [
    "ValueWalkTarget", "ValueWalkModel", "prepare", "target_functions", "target_pieces",
    "smooth_density",
    "build_target", "map_estimate",
]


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
        (:mod:`valuewalk.tabular.inference.valuewalk.band_whitening`), ``bellman-diagonal``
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


@dataclass(frozen=True)
class ValueWalkModel:
    """Tabular ValueWalk as a :class:`~valuewalk.core.model.Model`: the settings and sizes (this
    value, hashable) and the functions of the position ``z`` (flat, ``[D]``) and the data
    (:func:`prepare`'s dict: the MDP's successor lists, the demonstrations' counts, the
    whitening's arrays, the surrogate's temperatures, the jump's tabulated gradients). Two
    equal models compute the same functions, so runs on data of the same shapes share their
    compiled programs.

    Attributes
    ----------
    model, config : the model and sampler settings; ``model.rationality`` is always 1 here: the
        expert's rationality is data (``data["rationality"]``), so that models of several
        rationalities (a comparison of candidates) share their compiled programs.
    shape : the chain variable's shape, ``[S]``, ``[S, A]`` or ``[E]``.
    determinant, surrogate, correction, whitening : as resolved (:class:`ValueWalkTarget`).
    layout : ``(block_size, num_blocks)`` of the banded determinant's layout (its arrays are
        data), or None.
    log_prior : the user's reward log prior, or None for the configured one (compared by
        identity).
    host : the pieces that hold host objects, compared by identity: ``policy_log_det`` (the
        sparse determinant's host LU) and ``whitening_maps`` (a whitening by sparse solves or
        a band factor), or None. A model with one compiles its own programs.
    banded_jump : the refraction jump keeps the banded cache.
    draw_correction : NUTS moves on the guide and corrects once per draw.
    """

    model: ModelConfig
    config: ValueWalkConfig
    shape: tuple[int, ...]
    determinant: str = "dense"
    surrogate: str = "none"
    correction: str = "none"
    whitening: str = "dense-laplace"
    layout: tuple[int, int] | None = None
    log_prior: RewardLogPrior | None = None
    host: tuple | None = None
    banded_jump: bool = False
    draw_correction: bool = False
    monitored: str = "reward"

    def logdensity(self, position, data):
        return target_functions(self, data).logdensity_fn(position.reshape(self.shape))

    def values(self, position, data) -> dict:
        target = target_functions(self, data)
        z = position.reshape(self.shape)
        variable = target.chain_variable_fn(z)
        reward, q_values, _ = target_pieces(self, data)(variable)
        return {"reward": reward, "q_values": q_values, "chain_variable": variable}

    def kernel_options(self, data) -> dict:
        target = target_functions(self, data)

        def flat(fn):
            return lambda position: fn(position.reshape(self.shape))

        if target.jump is not None:  # the exact density, its jumps crossed by refraction
            return {"integrator": refractive_leapfrog(flat(target.smooth_logdensity_fn),
                                                      target.jump)}
        return {"guide_logdensity_fn": flat(target.guide_logdensity_fn),
                "log_correction_fn": (flat(target.log_correction_fn)
                                      if self.draw_correction and target.log_correction_fn
                                      is not None else None)}


def _host(model: ValueWalkModel, name: str):
    return None if model.host is None else dict(model.host).get(name)


def _layout(model: ValueWalkModel, data) -> BlockLayout | None:
    if model.layout is None:
        return None
    arrays = data["layout"]
    return BlockLayout(arrays["slot_positions"], arrays["diagonal_positions"], arrays["order"],
                       *model.layout)


def target_pieces(model: ValueWalkModel, data):
    """``(variable, temperature = config.temperature) -> (reward, q_values, weights)``."""
    return _pieces_fn(data["sparse"], model.model, model.config, data.get("entries"))


def smooth_density(model: ValueWalkModel, data):
    """``(density_of, smooth)``: the density without the Jacobian (prior plus likelihood), as
    ``density_of(reward, q_values)`` and as ``smooth(chain variable)``."""
    prior = log_prior_of(model.model, model.log_prior)
    pieces = target_pieces(model, data)
    rows, counts, alpha = data["rows"], data["counts"], data["rationality"]

    def density_of(reward, q_values):
        return prior(reward) + boltzmann_log_likelihood(q_values, rows, counts, alpha)

    def smooth(variable):
        reward, q_values, _ = pieces(variable)
        return density_of(reward, q_values)

    return density_of, smooth


def target_functions(model: ValueWalkModel, data) -> ValueWalkTarget:
    """The target's functions of the chain's position, from the model and its data (pure JAX
    on ``data``: called inside compiled programs on their traced arguments)."""
    config, sparse, shape = model.model, data["sparse"], model.shape
    settings = model.config
    layout = _layout(model, data)
    pieces = target_pieces(model, data)
    density_of, smooth_logdensity_of = smooth_density(model, data)
    chain_variable_fn, position_fn = whitening_functions(
        model.whitening, data.get("whitening"), _host(model, "whitening_maps"), sparse, shape,
        config.reward_type)
    surrogate = None
    if model.surrogate != "none":
        logits_fn = surrogate_logits_fn(sparse, config, data.get("entries"))
        surrogate = jacobian_surrogate(sparse, model.surrogate, logits_fn, data["beta"],
                                       data.get("self_loop"), layout)
    policy_log_det = _host(model, "policy_log_det")
    if policy_log_det is not None:
        def log_det_fn(weights):
            return policy_log_det(jnp.argmax(weights, axis=-1))
    else:
        def log_det_fn(weights):
            return log_abs_det_jacobian(sparse, weights, layout)
    guide_and_correction = _guide_and_correction_fn(settings, pieces, density_of, log_det_fn,
                                                    surrogate)

    def logdensity_of(variable):
        # Value of the target, gradient of the guide: the remainder has zero gradient a.e. once
        # the surrogate's smooth part is taken out of it (see valuewalk.core.kernels.nuts).
        guide, correction = guide_and_correction(variable)
        return guide + jax.lax.stop_gradient(correction)

    smooth_z, jump = None, None
    if model.correction == "refraction":
        smooth_z = lambda z: smooth_logdensity_of(chain_variable_fn(z))  # noqa: E731
        logits_fn = surrogate_logits_fn(sparse, config, data.get("entries"))
        jump = greedy_log_det_jump(
            sparse, lambda flat: logits_fn(chain_variable_fn(flat.reshape(shape))),
            dimension=int(np.prod(shape)), layout=layout if model.banded_jump else None,
            gradients=data.get("logit_gradients"),
            forward=model.whitening != "bellman-diagonal")

    return ValueWalkTarget(
        logdensity_fn=lambda z: logdensity_of(chain_variable_fn(z)),
        guide_logdensity_fn=lambda z: guide_and_correction(chain_variable_fn(z))[0],
        log_correction_fn=(
            (lambda z: guide_and_correction(chain_variable_fn(z))[1]) if settings.is_exact
            else None
        ),
        chain_variable_fn=chain_variable_fn,
        position_fn=position_fn,
        reward_fn=lambda z: pieces(chain_variable_fn(z))[0],
        q_values_fn=lambda z: pieces(chain_variable_fn(z))[1],
        reference_policy=data["reference_policy"],
        map_variable=data["map_variable"],
        determinant=model.determinant if settings.jacobian else "none",
        surrogate=model.surrogate,
        whitening=model.whitening,
        smooth_logdensity_fn=smooth_z,
        jump=jump,
        correction=model.correction,
    )


# Compiled once per model and shape, the data an argument (the host steps of prepare; through
# valuewalk.core.model.jit_with).
def _negative_smooth_value_and_grad(flat, data, model):
    smooth = smooth_density(model, data)[1]
    return jax.value_and_grad(lambda x: -smooth(x.reshape(model.shape)))(flat)


def _smooth_hessian(flat, data, model):
    smooth = smooth_density(model, data)[1]
    return jax.hessian(lambda x: smooth(x.reshape(model.shape)))(flat)


def _greedy_policy(variable, data, model):
    return jnp.argmax(target_pieces(model, data)(variable)[1], axis=-1)


def _chain_variable_fn(model: ValueWalkModel, data):
    return whitening_functions(model.whitening, data.get("whitening"),
                               _host(model, "whitening_maps"), data["sparse"], model.shape,
                               model.model.reward_type)[0]


def _logit_gap_products(directions, data, model):
    logits_fn = surrogate_logits_fn(data["sparse"], model.model, data.get("entries"))
    chain_variable_fn = _chain_variable_fn(model, data)
    return jax.vmap(lambda direction: logit_gap_product(
        logits_fn, chain_variable_fn, data["reference_policy"], direction,
        model.shape))(directions)


def _logit_gradients(data, model):
    logits_fn = surrogate_logits_fn(data["sparse"], model.model, data.get("entries"))
    chain_variable_fn = _chain_variable_fn(model, data)
    dimension = int(np.prod(model.shape))
    return jax.jacrev(lambda flat: logits_fn(chain_variable_fn(
        flat.reshape(model.shape))))(jnp.zeros(dimension))


def prepare(
    mdp: TabularMDP,
    demos: Demonstrations,
    model: ModelConfig = ModelConfig(),
    config: ValueWalkConfig = ValueWalkConfig(),
    log_prior: RewardLogPrior | None = None,
    reference_policy: np.ndarray | None = None,
) -> tuple[ValueWalkModel, dict]:
    """The ValueWalk model for ``mdp`` and ``demos`` and its data: the host steps (the MAP by
    L-BFGS, the whitening at the MAP, the surrogate's temperatures, the jump's gradients) run
    here, through programs compiled once per model and shape.

    Parameters
    ----------
    log_prior : optional ``reward -> scalar`` log density replacing the configured prior.
    reference_policy : optional int [S] policy for the whitening map; by default the greedy
        policy of a MAP estimate of the smooth guide density.
    """
    sparse = SparseMDP.from_mdp(mdp)
    counts = np.asarray(demonstration_counts(mdp, demos))
    rows = likelihood_rows(counts, config.likelihood_rows)
    determinant, layout, surrogate_name, correction = resolve(config, mdp)
    shape = model.reward_shape(mdp)
    data = {"sparse": sparse, "rows": jnp.asarray(rows), "counts": jnp.asarray(counts[rows]),
            "rationality": jnp.asarray(model.rationality, dtype=float)}
    if model.reward_type == "state-action-state":
        data["entries"] = tuple(jnp.asarray(index) for index in support_entries(sparse))
    if layout is not None:
        data["layout"] = {"slot_positions": jnp.asarray(layout.slot_positions),
                          "diagonal_positions": jnp.asarray(layout.diagonal_positions),
                          "order": jnp.asarray(layout.order)}
    host = {}
    if config.is_exact and config.jacobian and determinant == "sparse":
        host["policy_log_det"] = policy_log_abs_det_fn(mdp)
    settings = ValueWalkModel(
        dataclasses.replace(model, rationality=1.0), config, tuple(shape), determinant,
        surrogate_name if config.is_exact else "none", correction,
        layout=None if layout is None else (layout.block_size, layout.num_blocks),
        log_prior=None if log_prior is None else ByIdentity(log_prior),
        host=tuple(host.items()) or None,
        banded_jump=(correction == "refraction" and layout is not None
                     and mdp.num_states > config.banded_jump_min_states),
        draw_correction=config.correction == "draw" and config.is_exact)
    value_and_grad = jit_with(_negative_smooth_value_and_grad, model=settings)
    map_variable = map_estimate(None, shape, lambda flat: value_and_grad(flat, data))
    if reference_policy is None:
        reference_policy = np.asarray(jit_with(_greedy_policy, model=settings)(map_variable,
                                                                               data))
    reference_policy = np.asarray(reference_policy, dtype=np.int64)
    data["map_variable"] = map_variable
    data["reference_policy"] = jnp.asarray(reference_policy)
    smooth = smooth_density(settings, data)[1]
    whitening = whitening_maps(mdp, sparse, model, config, reference_policy, smooth,
                               map_variable, custom_prior=log_prior is not None,
                               hessian_fn=lambda flat: jit_with(_smooth_hessian, model=settings)(
                                   flat, data))
    if whitening.maps is not None:
        host["whitening_maps"] = whitening.maps
    else:
        data["whitening"] = whitening.arrays
    settings = dataclasses.replace(settings, whitening=whitening.name,
                                   host=tuple(host.items()) or None)
    if settings.surrogate != "none":
        if settings.surrogate == "self-loop":
            data["self_loop"] = self_loop_mass(mdp)
        data["beta"] = jnp.asarray(surrogate_temperatures(config, settings.surrogate, lambda: (
            logit_spread(None, None, shape, reference_policy,
                         products=lambda directions: jit_with(
                             _logit_gap_products, model=settings)(directions, data)))))
    if correction == "refraction":
        data["logit_gradients"] = jit_with(_logit_gradients, model=settings)(data)
    return settings, data


def build_target(
    mdp: TabularMDP,
    demos: Demonstrations,
    model: ModelConfig = ModelConfig(),
    config: ValueWalkConfig = ValueWalkConfig(),
    log_prior: RewardLogPrior | None = None,
    reference_policy: np.ndarray | None = None,
) -> ValueWalkTarget:
    """The ValueWalk log density for ``mdp`` and ``demos`` as functions of the position
    (:func:`prepare`, then :func:`target_functions` on its data)."""
    settings, data = prepare(mdp, demos, model, config, log_prior, reference_policy)
    target = target_functions(settings, data)
    return target._replace(reference_policy=np.asarray(target.reference_policy))


def _pieces_fn(sparse: SparseMDP, model: ModelConfig, config: ValueWalkConfig, entries=None):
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
        entries = support_entries(sparse) if entries is None else entries
        if config.preconditioner == "policy":
            raise InputError("preconditioner 'policy' supports state and state-action "
                             "rewards; use 'laplace' for state-action-state")

        def pieces(transition_values, temperature=temperature):
            return reward_from_transition_values(sparse, transition_values, entries, temperature)

    return pieces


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


def map_estimate(smooth_logdensity, shape, value_and_grad=None) -> jax.Array:
    """MAP of the smooth density by L-BFGS from zero (SciPy driving a compiled gradient;
    ``value_and_grad(flat) -> (-density, -gradient)`` where the caller has it compiled, else
    compiled here from ``smooth_logdensity``)."""
    if value_and_grad is None:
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

"""The continuous ValueWalk target (paper Algorithm 2): one log density built from parts.

* **The Q-model** (:mod:`valuewalk.continuous.q_models`): ``Q_theta(s, a)`` from the state
  standardised by the demonstrations' mean and sd (saved with the posterior: on raw inputs,
  state dimensions of very different spread need first-layer weights on very different scales,
  which NUTS's step size cannot serve at once; ``benchmarks/continuous_speed.py``) and an
  action input (one-hot, or a Box action scaled to ``[-1, 1]^k``).
* **The action space**: Discrete, or an :class:`~valuewalk.continuous.box_actions.ActionBox`.
  It gives the Boltzmann normaliser (``logsumexp_a alpha Q(s, a)``, or its estimate on the
  box's fixed action set), ``V(s') = max_a Q(s', a)`` (over the actions, or the first
  ``value_size`` actions of the set) and the GP's inputs (``state ⊕ one_hot(action)`` or
  ``state ⊕ action``, raw units, as in the paper, so that length-scales mean what the paper's
  do).
* **The successors**: by default the one recorded successor of each demonstration pair (the
  strictly batch setting), ``R_n = Q(s_n, a_n) - gamma (1 - terminated_n) V(s'_n)`` (a
  truncated transition bootstraps like any other); or a
  :class:`~valuewalk.continuous.successors.SuccessorSet`, which replaces both the evaluation
  points of the GP prior and the successors, ``R_m = Q(s_m, a_m) - gamma mean_k w_mk c_mk
  V(s'_mk)``. The likelihood always runs over the demonstration pairs.
* **The prior**: a Gaussian process on the rewards at the evaluation points
  (:mod:`valuewalk.continuous.gp`), plus a weak ``N(0, weight_prior_std^2)`` on every sampled
  parameter. A prior on rewards alone is improper in theta: permuting hidden units, flipping
  the signs of a tanh unit's weights, or moving weight along a direction that leaves every Q at
  the data unchanged keeps the density constant over unbounded sets. The Gaussian on theta
  makes the posterior proper. The default std is 1: fitted networks on standardised inputs have
  weights of order 1, so std 1 still leaves Q free at the data.

Likelihood: ``sum_n alpha Q(s_n, a_n) - log Z(s_n)``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.flatten_util import ravel_pytree

from valuewalk.continuous.box_actions import ActionBox, log_normaliser
from valuewalk.continuous.config import ContinuousConfig
from valuewalk.continuous.gp import gp_log_density, gp_prior
from valuewalk.continuous.q_models import (
    Q_MODELS,
    Fitter,
    ModelInputs,
    QModel,
    features_q_model,
)
from valuewalk.continuous.successors import SuccessorSet
from valuewalk.continuous.whitening import density_and_data, laplace_evidence
from valuewalk.core.model import jit_with
from valuewalk.data.transitions import Transitions

__all__ = [
    "FEATURE_LENGTHSCALES", "FEATURE_SCALES", "LBFGS_ITERATIONS", "LBFGS_TOLERANCE",
    "distinct_states", "gp_inputs",
    "standardisation",
    "fit_map", "fit_map_lbfgs", "ActionEncoding", "validation_split", "successors_within",
    "held_out_scores", "evidence_scores", "FEATURE_RULES", "choose_feature_lengthscale",
    "choose_feature_scale",
    "model_inputs", "build_q_model", "FlatLayout", "ContinuousModel", "ContinuousTarget",
    "build_target",
]

# the candidates of the features model's length-scale rule (standardised state units)
FEATURE_LENGTHSCALES = (0.5, 1.0, 2.0, 4.0)
# the candidates of its output-scale rule
FEATURE_SCALES = (1.0, 3.0, 10.0)
# L-BFGS iterations of a linear Q-model's MAP fit, at most, and the gradient norm it stops at
# (a few dozen iterations on small data sets; 1,500 CartPole pairs still move at 200)
LBFGS_ITERATIONS = 200
LBFGS_TOLERANCE = 1e-9


def distinct_states(data: Transitions) -> tuple[np.ndarray, np.ndarray]:
    """``(states [K, d], next_index [N])`` with ``states[:N]`` the observations and
    ``states[next_index[n]]`` equal to ``next_observations[n]``.

    Within an episode the next observation is the following observation, so Q is evaluated
    at about N + episodes states instead of 2N.
    """
    size = len(data)
    follows = np.zeros(size, bool)
    follows[:-1] = np.all(data.next_observations[:-1] == data.observations[1:], axis=1)
    extra = np.flatnonzero(~follows)
    next_index = np.arange(1, size + 1)
    next_index[extra] = size + np.arange(extra.size)
    return np.concatenate([data.observations, data.next_observations[extra]]), next_index


def gp_inputs(data: Transitions, num_actions: int) -> np.ndarray:
    """``[N, d + A]``: state ⊕ one-hot action of every pair (the GP's input space)."""
    return np.concatenate([data.observations, np.eye(num_actions)[data.actions]], axis=1)


def standardisation(data: Transitions, config: ContinuousConfig) -> tuple[np.ndarray, np.ndarray]:
    """``(shift [d], scale [d])`` of the Q-model's input: the demonstrations' mean and sd
    (a constant dimension keeps scale 1), or 0 and 1 without ``standardize_inputs``."""
    if not config.standardize_inputs:
        return np.zeros(data.observation_dim), np.ones(data.observation_dim)
    scale = data.observations.std(axis=0)
    return data.observations.mean(axis=0), np.where(scale > 1e-8, scale, 1.0)


def _starts(init_params, keys) -> jax.Array:
    """``[C, P]``: the flat ``init_params(key)`` of each key."""
    return jnp.stack([ravel_pytree(init_params(key))[0] for key in keys])


def _adam_fits(starts, data, *, density, steps):
    optimizer = optax.adam(1e-2)
    loss = lambda flat: -density.logdensity(flat, data)  # noqa: E731

    def fit(flat):
        def step(carry, _):
            flat, state = carry
            updates, state = optimizer.update(jax.grad(loss)(flat), state, flat)
            return (optax.apply_updates(flat, updates), state), None

        (flat, _), _ = jax.lax.scan(step, (flat, optimizer.init(flat)), None, length=steps)
        return flat

    return jax.vmap(fit)(starts)


def _lbfgs_fit(start, data, *, density, iterations, tolerance):
    optimizer = optax.lbfgs()
    loss = lambda flat: -density.logdensity(flat, data)  # noqa: E731
    value_and_grad = optax.value_and_grad_from_state(loss)

    def continuing(carry):
        _, state = carry
        count = optax.tree_utils.tree_get(state, "count")
        gradient = optax.tree_utils.tree_get(state, "grad")
        return (count == 0) | ((count < iterations)
                               & (jnp.linalg.norm(gradient) >= tolerance))

    def step(carry):
        flat, state = carry
        value, grad = value_and_grad(flat, state=state)
        updates, state = optimizer.update(grad, state, flat, value=value, grad=grad,
                                          value_fn=loss)
        return optax.apply_updates(flat, updates), state

    flat, _ = jax.lax.while_loop(continuing, step, (start, optimizer.init(start)))
    return flat


def fit_map(logdensity, init_params, num_chains: int, seed: int, steps: int,
            data=None) -> np.ndarray:
    """``[C, P]`` independent MAP fits by Adam (1e-2, ``steps`` steps) from ``init_params`` of
    different keys. ``logdensity``: a function of the flat parameters, or (with ``data``) an
    object whose ``logdensity(flat, data)`` is the density (a :class:`ContinuousModel`), so
    that the fit's program takes the data as an argument."""
    density, data = density_and_data(logdensity, data)
    keys = jax.random.split(jax.random.key(seed + 1), num_chains)
    fits = jit_with(_adam_fits, density=density, steps=steps)
    return np.asarray(fits(_starts(init_params, keys), data))


def fit_map_lbfgs(logdensity, init_params, seed: int, iterations: int = LBFGS_ITERATIONS,
                  data=None, tolerance: float = LBFGS_TOLERANCE) -> np.ndarray:
    """``[1, P]``: one MAP fit by L-BFGS (optax, zoom line search) from ``init_params`` of the
    first key :func:`fit_map` would use (``logdensity`` and ``data`` as there), for at most
    ``iterations`` steps, stopping once the gradient's norm is below ``tolerance``. For the
    linear Q-models, whose log density is concave inside each greedy cell, a quasi-Newton
    method needs far fewer steps than Adam's 2,000."""
    density, data = density_and_data(logdensity, data)
    key = jax.random.split(jax.random.key(seed + 1), 1)[0]
    fit = jit_with(_lbfgs_fit, density=density, iterations=iterations, tolerance=tolerance)
    return np.asarray(fit(_starts(init_params, [key])[0], data))[None]


class ActionEncoding:
    """What the target needs of the action space.

    ``inputs(actions)``: the Q-model's action inputs of ``actions [..]`` (Discrete) or
    ``[.., k]`` (Box); ``set_inputs [J, e]``: the actions Q is evaluated on for the normaliser
    (all A actions, or the box's fixed set), of which the first ``value_size`` give ``V``.
    """

    def __init__(self, action_space, data: Transitions):
        self.box = action_space if isinstance(action_space, ActionBox) else None
        if self.box is None:
            self.num_actions = int(action_space)
            data.check_actions(self.num_actions)
            self.dimension = self.num_actions
            self.set_inputs = np.eye(self.num_actions)
            self.value_size = self.num_actions
            self.action_set = None
        else:
            box = self.box
            data.check_action_box(np.asarray(box.low), np.asarray(box.high))
            self.num_actions = None
            self.dimension = box.dimension
            self.centre = (np.asarray(box.low) + np.asarray(box.high)) / 2
            self.half_width = (np.asarray(box.high) - np.asarray(box.low)) / 2
            self.action_set = box.action_set()  # [J, k], raw units
            self.set_inputs = (self.action_set - self.centre) / self.half_width
            self.value_size = box.value_size

    def inputs(self, actions):
        if self.box is None:
            return jnp.eye(self.num_actions)[actions]
        return (actions - jnp.asarray(self.centre)) / jnp.asarray(self.half_width)

    def gp_inputs(self, observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
        encoded = np.eye(self.num_actions)[actions] if self.box is None else actions
        return np.concatenate([observations, encoded], axis=1)

    def log_normaliser(self, alpha: float, on_set: jax.Array) -> jax.Array:
        if self.box is None:
            return jax.scipy.special.logsumexp(alpha * on_set, axis=-1)
        return log_normaliser(alpha, on_set, self.box.log_volume)

    def description(self) -> dict:
        if self.box is None:
            return {"discrete": self.num_actions}
        return {"low": list(self.box.low), "high": list(self.box.high)}


def validation_split(data: Transitions, share: float = 0.2) -> tuple[Transitions, np.ndarray]:
    """``(fit, held_out [V])``: the first ``1 - share`` of every episode's pairs as demonstrations,
    and the indices of the rest (each episode's last pairs, a contiguous block, so that the
    held-out pairs are not the neighbours of fitted ones)."""
    keep = np.zeros(len(data), bool)
    for episode in range(data.num_episodes):
        index = np.flatnonzero(data.episode == episode)
        keep[index[:max(1, int(round(len(index) * (1 - share))))]] = True
    fit = Transitions(data.observations[keep], data.actions[keep], data.next_observations[keep],
                      data.terminated[keep], data.truncated[keep], data.episode[keep],
                      data.returns)
    return fit, np.flatnonzero(~keep)


def successors_within(successors: SuccessorSet | None, keep: np.ndarray
                      ) -> SuccessorSet | None:
    """The points of ``successors`` whose state is a kept pair (``keep [N]`` a mask over the
    demonstrations), their ``state_index`` renumbered into the kept pairs."""
    if successors is None:
        return None
    rows = keep[successors.state_index]
    renumbered = (np.cumsum(keep) - 1)[successors.state_index[rows]]
    return successors._replace(
        state_index=renumbered, actions=successors.actions[rows],
        next_observations=successors.next_observations[rows],
        continues=successors.continues[rows],
        weights=None if successors.weights is None else successors.weights[rows])


def held_out_scores(data: Transitions, action_space, candidates: dict,
                    successors: SuccessorSet | None = None) -> dict:
    """``{key: score}`` for ``candidates`` (``{key: ContinuousConfig}`` of the ``features``
    model): each candidate's MAP on the first 80% of every episode's pairs
    (:func:`validation_split`), scored by the mean Boltzmann log-likelihood per pair of the
    last 20%. Each candidate is the final model but for its data: the state standardised by
    all of ``data`` (as the final model is) and ``successors`` restricted to the fitted pairs'
    points (the empirical ones when None)."""
    fit, held_out = validation_split(data)
    keep = np.ones(len(data), bool)
    keep[held_out] = False
    fit_successors = successors_within(successors, keep)
    actions = ActionEncoding(action_space, data)
    inputs = model_inputs(data, action_space, next(iter(candidates.values())))
    observations = jnp.asarray(data.observations[held_out])
    held_actions = jnp.asarray(data.actions[held_out])
    scores = {}
    for key, candidate in candidates.items():
        model = features_q_model(candidate, inputs.observation_dim, inputs.action_dim,
                                 inputs.input_shift, inputs.input_scale, inputs.discrete)
        target = ContinuousTarget(fit, action_space, candidate, fit_successors, q_model=model)
        params = target.unravel(jnp.asarray(target.map_fits(1, candidate.feature_seed)[0]))
        on_set = model.on_set(params, observations, jnp.asarray(actions.set_inputs))
        taken = (jnp.take_along_axis(on_set, held_actions[:, None], axis=1)[:, 0]
                 if actions.box is None else
                 model.at_pairs(params, observations, actions.inputs(held_actions)))
        alpha = candidate.rationality
        scores[key] = float(jnp.mean(alpha * taken - actions.log_normaliser(alpha, on_set)))
    return scores


def evidence_scores(data: Transitions, action_space, candidates: dict,
                    successors: SuccessorSet | None = None) -> dict:
    """``{key: log evidence}`` for ``candidates`` (``{key: ContinuousConfig}`` of the
    ``features`` model): each candidate's MAP on all of ``data`` and the Laplace approximation
    of its log marginal likelihood there
    (:func:`valuewalk.continuous.whitening.laplace_evidence`), per pair."""

    inputs = model_inputs(data, action_space, next(iter(candidates.values())))
    scores = {}
    for key, candidate in candidates.items():
        model = features_q_model(candidate, inputs.observation_dim, inputs.action_dim,
                                 inputs.input_shift, inputs.input_scale, inputs.discrete)
        target = ContinuousTarget(data, action_space, candidate, successors, q_model=model)
        mode = target.map_fits(1, candidate.feature_seed)[0]
        scores[key] = laplace_evidence(target.model, mode, candidate.weight_prior_std,
                                       target.model_data) / len(data)
    return scores


FEATURE_RULES = {"held-out": held_out_scores, "evidence": evidence_scores}


def choose_feature_lengthscale(data: Transitions, action_space, config: ContinuousConfig,
                               candidates: tuple[float, ...] = FEATURE_LENGTHSCALES,
                               successors: SuccessorSet | None = None) -> dict:
    """The ``features`` model's length-scale by ``config.feature_rule`` (:data:`FEATURE_RULES`:
    :func:`held_out_scores` or :func:`evidence_scores`) over ``candidates`` (the rest of
    ``config`` as given). Returns ``{"lengthscale": best, "scores": {candidate: score}}``."""
    scores = FEATURE_RULES[config.feature_rule](data, action_space, {
        length: dataclasses.replace(config, feature_lengthscale=length)
        for length in candidates}, successors)
    return {"lengthscale": max(scores, key=scores.get), "scores": scores}


def choose_feature_scale(data: Transitions, action_space, config: ContinuousConfig,
                         candidates: tuple[float, ...] = FEATURE_SCALES,
                         successors: SuccessorSet | None = None) -> dict:
    """The ``features`` model's output scale by ``config.feature_rule`` over ``candidates`` at
    ``config``'s length-scale. Returns ``{"scale": best, "scores": {candidate: score}}``."""
    scores = FEATURE_RULES[config.feature_rule](data, action_space, {
        scale: dataclasses.replace(config, feature_scale=scale) for scale in candidates},
        successors)
    return {"scale": max(scores, key=scores.get), "scores": scores}


def model_inputs(data: Transitions, action_space, config: ContinuousConfig) -> ModelInputs:
    """What the Q-model is built on for these demonstrations (the standardisation is theirs,
    :func:`standardisation`)."""
    actions = ActionEncoding(action_space, data)
    shift, scale = standardisation(data, config)
    return ModelInputs(data.observation_dim, actions.dimension, shift, scale,
                       actions.box is None)


def build_q_model(data: Transitions, action_space, config: ContinuousConfig,
                  successors: SuccessorSet | None = None) -> QModel:
    """The Q-model ``config.q_model`` (a class of :data:`Q_MODELS`) for these demonstrations.
    ``last-layer`` and ``linearised`` fit one MAP network of the ``mlp`` target first (on the
    same data and successors, from ``feature_seed``); ``features`` without a
    ``feature_lengthscale`` chooses one by :func:`choose_feature_lengthscale`."""

    def map_network(model_config: ContinuousConfig) -> list:
        network = ContinuousTarget(data, action_space,
                                   dataclasses.replace(model_config, q_model="mlp"), successors)
        flat = network.map_fits(1, model_config.feature_seed)[0]
        return [(np.asarray(w), np.asarray(b)) for w, b in network.unravel(jnp.asarray(flat))]

    fitter = Fitter(
        map_network,
        lambda model_config: choose_feature_lengthscale(data, action_space, model_config,
                                                        successors=successors),
        lambda model_config: choose_feature_scale(data, action_space, model_config,
                                                  successors=successors))
    return Q_MODELS[config.q_model].build(config, model_inputs(data, action_space, config),
                                          fitter)


@dataclass(frozen=True)
class FlatLayout:
    """The flat vector of a parameter pytree and back, as ``jax.flatten_util.ravel_pytree``
    orders it, as a hashable value (the tree's structure and its leaves' shapes)."""

    treedef: Any
    shapes: tuple[tuple[int, ...], ...]

    @classmethod
    def of(cls, params) -> FlatLayout:
        leaves, treedef = jax.tree.flatten(params)
        return cls(treedef, tuple(tuple(int(n) for n in jnp.shape(leaf)) for leaf in leaves))

    def unravel(self, flat: jax.Array):
        leaves, offset = [], 0
        for shape in self.shapes:
            size = int(np.prod(shape, dtype=int))
            leaves.append(flat[offset:offset + size].reshape(shape))
            offset += size
        return jax.tree.unflatten(self.treedef, leaves)


@dataclass(frozen=True)
class ContinuousModel:
    """Continuous ValueWalk as a :class:`~valuewalk.core.model.Model`: the log density over
    the flat parameters of the Q-model (or over whitened coordinates ``z``, ``theta = mode +
    factor z``, where ``whitened``), every array in ``data`` (:meth:`ContinuousTarget.data_of`):
    the Q-model's arrays, the demonstrations, the successors, the GP prior's factors, the
    rationality, the weight prior's sd and the whitening. Two equal models (same Q-model form,
    layout, action space and successor kind) on data of the same shapes share every compiled
    program.

    ``values``: ``reward [M']`` at the monitored evaluation points (``data["points"]``) and
    ``pair_log_likelihood [N]``.
    """

    form: Any
    layout: FlatLayout
    discrete: bool
    value_size: int
    empirical: bool
    whitened: bool = False
    monitored: str = "reward"

    def theta(self, position, data):
        """The Q-model's flat parameters ``[P]`` at ``position``."""
        if not self.whitened:
            return position
        return data["whitening_mode"] + data["whitening_factor"] @ position

    def _q_on_set(self, params, data, states, inputs):
        return self.form.on_set(data["q"], params, states, inputs)

    def _log_normaliser(self, data, on_set):
        alpha = data["rationality"]
        if self.discrete:
            return jax.scipy.special.logsumexp(alpha * on_set, axis=-1)
        return log_normaliser(alpha, on_set, data["log_volume"])

    def _taken(self, params, data, on_now, states, point_actions, point_inputs):
        if self.discrete:  # read from the Q-values on all actions, computed anyway
            return on_now[states, point_actions]
        return self.form.at_pairs(data["q"], params, data["observations"][states], point_inputs)

    def _pair_log_likelihood(self, params, data, on_now):
        size = data["observations"].shape[0]
        q_taken = self._taken(params, data, on_now, jnp.arange(size), data["actions"],
                              data["action_inputs"])
        return (data["rationality"] * q_taken - self._log_normaliser(data, on_now)), q_taken

    def likelihood_and_rewards(self, theta, data):
        """``(sum of the pairs' log-likelihoods, rewards [M] at the evaluation points)``."""
        params = self.layout.unravel(theta)
        size = data["observations"].shape[0]
        if self.empirical:
            on_states = self._q_on_set(params, data, data["states"], data["set_inputs"])
            per_pair, q_taken = self._pair_log_likelihood(params, data, on_states[:size])
            next_value = on_states[:, :self.value_size].max(axis=-1)[data["next_index"]]
            return jnp.sum(per_pair), q_taken - data["continuation"] * next_value
        on_now = self._q_on_set(params, data, data["observations"], data["set_inputs"])
        per_pair, _ = self._pair_log_likelihood(params, data, on_now)
        at_points = self._taken(params, data, on_now, data["state_index"],
                                data["point_actions"], data["point_inputs"])
        next_value = self._q_on_set(params, data, data["following"],
                                    data["set_inputs"][:self.value_size]).max(axis=-1)
        return jnp.sum(per_pair), at_points - jnp.mean(data["discounted"] * next_value, axis=1)

    def log_density_terms(self, theta, data) -> dict:
        """``{"boltzmann", "gp", "weight_prior"}`` at the flat parameters ``theta [P]``."""
        total, rewards = self.likelihood_and_rewards(theta, data)
        return {"boltzmann": total, "gp": gp_log_density(data["prior"], rewards),
                "weight_prior": -0.5 * jnp.sum((theta / data["weight_prior_std"]) ** 2)}

    def logdensity(self, position, data):
        terms = self.log_density_terms(self.theta(position, data), data)
        return terms["boltzmann"] + terms["gp"] + terms["weight_prior"]

    def pair_log_likelihood(self, theta, data):
        """``[N]``: the Boltzmann log-likelihood of each demonstrated pair."""
        params = self.layout.unravel(theta)
        on_now = self._q_on_set(params, data, data["observations"], data["set_inputs"])
        return self._pair_log_likelihood(params, data, on_now)[0]

    def values(self, position, data):
        theta = self.theta(position, data)
        return {"reward": self.likelihood_and_rewards(theta, data)[1][data["points"]],
                "pair_log_likelihood": self.pair_log_likelihood(theta, data)}

    def kernel_options(self, data):
        return {}


class ContinuousTarget:
    """The continuous ValueWalk model (:class:`ContinuousModel`) on these demonstrations and
    its data, and the maps a results writer needs (pure functions of the flat parameters, the
    data bound).

    Attributes
    ----------
    model, model_data : the :class:`ContinuousModel` over the flat parameters and its data
        (every evaluation point monitored; :meth:`data_of` gives another selection or a
        whitening).
    logdensity_fn : ``flat [P] -> scalar``, the sum of ``log_density_terms``.
    log_density_terms : ``flat [P] -> {"boltzmann", "gp", "weight_prior"}``, the likelihood,
        the GP prior on the rewards and the prior on the parameters.
    reward_fn : ``flat [P] -> [M]`` rewards at the evaluation points.
    pair_log_likelihood_fn : ``flat [P] -> [N]`` the Boltzmann log-likelihood of each
        demonstrated pair (their sum is ``log_density_terms``' ``boltzmann``).
    q_model : the :class:`~valuewalk.continuous.q_models.QModel`; ``unravel`` its
        ``flat -> params``; ``init_params`` its ``init``.
    evaluation_inputs : ``[M, d + e]`` the GP's inputs at the evaluation points.
    q_values_fn : Discrete actions: ``(params, observations [..., d]) -> [..., A]``.
    q_pairs, q_on_set, action_set : Box actions: ``(params, observations [..., d], actions
        [..., k]) -> [...]``, ``(params, observations [..., d], actions [J, k]) -> [..., J]``
        (raw units), and the normaliser's fixed set ``[J, k]``.

    ``q_model`` may be given (a model already built, e.g. rebuilt from a posterior file);
    otherwise it is built from ``config`` (:func:`build_q_model`).
    """

    def __init__(self, data: Transitions, action_space, config: ContinuousConfig,
                 successors: SuccessorSet | None = None, q_model: QModel | None = None):
        actions = ActionEncoding(action_space, data)
        self.config, self.data, self.successors = config, data, successors
        self.action_space, self.box, self.num_actions = action_space, actions.box, \
            actions.num_actions
        self.input_shift, self.input_scale = standardisation(data, config)
        self.q_model = q_model or build_q_model(data, action_space, config, successors)
        model = self.q_model
        self.init_params = model.init
        layout = FlatLayout.of(model.init(jax.random.key(0)))
        self.unravel = layout.unravel
        set_inputs = jnp.asarray(actions.set_inputs)
        self.action_set = actions.action_set
        if actions.box is None:
            self.q_values_fn = lambda params, obs: model.on_set(params, obs, set_inputs)
        else:
            self.q_pairs = lambda params, obs, act: model.at_pairs(params, obs,
                                                                    actions.inputs(act))
            self.q_on_set = lambda params, obs, act: model.on_set(params, obs,
                                                                   actions.inputs(act))
        self.evaluation_inputs = (actions.gp_inputs(data.observations, data.actions)
                                  if successors is None else actions.gp_inputs(
                                      data.observations[successors.state_index],
                                      successors.actions))
        self.prior = gp_prior(self.evaluation_inputs, config.lengthscale, config.gp_variance,
                              config.gp_jitter, config.num_inducing)
        gamma = config.discount
        demo_actions = jnp.asarray(data.actions)
        arrays = {
            "q": model.arrays, "observations": jnp.asarray(data.observations),
            "actions": demo_actions, "action_inputs": actions.inputs(demo_actions),
            "set_inputs": set_inputs,
            "prior": self.prior._replace(log_det=jnp.asarray(self.prior.log_det)),
            "rationality": jnp.asarray(float(config.rationality)),
            "weight_prior_std": jnp.asarray(float(config.weight_prior_std)),
            "points": jnp.arange(self.num_evaluation_points)}
        if actions.box is not None:
            arrays["log_volume"] = jnp.asarray(float(actions.box.log_volume))
        if successors is None:
            states, next_index = distinct_states(data)
            arrays.update(states=jnp.asarray(states), next_index=jnp.asarray(next_index),
                          continuation=gamma * (1.0 - jnp.asarray(data.terminated,
                                                                  dtype=jnp.float64)))
        else:
            point_actions = jnp.asarray(successors.actions)
            weights = (1.0 if successors.weights is None else jnp.asarray(successors.weights))
            arrays.update(
                state_index=jnp.asarray(successors.state_index), point_actions=point_actions,
                point_inputs=actions.inputs(point_actions),
                following=jnp.asarray(successors.next_observations),
                discounted=gamma * weights * jnp.asarray(successors.continues, jnp.float64))
        self.model = ContinuousModel(model.form, layout, actions.box is None,
                                     actions.value_size, successors is None)
        self.model_data = arrays
        bound = self.model, self.model_data
        self.log_density_terms = lambda flat: bound[0].log_density_terms(flat, bound[1])
        self.logdensity_fn = lambda flat: bound[0].logdensity(flat, bound[1])
        self.reward_fn = lambda flat: bound[0].likelihood_and_rewards(flat, bound[1])[1]
        self.pair_log_likelihood_fn = lambda flat: bound[0].pair_log_likelihood(flat, bound[1])
        self.action_description = actions.description()

    def data_of(self, points=None, whitening=None) -> tuple[ContinuousModel, dict]:
        """``(model, data)`` for a run: the rewards monitored at ``points`` (indices of the
        evaluation points; None: all), over the whitened coordinates of ``whitening`` (a
        :class:`~valuewalk.continuous.whitening.Whitening`; None: the parameters)."""
        data = dict(self.model_data)
        if points is not None:
            data["points"] = jnp.asarray(points)
        if whitening is None:
            return self.model, data
        data.update(whitening_mode=jnp.asarray(whitening.mode),
                    whitening_factor=jnp.asarray(whitening.factor))
        return dataclasses.replace(self.model, whitened=True), data

    @property
    def num_evaluation_points(self) -> int:
        return len(self.data) if self.successors is None else len(self.successors.state_index)

    def map_fits(self, num_chains: int, seed: int) -> np.ndarray:
        """``[C, P]`` independent MAP fits from different initialisations: by Adam
        (``map_steps``), or for a linear Q-model and one fit by L-BFGS
        (:func:`fit_map_lbfgs`)."""
        if self.q_model.linear and num_chains == 1:
            return fit_map_lbfgs(self.model, self.init_params, seed, data=self.model_data)
        return fit_map(self.model, self.init_params, num_chains, seed, self.config.map_steps,
                       data=self.model_data)

    def log_normaliser_at(self, flat_draws: np.ndarray, observations: np.ndarray,
                          action_set: np.ndarray) -> np.ndarray:
        """Box actions: ``[D, B]``, the normaliser estimate on ``action_set [J, k]`` at
        ``observations [B, d]`` for each of ``flat_draws [D, P]``."""
        alpha, log_volume = self.config.rationality, self.box.log_volume
        on = jnp.asarray(action_set)

        @jax.jit
        def one(flat):
            return log_normaliser(alpha, self.q_on_set(self.unravel(flat), jnp.asarray(
                observations), on), log_volume)

        return np.stack([np.asarray(one(jnp.asarray(flat))) for flat in flat_draws])


def build_target(data: Transitions, action_space, config: ContinuousConfig,
                 successors: SuccessorSet | None = None) -> ContinuousTarget:
    """:class:`ContinuousTarget` for ``action_space`` an int (the number of Discrete actions) or
    an :class:`~valuewalk.continuous.box_actions.ActionBox`."""
    return ContinuousTarget(data, action_space, config, successors)

"""Q-models of continuous ValueWalk: ``Q_theta(s, a)`` as pure functions of a parameter pytree.

Every model sees the state standardised by the demonstrations' mean and sd, and an *action
input*: the one-hot vector of a Discrete action, or a Box action scaled to ``[-1, 1]^k``.

* ``mlp`` (the paper's model): an MLP on ``standardised state ⊕ action input`` with one
  output, every weight sampled. Its posterior's curvature changes from place to place (scale
  trade-offs between layers, tanh saturation, permutation and sign symmetries), so no fixed
  metric whitens it.
* ``features``: linear in random Fourier features (Rahimi & Recht 2007) of the standardised
  state, ``phi(s) = sqrt(2 / F) cos(s Omega / l + b)`` with ``Omega ~ N(0, I) [d, F]``,
  ``b ~ U(0, 2 pi) [F]`` drawn once from ``feature_seed``: ``Q(s, a) = k phi(s)^T w_a + c_a``
  for Discrete actions, ``k`` the output scale ``feature_scale`` (1 unless chosen); for Box
  actions the features are of ``(state, action input)`` jointly and
  ``Q(s, a) = k phi(s, a)^T w + c``. ``l`` is ``feature_lengthscale`` in standardised units.
  Under a ``N(0, sigma^2)`` prior on ``w``, ``phi^T w`` is a finite approximation of a GP on Q
  with an RBF kernel of length-scale ``l``.
* ``last-layer``: the hidden layers of one MAP fit of the ``mlp`` model are frozen (the same
  for every chain, so that R-hat compares like with like), the output layer ``(w, c)`` is
  sampled: a features model whose features were learnt.
* ``linearised``: the paper's network fitted to one MAP ``theta*`` of the ValueWalk density
  (the ``mlp`` target: GP prior, Boltzmann likelihood, weight prior) and linearised there,
  ``Q(s, a; theta) = Q(s, a; theta*) + J(s, a) (theta - theta*)``, every weight sampled
  (the linearised-Laplace model of Immer, Korzepa and Bauer, AISTATS 2021; here its posterior
  is sampled, not approximated). It equals the network at ``theta*`` and is linear in
  ``theta``; ``J (theta - theta*)`` is a Jacobian-vector product (``jax.jvp``), no Jacobian is
  stored.
* ``linearised-features``: ``linearised`` plus a ``features`` term, whose weights start at 0
  (the spread away from the data that the network's Jacobian does not give).

The linear models (``features``, ``last-layer``, ``linearised``): with the greedy action at
every successor fixed, the rewards at the evaluation points are linear in the parameters, so
the GP term is Gaussian in them and the Boltzmann term concave; the posterior is log-concave
inside each greedy cell and continuous across cells, and a dense Laplace factor at the MAP
whitens it (:func:`valuewalk.continuous.whitening.laplace_whitening`).

What the weight prior ``N(0, weight_prior_std^2)`` on every sampled parameter does to each:
``mlp``: makes the posterior proper (the reward prior alone leaves symmetric and flat
directions of the weights unbounded); the network's scale comes mostly from its hidden units.
``features``: with ``phi(s)^T phi(s) ~ 1``, ``Q(., a) - c_a`` is a GP of variance about
``weight_prior_std^2`` whatever the number of features, so the prior bounds how far Q can
spread across states, and how deterministic a Boltzmann expert can look (an action gap of
``g`` needs ``alpha g`` nats). For a linear model this prior is not weak. ``last-layer``: the
same for the frozen hidden units' span. ``linearised``: a Gaussian on the whole weight vector
``theta`` (not on ``theta - theta*``), so the linearisation point is where the network's MAP
left it, and the spread away from it is the prior's and the data's.

A model is built by its class in :data:`Q_MODELS` (name -> :class:`QModelType` subclass, the only
table: the config check, the CLI's choices, the jobs and ``reward predict`` read it), which
returns a :class:`QModel` of pure functions. Its ``description`` is recorded with the posterior
(with the frozen network of ``last-layer`` or the linearisation point of ``linearised`` in
``constant_data["frozen_layers"]``), and the class's ``rebuild`` makes the same function from the
file (:func:`valuewalk.continuous.valuewalk.q_model_from_posterior`). Adding a Q-model is one
subclass here and its entry in :data:`Q_MODELS`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from valuewalk.continuous.networks import ACTIVATIONS, init_mlp
from valuewalk.core.errors import InputError

__all__ = [
    "Q_MODELS", "QModel", "ModelInputs", "Fitter", "QModelType", "MLP", "Features", "LastLayer",
    "Linearised", "LinearisedFeatures", "NetworkForm", "FeaturesForm", "LastLayerForm",
    "LinearisedForm", "SumForm", "mlp_q_model",
    "fourier_basis", "features_q_model", "last_layer_q_model", "linearised_q_model",
    "sum_q_model", "network_sizes", "unflatten_layers",
]


class QModel(NamedTuple):
    """``Q_theta(s, a)`` as pure functions.

    Attributes
    ----------
    name : a key of :data:`Q_MODELS`.
    init : ``key -> params`` (a pytree; the chain moves over its flat vector).
    on_set : ``(params, states [..., d], action_inputs [J, e]) -> [..., J]``: Q of every state
        with every action of a set (the state part computed once for all J).
    at_pairs : ``(params, states [..., d], action_inputs [..., e]) -> [...]``: Q at pairs.
    linear : Q is linear in the params (whitened by the Laplace factor at the MAP).
    description : what rebuilds the model (JSON-serialisable), recorded with the posterior.
    frozen : a flat ``[F]`` array the model is built on and the file keeps (``last-layer``: its
        frozen hidden layers; ``linearised``: the linearisation point ``theta*``), else None.
    form : the model's functions with every array an argument: a hashable value whose
        ``on_set(arrays, params, states, inputs)`` and ``at_pairs(arrays, ...)`` are pure;
        equal forms compute the same functions, so a sampler's programs compiled for one serve
        another on arrays of the same shapes.
    arrays : the pytree of arrays ``form`` reads (the standardisation, the Fourier basis, the
        frozen layers, the linearisation point); ``on_set`` and ``at_pairs`` are ``form``'s
        with these bound.
    """

    name: str
    init: Callable[[Any], Any]
    on_set: Callable[[Any, jax.Array, jax.Array], jax.Array]
    at_pairs: Callable[[Any, jax.Array, jax.Array], jax.Array]
    linear: bool
    description: dict
    frozen: np.ndarray | None = None
    form: Any = None
    arrays: Any = None


def _q_model(name: str, init: Callable, form, arrays, linear: bool, description: dict,
             frozen: np.ndarray | None = None) -> QModel:
    """A :class:`QModel` of ``form`` with ``arrays`` bound into ``on_set`` and ``at_pairs``."""
    arrays = jax.tree.map(jnp.asarray, arrays)
    return QModel(name, init,
                  lambda params, states, inputs: form.on_set(arrays, params, states, inputs),
                  lambda params, states, inputs: form.at_pairs(arrays, params, states, inputs),
                  linear, description, frozen, form, arrays)


def _standardise(arrays, states):
    return (states - arrays["shift"]) / arrays["scale"]


@dataclass(frozen=True)
class NetworkForm:
    """The paper's network over its params ``[(weights, bias), ...]``; arrays ``{"shift",
    "scale"}``. The first layer is applied as ``state @ W[:d] + action_input @ W[d:]``, so on
    a set the state part is computed once."""

    observation_dim: int
    activation: str

    def hidden(self, arrays, layers, states, action_inputs, on_set: bool):
        """The last hidden layer of ``layers`` (no output layer): ``[..., J, H]`` on a set,
        ``[..., H]`` at pairs."""
        activation = ACTIVATIONS[self.activation]
        weights, bias = layers[0]
        state_part = _standardise(arrays, states) @ weights[:self.observation_dim] + bias
        if on_set:
            state_part = state_part[..., None, :]
        out = activation(state_part + action_inputs @ weights[self.observation_dim:])
        for weights, bias in layers[1:]:
            out = activation(out @ weights + bias)
        return out

    def on_set(self, arrays, params, states, inputs):
        weights, bias = params[-1]
        return (self.hidden(arrays, params[:-1], states, inputs, True) @ weights + bias)[..., 0]

    def at_pairs(self, arrays, params, states, inputs):
        weights, bias = params[-1]
        return (self.hidden(arrays, params[:-1], states, inputs, False) @ weights
                + bias)[..., 0]


@dataclass(frozen=True)
class FeaturesForm:
    """Random Fourier features; arrays ``{"shift", "scale", "omega" [i, F], "phase" [F]}``
    (``omega`` already divided by the length-scale). Discrete: features of the state, params
    ``(w [F, A], c [A])``; Box: features of ``(state, action input)``, params ``(w [F],
    c [])``."""

    observation_dim: int
    discrete: bool
    amplitude: float

    def _state_angle(self, arrays, states):
        omega = arrays["omega"][:self.observation_dim]
        return _standardise(arrays, states) @ omega + arrays["phase"]

    def on_set(self, arrays, params, states, inputs):
        weights, bias = params
        if self.discrete:  # inputs: one-hot rows [J, A]
            features = self.amplitude * jnp.cos(self._state_angle(arrays, states))
            return (features @ weights + bias) @ inputs.T
        # cos(u + v) = cos u cos v - sin u sin v: two [.., F] x [F, J] products instead of
        # the cosine of a [.., J, F] angle (RESULTS.md, "box-action features")
        state_angle = self._state_angle(arrays, states)
        action_angle = inputs @ arrays["omega"][self.observation_dim:]  # [J, F]
        return self.amplitude * ((jnp.cos(state_angle) * weights) @ jnp.cos(action_angle).T
                                 - (jnp.sin(state_angle) * weights) @ jnp.sin(action_angle).T
                                 ) + bias

    def at_pairs(self, arrays, params, states, inputs):
        weights, bias = params
        if self.discrete:  # inputs [..., A]
            features = self.amplitude * jnp.cos(self._state_angle(arrays, states))
            return jnp.sum((features @ weights + bias) * inputs, axis=-1)
        angle = self._state_angle(arrays, states) + inputs @ arrays["omega"][self.observation_dim:]
        return self.amplitude * jnp.cos(angle) @ weights + bias


@dataclass(frozen=True)
class LastLayerForm:
    """The output layer ``(w [H], c [])`` over frozen hidden layers; arrays ``{"shift",
    "scale", "layers"}``."""

    network: NetworkForm

    def on_set(self, arrays, params, states, inputs):
        weights, bias = params
        return self.network.hidden(arrays, arrays["layers"], states, inputs, True) @ weights + bias

    def at_pairs(self, arrays, params, states, inputs):
        weights, bias = params
        return (self.network.hidden(arrays, arrays["layers"], states, inputs, False) @ weights
                + bias)


@dataclass(frozen=True)
class LinearisedForm:
    """The network linearised at ``arrays["centre"]`` (its layers): ``Q(centre) + J(centre)
    (params - centre)`` by ``jax.jvp``; arrays ``{"shift", "scale", "centre"}``."""

    network: NetworkForm

    def _linear(self, evaluate, arrays, params, states, inputs):
        centre = arrays["centre"]
        delta = jax.tree.map(jnp.subtract, params, centre)
        value, tangent = jax.jvp(lambda point: evaluate(arrays, point, states, inputs),
                                 (centre,), (delta,))
        return value + tangent

    def on_set(self, arrays, params, states, inputs):
        return self._linear(self.network.on_set, arrays, params, states, inputs)

    def at_pairs(self, arrays, params, states, inputs):
        return self._linear(self.network.at_pairs, arrays, params, states, inputs)


@dataclass(frozen=True)
class SumForm:
    """``Q = Q_first + Q_second`` over params ``(first's, second's)``; arrays ``(first's,
    second's)``."""

    first: Any
    second: Any

    def on_set(self, arrays, params, states, inputs):
        return (self.first.on_set(arrays[0], params[0], states, inputs)
                + self.second.on_set(arrays[1], params[1], states, inputs))

    def at_pairs(self, arrays, params, states, inputs):
        return (self.first.at_pairs(arrays[0], params[0], states, inputs)
                + self.second.at_pairs(arrays[1], params[1], states, inputs))


def mlp_q_model(config, observation_dim: int, action_dim: int, input_shift,
                input_scale) -> QModel:
    """The paper's network over all weights (layers ``d + e -> hidden_sizes -> 1``)."""
    sizes = (observation_dim + action_dim, *config.hidden_sizes, 1)
    return _q_model("mlp", lambda key: init_mlp(key, sizes),
                    NetworkForm(observation_dim, config.activation),
                    {"shift": input_shift, "scale": input_scale}, False,
                    {"name": "mlp", "hidden_sizes": list(config.hidden_sizes),
                     "activation": config.activation})


def fourier_basis(seed: int, input_dim: int, num_features: int) -> tuple[np.ndarray, np.ndarray]:
    """``(frequencies [input_dim, F], phases [F])`` of the random Fourier features, drawn from
    ``seed`` (NumPy's generator, so the same on every platform)."""
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(input_dim, num_features)),
            rng.uniform(0.0, 2.0 * math.pi, size=num_features))


def features_q_model(config, observation_dim: int, action_dim: int, input_shift, input_scale,
                     discrete: bool) -> QModel:
    """Random Fourier features (see the module docstring). Params ``(w, c)``: ``w [F, A]``,
    ``c [A]`` for Discrete actions (``action_dim`` = A), ``w [F]``, ``c []`` for Box ones."""
    count, lengthscale = config.num_features, config.feature_lengthscale
    scale = 1.0 if config.feature_scale is None else config.feature_scale
    input_dim = observation_dim if discrete else observation_dim + action_dim
    frequencies, phases = fourier_basis(config.feature_seed, input_dim, count)
    description = {"name": "features", "num_features": count,
                   "feature_lengthscale": lengthscale, "feature_seed": config.feature_seed,
                   "joint_state_action": not discrete}
    if scale != 1.0:
        description["feature_scale"] = scale

    def init(key):
        if discrete:
            return (jax.random.normal(key, (count, action_dim)) / math.sqrt(count),
                    jnp.zeros(action_dim))
        return jax.random.normal(key, (count,)) / math.sqrt(count), jnp.zeros(())

    arrays = {"shift": input_shift, "scale": input_scale, "omega": frequencies / lengthscale,
              "phase": phases}
    return _q_model("features", init,
                    FeaturesForm(observation_dim, discrete, scale * math.sqrt(2.0 / count)),
                    arrays, True, description)


def last_layer_q_model(config, observation_dim: int, action_dim: int, input_shift, input_scale,
                       frozen_layers) -> QModel:
    """The output layer ``(w [H], c [])`` over the frozen hidden layers ``frozen_layers`` (a
    list of ``(weights, bias)``, the MAP network's without its output layer)."""
    layers = [(np.asarray(w), np.asarray(b)) for w, b in frozen_layers]
    width = int(layers[-1][1].shape[0])
    frozen = np.concatenate([np.concatenate([np.ravel(w), np.ravel(b)]) for w, b in layers])

    def init(key):
        return jax.random.normal(key, (width,)) / math.sqrt(width), jnp.zeros(())

    description = {"name": "last-layer", "hidden_sizes": list(config.hidden_sizes),
                   "activation": config.activation, "frozen_seed": config.feature_seed}
    return _q_model("last-layer", init,
                    LastLayerForm(NetworkForm(observation_dim, config.activation)),
                    {"shift": input_shift, "scale": input_scale, "layers": layers}, True,
                    description, frozen)


def unflatten_layers(flat: np.ndarray, sizes: tuple[int, ...]) -> list:
    """The inverse of the flattening in :func:`last_layer_q_model`: ``(weights [i, o], bias
    [o])`` for the consecutive sizes."""
    layers, offset = [], 0
    for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
        weights = flat[offset:offset + fan_in * fan_out].reshape(fan_in, fan_out)
        offset += fan_in * fan_out
        layers.append((weights, flat[offset:offset + fan_out]))
        offset += fan_out
    return layers


def network_sizes(config, inputs: ModelInputs, output: bool = True) -> tuple[int, ...]:
    """The layer sizes of the paper's network on these inputs (with or without the output)."""
    sizes = (inputs.observation_dim + inputs.action_dim, *config.hidden_sizes)
    return (*sizes, 1) if output else sizes


def linearised_q_model(config, inputs: ModelInputs, point) -> QModel:
    """The paper's network linearised at ``point`` (its layers ``[(weights, bias), ...]``, the
    output layer included): ``Q(theta) = Q(point) + J(point) (theta - point)`` by
    ``jax.jvp``. Params: the network's own pytree; ``init`` returns ``point`` (the MAP fit
    of the linear model starts there, where it is already stationary up to the network MAP's
    own tolerance)."""
    centre = [(jnp.asarray(w), jnp.asarray(b)) for w, b in point]
    flat, _ = ravel_pytree(centre)
    description = {"name": "linearised", "hidden_sizes": list(config.hidden_sizes),
                   "activation": config.activation, "frozen_seed": config.feature_seed}
    arrays = {"shift": inputs.input_shift, "scale": inputs.input_scale, "centre": centre}
    return _q_model("linearised", lambda key: centre,
                    LinearisedForm(NetworkForm(inputs.observation_dim, config.activation)),
                    arrays, True, description, np.asarray(flat))


class ModelInputs(NamedTuple):
    """What every Q-model is built on: the state's dimension, the action input's width (the
    number of Discrete actions, one-hot, or the Box's dimension), the standardisation of the
    state (``(s - input_shift) / input_scale``) and whether the actions are Discrete."""

    observation_dim: int
    action_dim: int
    input_shift: np.ndarray
    input_scale: np.ndarray
    discrete: bool


class Fitter(NamedTuple):
    """What a Q-model fitted to the data needs of the target
    (:func:`valuewalk.continuous.target.build_q_model` supplies it).

    map_network : ``config -> layers``: one MAP fit of the ``mlp`` target with ``config``'s
        network, from ``config.feature_seed``, as ``[(weights [i, o], bias [o]), ...]``.
    feature_lengthscale : ``config -> {"lengthscale": best, "scores": {...}}``: the held-out
        rule of :func:`valuewalk.continuous.target.choose_feature_lengthscale`.
    feature_scale : ``config -> {"scale": best, "scores": {...}}``: the same rule over output
        scales (:func:`valuewalk.continuous.target.choose_feature_scale`).
    """

    map_network: Callable[[Any], list]
    feature_lengthscale: Callable[[Any], dict]
    feature_scale: Callable[[Any], dict]


class QModelType:
    """One Q-model: how to check its settings, build it on data, and rebuild it from a posterior
    file. Subclasses set ``name``, ``summary`` (one line for ``--help``) and ``linear``."""

    name: str = ""
    summary: str = ""
    linear: bool = False
    needs_hidden_layer: bool = True

    @classmethod
    def check(cls, config) -> None:
        """One-line :class:`~valuewalk.core.errors.InputError` for settings this model
        cannot take."""
        if cls.needs_hidden_layer and (not config.hidden_sizes or min(config.hidden_sizes) < 1):
            raise InputError(f"the {cls.name} Q-model needs a network with a hidden layer of "
                             f"positive sizes, got hidden sizes {tuple(config.hidden_sizes)}",
                             "hidden_sizes")

    @classmethod
    def build(cls, config, inputs: ModelInputs, fitter: Fitter) -> QModel:
        raise NotImplementedError

    @classmethod
    def rebuild(cls, config, description: dict, inputs: ModelInputs,
                frozen: np.ndarray | None) -> QModel:
        raise NotImplementedError


class MLP(QModelType):
    name, linear = "mlp", False
    summary = "the paper's network, every weight sampled"

    @classmethod
    def build(cls, config, inputs, fitter):
        return mlp_q_model(config, inputs.observation_dim, inputs.action_dim,
                           inputs.input_shift, inputs.input_scale)

    @classmethod
    def rebuild(cls, config, description, inputs, frozen):
        return cls.build(config, inputs, None)


class Features(QModelType):
    name, linear, needs_hidden_layer = "features", True, False
    summary = "linear in random Fourier features of the state"

    @classmethod
    def build(cls, config, inputs, fitter):
        scores = {}
        if config.feature_lengthscale is None:  # at the given scale, or 1 while it is chosen
            choice = fitter.feature_lengthscale(dataclasses.replace(
                config, feature_scale=config.feature_scale or 1.0))
            config = dataclasses.replace(config, feature_lengthscale=choice["lengthscale"])
            scores["lengthscale_scores"] = {
                f"{length:g}": score for length, score in choice["scores"].items()}
        if config.feature_scale is None:
            choice = fitter.feature_scale(config)
            config = dataclasses.replace(config, feature_scale=choice["scale"])
            scores["scale_scores"] = {
                f"{scale:g}": score for scale, score in choice["scores"].items()}
        model = features_q_model(config, inputs.observation_dim, inputs.action_dim,
                                 inputs.input_shift, inputs.input_scale, inputs.discrete)
        model.description.update(scores)
        return model

    @classmethod
    def rebuild(cls, config, description, inputs, frozen):
        config = dataclasses.replace(config,
                                     feature_lengthscale=description["feature_lengthscale"],
                                     feature_scale=description.get("feature_scale", 1.0))
        return features_q_model(config, inputs.observation_dim, inputs.action_dim,
                                inputs.input_shift, inputs.input_scale, inputs.discrete)


class LastLayer(QModelType):
    name, linear = "last-layer", True
    summary = "the output layer of a frozen MAP network"

    @classmethod
    def build(cls, config, inputs, fitter):
        layers = fitter.map_network(config)[:-1]
        return last_layer_q_model(config, inputs.observation_dim, inputs.action_dim,
                                  inputs.input_shift, inputs.input_scale, layers)

    @classmethod
    def rebuild(cls, config, description, inputs, frozen):
        layers = unflatten_layers(frozen, network_sizes(config, inputs, output=False))
        return last_layer_q_model(config, inputs.observation_dim, inputs.action_dim,
                                  inputs.input_shift, inputs.input_scale, layers)


class Linearised(QModelType):
    name, linear = "linearised", True
    summary = "the paper's network linearised at its MAP, every weight sampled"

    @classmethod
    def build(cls, config, inputs, fitter):
        return linearised_q_model(config, inputs, fitter.map_network(config))

    @classmethod
    def rebuild(cls, config, description, inputs, frozen):
        return linearised_q_model(config, inputs,
                                  unflatten_layers(frozen, network_sizes(config, inputs)))


def sum_q_model(name: str, first: QModel, second: QModel, description: dict) -> QModel:
    """``Q = Q_first + Q_second`` over the params ``(first's, second's)``; linear where both
    are; ``frozen`` is the first's."""
    return _q_model(name, lambda key: (first.init(key), second.init(key)),
                    SumForm(first.form, second.form), (first.arrays, second.arrays),
                    first.linear and second.linear, description, first.frozen)


class LinearisedFeatures(QModelType):
    """``linearised`` plus a ``features`` term: the network's fit at its MAP, and random
    Fourier features for the spread away from the data (their weights start at 0; their
    length-scale and scale as ``features``' own, chosen by its rules where not given)."""

    name, linear = "linearised-features", True
    summary = "the linearised network plus random Fourier features of the state"

    @classmethod
    def build(cls, config, inputs, fitter):
        features = Features.build(config, inputs, fitter)
        return cls._combine(config, inputs, fitter.map_network(config), features)

    @classmethod
    def rebuild(cls, config, description, inputs, frozen):
        features = Features.rebuild(config, description["features"], inputs, None)
        return cls._combine(config, inputs,
                            unflatten_layers(frozen, network_sizes(config, inputs)), features)

    @staticmethod
    def _combine(config, inputs, point, features: QModel) -> QModel:
        network = linearised_q_model(config, inputs, point)
        start = features.init

        def zero_start(key):  # the sum starts at the network's MAP, the features at 0
            return jax.tree.map(jnp.zeros_like, start(key))

        description = {**network.description, "name": LinearisedFeatures.name,
                       "features": features.description}
        return sum_q_model(LinearisedFeatures.name, network, features._replace(init=zero_start),
                           description)


#: name -> :class:`QModelType` subclass: the one table of Q-models (the config check, the
#: CLI's ``--q-model`` choices, the jobs and the posterior file's rebuild read it).
Q_MODELS: dict[str, type[QModelType]] = {
    model.name: model for model in (MLP, Features, LastLayer, Linearised, LinearisedFeatures)}

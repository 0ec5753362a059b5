"""Continuous-state ValueWalk (paper Algorithm 2): MCMC over the parameters of a Q-model.

The model is :class:`valuewalk.continuous.target.ContinuousModel` (log density, rewards at the
evaluation points), built with its data by :class:`~valuewalk.continuous.target.
ContinuousTarget` from the Q-model (:mod:`valuewalk.continuous.q_models`), the action space, the
successors and the GP prior. The sampler runs through the one sampling path
(:func:`valuewalk.core.sampling.infer`: the kernel of the sampler's config, chains, warmup,
checkpoints, resume), the data an argument of every compiled program, so a second run of an
equal model on data of the same shapes compiles nothing.

* ``mlp`` (the paper's network): chains start at independent MAP fits (Adam from different
  initialisations), so that they explore different modes of the weight posterior rather
  than one, and move over the weights themselves.
* ``features`` and ``last-layer`` (linear in their parameters): one MAP fit, the dense Laplace
  factor there (:mod:`valuewalk.continuous.whitening`), and chains over the whitened
  coordinates ``z`` started at independent ``N(0, I)`` draws, i.e. at draws of the Laplace
  approximation. The draws are stored as the model's parameters ``theta = mode + F z``.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field

import arviz as az
import jax.numpy as jnp
import numpy as np

from valuewalk.continuous.config import ContinuousConfig
from valuewalk.continuous.successors import SuccessorSet
from valuewalk.continuous.target import ContinuousTarget, build_target
from valuewalk.continuous.whitening import Whitening, laplace_whitening
from valuewalk.core.checkpoints import digest
from valuewalk.core.driver import ChainConfig
from valuewalk.core.kernels.mams import MAMSConfig
from valuewalk.core.kernels.mclmc import MCLMCConfig
from valuewalk.core.kernels.nuts import NUTSConfig
from valuewalk.core.precision import require_x64
from valuewalk.core.results import inference_data, run_attrs, sample_stats_of
from valuewalk.core.sampling import infer
from valuewalk.data.transitions import Transitions

# the rewards the convergence rule is checked on (and the file stores): all evaluation points
# up to this many, else a random subset of this size (seed MONITORED_POINTS_SEED)
MONITORED_REWARD_POINTS = 1000
MONITORED_POINTS_SEED = 0

__all__ = ["ContinuousConfig", "ContinuousRun", "MONITORED_REWARD_POINTS", "monitored_points",
           "q_model_from_posterior", "sample_continuous", "starting_positions"]


def monitored_points(count: int, size: int = MONITORED_REWARD_POINTS) -> tuple[np.ndarray, str]:
    """``(indices, rule)``: the evaluation points whose rewards are stored and checked for
    convergence, all ``count`` of them up to ``size``, else ``size`` drawn without replacement
    by NumPy's generator of seed ``MONITORED_POINTS_SEED`` (sorted); ``rule`` says which, for
    the file and the terminal."""
    if count <= size:
        return np.arange(count), f"all {count} evaluation points"
    chosen = np.sort(np.random.default_rng(MONITORED_POINTS_SEED).choice(count, size, False))
    return chosen, (f"a random subset of {size} of the {count} evaluation points "
                    f"(seed {MONITORED_POINTS_SEED})")


def starting_positions(target: ContinuousTarget, num_chains: int, seed: int
                       ) -> tuple[np.ndarray, Whitening | None]:
    """``(initial [C, P], whitening)``: the chains' starts in the sampler's coordinates.

    ``mlp``: ``num_chains`` independent MAP fits, no whitening. Linear Q-models: one MAP fit,
    its Laplace whitening, and standard normal starts in the whitened coordinates.
    """
    if not target.q_model.linear:
        return target.map_fits(num_chains, seed), None
    mode = target.map_fits(1, seed)[0]
    whitening = laplace_whitening(target.model, mode, target.config.weight_prior_std ** -2,
                                  target.model_data)
    starts = np.random.default_rng(seed + 7).normal(size=(num_chains, mode.size))
    return starts, whitening


@dataclass(frozen=True)
class ContinuousRun:
    """What :func:`sample_continuous` returns besides the InferenceData."""

    theta: np.ndarray  # [C, N, P], the Q-model's parameters
    target: ContinuousTarget = field(repr=False)
    whitening: Whitening | None = field(default=None, repr=False)


def sample_continuous(data: Transitions, action_space, config: ContinuousConfig,
                      chains: ChainConfig = ChainConfig(),
                      sampler: NUTSConfig | MAMSConfig | MCLMCConfig = NUTSConfig(),
                      checkpoint_path: str | os.PathLike | None = None,
                      extra_attrs: dict | None = None,
                      successors: SuccessorSet | None = None,
                      stored_reward_points: int = MONITORED_REWARD_POINTS,
                      ) -> tuple[az.InferenceData, ContinuousRun]:
    """Draws of the Q-model's parameters by NUTS, or MAMS when ``sampler`` is a
    :class:`~valuewalk.core.kernels.configs.MAMSConfig`, or unadjusted MCLMC (biased, see
    :mod:`valuewalk.core.kernels.mclmc`) when it is a
    :class:`~valuewalk.core.kernels.configs.MCLMCConfig`.

    Returns an InferenceData whose ``posterior`` holds ``theta [chain, draw, weight]`` and
    ``reward [chain, draw, point]`` at the evaluation points of :func:`monitored_points` (all
    up to ``stored_reward_points``, else a fixed random subset of that size; their indices in
    ``posterior.attrs["reward_points"]``, the rule in ``attrs["reward_points_rule"]``, their
    GP inputs, state ⊕ action, in ``constant_data["reward_inputs"] [point, input]``): the
    convergence rule (R-hat, ESS) is checked on these rewards. Returns it and the run
    itself. ``action_space``: the number of Discrete actions, or an
    :class:`~valuewalk.continuous.box_actions.ActionBox`. ``successors``: see
    :class:`~valuewalk.continuous.target.ContinuousTarget` (None: the empirical successors).
    ``posterior.attrs["q_model"]`` describes the Q-model (JSON), and the array it is built on
    (``last-layer``'s frozen hidden layers, ``linearised``'s linearisation point) is in
    ``constant_data["frozen_layers"]``; with a linear Q-model
    ``constant_data`` also holds the whitening (``whitening_mode``, ``whitening_factor``).
    """
    require_x64()
    start = time.perf_counter()
    target = build_target(data, action_space, config, successors)
    initial, whitening = starting_positions(target, chains.num_chains, chains.seed)
    setup_seconds = time.perf_counter() - start
    fingerprint = digest(data.observations, data.actions, data.next_observations,
                         data.terminated, config, action_space,
                         *(() if successors is None else tuple(successors)))
    points, points_rule = monitored_points(target.num_evaluation_points, stored_reward_points)
    model, model_data = target.data_of(points, whitening)
    sampled = infer(model, model_data, initial, sampler, chains, fingerprint, checkpoint_path,
                    split_vmapped_chains=True,  # faster on 2 cores (RESULTS.md, "devices")
                    derived=("pair_log_likelihood",))
    run, kernel_name = sampled.run, sampled.kernel.name
    theta = (np.asarray(run.draws["position"]) if whitening is None
             else np.asarray(whitening.position(run.draws["position"])))
    constant_data = {"reward_inputs": target.evaluation_inputs[points]}
    constant_dims = {"reward_inputs": ["point", "input"]}
    if target.q_model.frozen is not None:
        constant_data["frozen_layers"] = target.q_model.frozen
        constant_dims["frozen_layers"] = ["frozen_weight"]
    if whitening is not None:
        constant_data.update(whitening_mode=whitening.mode, whitening_factor=whitening.factor)
        constant_dims.update(whitening_mode=["weight"], whitening_factor=["weight", "z"])
    posterior = inference_data(
        {"theta": theta, "reward": run.monitored}, {"theta": ["weight"], "reward": ["point"]},
        sample_stats=sample_stats_of(run.draws), method="valuewalk",
        constant_data=constant_data, constant_dims=constant_dims,
        configs={"model": config, "chains": chains, kernel_name: sampler}, seed=chains.seed,
        observed_data={"observation": data.observations, "action": data.actions},
        log_likelihood={"action": sampled.values["pair_log_likelihood"].astype(np.float32)},
        observed_dims={"observation": ["pair", "observation_dim"],
                       "action": ["pair"] if data.action_dim is None else ["pair", "action_dim"]},
        warmup_seconds=setup_seconds + run.warmup_seconds, draw_seconds=run.sampling_seconds,
        extra_attrs={
            "reward_points": json.dumps(points.tolist()),
            "reward_points_rule": points_rule,
            "sampler": kernel_name,
            "q_model": json.dumps(target.q_model.description),
            "successors": "empirical" if successors is None else
                          f"{successors.kind}, {successors.next_observations.shape[1]} per pair",
            "input_shift": json.dumps(target.input_shift.tolist()),
            "input_scale": json.dumps(target.input_scale.tolist()),
            "action_space": json.dumps(target.action_description),
            **run_attrs(run),
            **(extra_attrs or {}),
        })
    return posterior, ContinuousRun(theta, target, whitening)


def q_model_from_posterior(posterior: az.InferenceData):
    """``(q_model, theta [C, N, P], action_inputs)`` rebuilt from a posterior file of
    :func:`sample_continuous`: the same ``Q_theta`` as the run's (its configuration, input
    standardisation, Fourier basis or frozen network are all in the file).

    ``action_inputs(actions)`` turns Discrete actions ``[...]`` or Box actions ``[..., k]``
    into the Q-model's action inputs; ``q_model.on_set(params, states, action_inputs(set))``
    and ``q_model.at_pairs(...)`` then evaluate Q, with ``params`` from
    ``jax.flatten_util.ravel_pytree(q_model.init(key))[1](theta[c, n])``.
    """
    from valuewalk.continuous.q_models import Q_MODELS, ModelInputs

    attrs = posterior.posterior.attrs
    config = ContinuousConfig(**{
        key: tuple(value) if key == "hidden_sizes" else value
        for key, value in json.loads(attrs["configuration"])["model"].items()})
    description = json.loads(attrs["q_model"])
    shift = np.asarray(json.loads(attrs["input_shift"]))
    scale = np.asarray(json.loads(attrs["input_scale"]))
    space = json.loads(attrs["action_space"])
    dimension = shift.size
    if "discrete" in space:
        count = int(space["discrete"])
        action_dim = count
        action_inputs = lambda actions: jnp.eye(count)[jnp.asarray(actions)]  # noqa: E731
    else:
        low, high = np.asarray(space["low"]), np.asarray(space["high"])
        action_dim = low.size
        action_inputs = lambda actions: (  # noqa: E731
            (jnp.asarray(actions) - (low + high) / 2) / ((high - low) / 2))
    inputs = ModelInputs(dimension, action_dim, shift, scale, "discrete" in space)
    frozen = (posterior.constant_data["frozen_layers"].values
              if "constant_data" in posterior and "frozen_layers" in posterior.constant_data
              else None)
    model = Q_MODELS[description["name"]].rebuild(config, description, inputs, frozen)
    return model, posterior.posterior["theta"].values, action_inputs


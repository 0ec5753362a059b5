"""Tabular ValueWalk from MDP and demonstrations to an InferenceData, in one call."""

from __future__ import annotations

import os
import time
from typing import Any, NamedTuple

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.core.driver import ChainConfig
from valuewalk.core.kernels.configs import DHMCConfig
from valuewalk.core.kernels.nuts import NUTSConfig
from valuewalk.core.precision import require_x64
from valuewalk.core.sampling import infer
from valuewalk.data.demonstrations import Demonstrations
from valuewalk.tabular.inference.valuewalk import ValueWalkConfig
from valuewalk.tabular.inference.valuewalk.target import prepare, target_functions
from valuewalk.tabular.likelihood import (
    demonstrated_pairs,
    likelihood_groups,
    per_pair_of_q_draws,
)
from valuewalk.tabular.mdp import MDPStructure, TabularMDP
from valuewalk.tabular.mdp.bellman import SparseMDP, support_entries
from valuewalk.tabular.mdp.dynamics import (
    DynamicsConfig,
    dynamics_record,
    filled_greedy_share,
    model_for,
)
from valuewalk.tabular.model import ModelConfig, fingerprint
from valuewalk.tabular.priors import RewardLogPrior
from valuewalk.tabular.results import dense_transition_array, tabular_inference_data

__all__ = ["CHAIN_VARIABLE_NAMES", "WarmStart", "WARM_METRIC_DRAWS", "warm_parameters",
           "sample_posterior", "sample_warm"]

CHAIN_VARIABLE_NAMES = {"state": "value", "state-action": "q",
                        "state-action-state": "transition_value"}


class WarmStart(NamedTuple):
    """Where a run's chains ended: the last draw of each chain's chain variable
    ``[C, *shape]`` (V or Q, not the whitened position, so that a run on other data, whose
    whitening differs, can start there), the sampler's tuned parameters per chain
    (:attr:`~valuewalk.core.driver.ChainRun.parameters`: NUTS's step size and inverse mass
    matrix), and the run's draws of the chain variable ``[N, *shape]`` (chains pooled), or
    None. Each run rebuilds its whitened coordinates at its own MAP and Laplace factor, so a
    run that starts here takes its NUTS mass matrix from these draws' covariance in its own
    coordinates (:func:`warm_parameters`), not the earlier run's matrix, which was the
    covariance in the earlier coordinates."""

    chain_variable: np.ndarray
    parameters: Any
    draws: np.ndarray | None = None


WARM_METRIC_DRAWS = 1000  # the most of a warm start's draws its mass matrix is estimated from


def warm_parameters(warm_start: WarmStart, position_fn, dense: bool):
    """The parameters a run starts from: ``warm_start.parameters`` with, where it holds
    draws and the parameters a mass matrix, the inverse mass matrix of the draws'
    positions under ``position_fn`` (this run's whitened coordinates): their variance (dense:
    covariance) regularised as Stan's Welford estimate is, ``n / (n + 5)`` of it plus
    ``1e-3 * 5 / (n + 5)`` on the diagonal, the same for every chain."""
    parameters = warm_start.parameters
    if warm_start.draws is None or not hasattr(parameters, "inverse_mass_matrix"):
        return parameters
    draws = warm_start.draws
    keep = np.unique(np.linspace(0, len(draws) - 1, min(len(draws), WARM_METRIC_DRAWS))
                     .astype(int))
    positions = np.asarray(jax.vmap(lambda v: position_fn(v).ravel())(jnp.asarray(
        draws[keep])))
    count = len(positions)
    if dense:
        estimate = np.cov(positions, rowvar=False).reshape(positions.shape[1], -1)
    else:
        estimate = positions.var(axis=0, ddof=1)
    shrink = count / (count + 5.0)
    regularised = shrink * estimate + 1e-3 * (1 - shrink) * (
        np.eye(positions.shape[1]) if dense else 1.0)
    chains = np.asarray(parameters.inverse_mass_matrix).shape[0]
    inverse_mass = np.broadcast_to(regularised, (chains, *regularised.shape)).astype(
        np.asarray(parameters.inverse_mass_matrix).dtype)
    return parameters._replace(inverse_mass_matrix=jnp.asarray(inverse_mass))


def sample_warm(
    mdp: TabularMDP,
    demos: Demonstrations,
    model: ModelConfig = ModelConfig(),
    valuewalk: ValueWalkConfig = ValueWalkConfig(),
    chains: ChainConfig = ChainConfig(),
    nuts: NUTSConfig | DHMCConfig = NUTSConfig(),
    warm_start: WarmStart | None = None,
) -> tuple[az.InferenceData, WarmStart]:
    """:func:`sample_posterior` that starts from ``warm_start`` (None: as
    :func:`sample_posterior`, with its tuning warmup) and returns, besides the posterior, the
    warm start of the next run. From a warm start the chains start at its chain variables
    (mapped to this run's whitened coordinates) and the warmup is ``chains.num_warmup``
    iterations from its parameters: NUTS takes its mass matrix from the earlier run's draws in
    this run's coordinates (:func:`warm_parameters`) and re-tunes its step size from the
    earlier one by dual averaging, DHMC takes discarded steps (:func:`valuewalk.core.driver.
    run_chains`). The draws after the warmup are a fixed kernel's, so the run is as exact as a
    fresh one. Known dynamics only. ``posterior.attrs["warm_start"]`` says which it was."""
    require_x64()
    return _sample(mdp, demos, model, valuewalk, chains, nuts, None, None, DynamicsConfig(),
                   warm_start)


def sample_posterior(
    mdp: TabularMDP | MDPStructure,
    demos: Demonstrations,
    model: ModelConfig = ModelConfig(),
    valuewalk: ValueWalkConfig = ValueWalkConfig(),
    chains: ChainConfig = ChainConfig(),
    nuts: NUTSConfig | DHMCConfig = NUTSConfig(),
    log_prior: RewardLogPrior | None = None,
    checkpoint_path: str | os.PathLike | None = None,
    dynamics: DynamicsConfig = DynamicsConfig(),
) -> az.InferenceData:
    """Sample the ValueWalk reward posterior.

    Returns an InferenceData whose ``posterior`` holds ``reward`` ``[chain, draw, state]`` (or
    ``[..., state, action]``, or ``[..., state, action, next_state]``) and the chain variable
    ``value`` (or ``q``, or ``transition_value``) of the same dims; ``nuts`` is the sampler
    (NUTS, or a :class:`~valuewalk.core.kernels.configs.DHMCConfig` for discontinuous HMC,
    which reads the target's value alone); ``sample_stats`` holds the sampler's
    statistics and ``posterior.attrs["sampling_time"]`` the seconds of the whole run, set-up
    and compilation included.

    ``dynamics`` says where the transition probabilities come from
    (:mod:`valuewalk.tabular.mdp.dynamics`): ``mdp`` may then be an
    :class:`~valuewalk.tabular.mdp.MDPStructure` (sizes, discount, terminal states) and the
    demonstrations must carry ``next_states``. With ``bayesian`` dynamics the file also holds
    ``transitions`` draws (see
    :func:`valuewalk.tabular.inference.bayesian_dynamics.sample_joint_posterior`).

    Example
    -------
    >>> import valuewalk as vw
    >>> vw.enable_x64()
    >>> mdp, reward = vw.tabular.gridworld(3)
    >>> demos = vw.tabular.boltzmann_demonstrations(mdp, reward, num_pairs=50, rationality=1.0)
    >>> model = vw.tabular.ModelConfig(rationality=1.0)
    >>> posterior = sample_posterior(mdp, demos, model)  # doctest: +SKIP
    >>> posterior.posterior["reward"].mean(("chain", "draw"))  # doctest: +SKIP
    """
    require_x64()
    if dynamics.transitions == "bayesian":
        from valuewalk.tabular.inference.bayesian_dynamics import sample_joint_posterior

        return sample_joint_posterior(mdp, demos, model, valuewalk, chains, nuts, dynamics,
                                      log_prior, checkpoint_path)
    return _sample(mdp, demos, model, valuewalk, chains, nuts, log_prior, checkpoint_path,
                   dynamics)[0]


def _sample(mdp, demos, model, valuewalk, chains, nuts, log_prior, checkpoint_path, dynamics,
            warm_start: WarmStart | None = None) -> tuple[az.InferenceData, WarmStart]:
    """:func:`sample_posterior` (known or empirical dynamics), from ``warm_start`` where given,
    and the warm start its chains end at."""
    start = time.perf_counter()
    mdp, counts = model_for(mdp, demos, dynamics)
    target_model, data = prepare(mdp, demos, model, valuewalk, log_prior=log_prior)
    dimension = int(np.prod(target_model.shape))
    position_fn = target_functions(target_model, data).position_fn
    if warm_start is None:
        # Chains start around the MAP, dispersed by about one posterior sd in whitened
        # coordinates.
        rng = np.random.default_rng(chains.seed)
        center = np.asarray(position_fn(data["map_variable"])).ravel()
        initial = center[None] + rng.normal(size=(chains.num_chains, dimension))
    else:
        initial = np.stack([np.asarray(position_fn(jnp.asarray(variable))).ravel()
                            for variable in warm_start.chain_variable])
        warm_start = warm_start._replace(parameters=warm_parameters(
            warm_start, position_fn, getattr(nuts, "dense_mass", False)))
    pairs = demonstrated_pairs(mdp.terminal, demos)
    to_file = _file_layout(mdp, model)
    setup_seconds = time.perf_counter() - start
    sampled = infer(target_model, data, initial, nuts, chains,
                    fingerprint(mdp, demos, model, log_prior, valuewalk, dynamics),
                    checkpoint_path, derived=("chain_variable", "q_values"),
                    initial_parameters=None if warm_start is None else warm_start.parameters)
    q_values = sampled.values["q_values"]
    pair_log_likelihood = per_pair_of_q_draws(pairs, model.rationality, q_values)
    run = sampled.run
    attrs, constant, constant_dims = ({}, None, None) if counts is None else dynamics_record(
        counts, dynamics)
    if counts is not None:  # empirical: how often the greedy policy leans on a filled row
        attrs["filled_greedy_share"] = filled_greedy_share(
            q_values.reshape((-1,) + q_values.shape[2:]), counts, demos)
    chain_draws = np.asarray(sampled.values["chain_variable"])
    ended = WarmStart(chain_draws[:, -1], run.parameters,
                      chain_draws.reshape((-1,) + chain_draws.shape[2:]))
    return tabular_inference_data(
        run, to_file(run.monitored), to_file(sampled.values["chain_variable"]),
        CHAIN_VARIABLE_NAMES[model.reward_type],
        method="valuewalk" if nuts.name == "nuts" else f"valuewalk-{nuts.name}",
        configs={"model": model, "valuewalk": valuewalk, "chains": chains,
                 nuts.name: nuts, "dynamics": dynamics},
        seed=chains.seed, setup_seconds=setup_seconds,
        extra_attrs={"reference_policy": np.asarray(data["reference_policy"]).tolist(),
                     "determinant_used": (target_model.determinant if valuewalk.jacobian
                                          else "none"),
                     "surrogate_used": target_model.surrogate,
                     "correction_used": target_model.correction,
                     "whitening_used": target_model.whitening,
                     "warm_start": ("none" if warm_start is None else
                                    "the previous run's chains and parameters, "
                                    + (f"{chains.num_warmup} warmup iterations re-tuning "
                                       "the step size, the mass matrix from its draws"
                                       if nuts.name == "nuts" else
                                       f"{chains.num_warmup} discarded steps")),
                     **attrs},
        constant_data=constant, constant_dims=constant_dims,
        likelihood=likelihood_groups(pairs, demos, pair_log_likelihood)), ended


def _file_layout(mdp: TabularMDP, model: ModelConfig):
    """``[C, N, ...]`` draws of the chain's shape -> the posterior file's (dense for
    state-action-state rewards, see :mod:`valuewalk.tabular.results`)."""
    if model.reward_type != "state-action-state":
        return lambda draws: draws
    sparse = SparseMDP.from_mdp(mdp)
    s, a, k = support_entries(sparse)
    next_states = np.asarray(sparse.successor_indices)[s, a, k]
    return lambda draws: dense_transition_array(mdp, (s, a, next_states), draws)

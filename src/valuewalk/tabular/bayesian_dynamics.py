"""ValueWalk over values and transition probabilities jointly (``--transitions bayesian``).

The position is ``z = (u, theta)``: ``u`` the whitened chain variable (``V [S]`` or ``Q [S, A]``,
whitened as in :mod:`valuewalk.tabular.valuewalk` around the MAP of the Dirichlet-posterior-mean
MDP) and ``theta [F]`` the whitened free logits of ``P`` (:class:`~valuewalk.tabular.dynamics.
SimplexLayout`). The map ``(V, P) -> (R, P)`` is block triangular, so its log Jacobian is
``log|det(I - diag(c) P_pi)|`` with the sampled ``P``, and the joint log density is

    log p(R(V, P)) + sum_n log softmax(alpha Q(s_n, .))[a_n]       (reward prior, actions)
  + sum (C + xi) log p                                              (Dirichlet, triples, bijection)
  + log|det(I - diag(c) P_pi)|                                      (exact target only)

With the hard policy the determinant is smooth in ``P`` inside a greedy-policy cell and jumps
between cells: its gradient (``P`` only; it is zero in ``V``) drives the leapfrog steps, and
NUTS weighs every point by the exact value (see :mod:`valuewalk.core.kernels.nuts`). The warmup
adapts on a smooth guide whose determinant holds the MAP's greedy policy fixed.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.core.driver import ChainConfig
from valuewalk.core.errors import InputError
from valuewalk.core.kernels.nuts import NUTSConfig
from valuewalk.core.precision import require_x64
from valuewalk.core.sampling import Target, sample
from valuewalk.data.demonstrations import Demonstrations
from valuewalk.tabular.bellman import (
    SparseMDP,
    log_abs_det_jacobian,
    reward_from_q_values,
    reward_from_state_values,
)
from valuewalk.tabular.dynamics import (
    DynamicsConfig,
    SimplexLayout,
    as_structure,
    dirichlet_mean_mdp,
    dynamics_record,
    observed_transitions,
    simplex_layout,
    transition_log_density,
    transition_log_probabilities,
)
from valuewalk.tabular.likelihood import (
    demonstrated_pairs,
    likelihood_groups,
    pair_log_likelihood_fn,
)
from valuewalk.tabular.mdp import MDPStructure, TabularMDP
from valuewalk.tabular.model import (
    ModelConfig,
    boltzmann_log_likelihood_fn,
    fingerprint,
    log_prior_of,
)
from valuewalk.tabular.priors import RewardLogPrior
from valuewalk.tabular.results import tabular_inference_data
from valuewalk.tabular.valuewalk import ValueWalkConfig, build_target

__all__ = ["JointTarget", "build_joint_target", "sample_joint_posterior", "dense_transitions"]


class JointTarget(NamedTuple):
    """Pure functions of the flat joint position ``z [D + F]``.

    Attributes
    ----------
    logdensity_fn, guide_logdensity_fn : z -> scalar (module docstring).
    log_correction_fn : z -> ``logdensity - guide`` (for the per-draw correction).
    reward_fn : z -> reward [S] or [S, A]; chain_variable_fn : z -> V [S] or Q [S, A].
    transitions_fn : z -> P [S, A, K] on ``layout.successor_indices``.
    q_values_fn : z -> Q [S, A], the Q-values the likelihood reads.
    initial_center : float [D + F], the position of the MAP values and the Dirichlet mean.
    layout : the simplex layout; mean_mdp : the Dirichlet posterior-mean MDP.
    """

    logdensity_fn: Callable
    guide_logdensity_fn: Callable
    log_correction_fn: Callable
    reward_fn: Callable
    chain_variable_fn: Callable
    transitions_fn: Callable
    q_values_fn: Callable
    initial_center: np.ndarray
    layout: SimplexLayout
    mean_mdp: TabularMDP
    reference_policy: np.ndarray
    counts: np.ndarray


def build_joint_target(mdp: TabularMDP | MDPStructure, demos: Demonstrations,
                       model: ModelConfig, config: ValueWalkConfig, dynamics: DynamicsConfig,
                       log_prior: RewardLogPrior | None = None) -> JointTarget:
    if model.reward_type == "state-action-state":
        raise InputError("reward_type state-action-state needs transitions known or empirical",
                         field=("reward_type", "transitions"))
    structure = as_structure(mdp)
    counts, support = observed_transitions(structure, demos, dynamics)
    concentration = dynamics.dirichlet_concentration
    layout = simplex_layout(structure, counts, support, concentration)
    mean_mdp = dirichlet_mean_mdp(structure, counts, support, concentration)
    values = build_target(mean_mdp, demos, model, config, log_prior)  # whitening of V or Q
    prior = log_prior_of(model, log_prior)
    log_likelihood = boltzmann_log_likelihood_fn(mean_mdp, demos, model)
    continuation = jnp.asarray(structure.continuation)
    successor_indices = jnp.asarray(layout.successor_indices)
    temperature = config.temperature
    shape = values.map_variable.shape
    size = int(np.prod(shape))
    reference_weights = jax.nn.one_hot(jnp.asarray(values.reference_policy),
                                       structure.num_actions)
    _, determinant_layout = config.determinant_layout(layout.successor_indices, layout.valid)

    def pieces(z):
        variable = values.chain_variable_fn(z[:size].reshape(shape))
        log_p = transition_log_probabilities(layout, z[size:])
        sparse = SparseMDP(successor_indices, jnp.exp(log_p), continuation)
        if model.reward_type == "state":
            reward, q_values, weights = reward_from_state_values(sparse, variable, temperature)
        else:
            reward, weights = reward_from_q_values(sparse, variable, temperature)
            q_values = variable
        smooth = prior(reward) + log_likelihood(q_values) + transition_log_density(layout, log_p)
        return variable, log_p, sparse, reward, weights, smooth, q_values

    def logdensity_fn(z):
        _, _, sparse, _, weights, smooth, _ = pieces(z)
        if not config.jacobian:
            return smooth
        return smooth + log_abs_det_jacobian(sparse, weights, determinant_layout)

    def guide_logdensity_fn(z):
        _, _, sparse, _, weights, smooth, _ = pieces(z)
        if not config.jacobian:
            return smooth
        fixed = reference_weights if temperature is None else weights
        return smooth + log_abs_det_jacobian(sparse, fixed, determinant_layout)

    center = np.concatenate([np.asarray(values.position_fn(values.map_variable)).ravel(),
                             np.zeros(layout.num_free)])
    return JointTarget(
        logdensity_fn=logdensity_fn,
        guide_logdensity_fn=guide_logdensity_fn,
        log_correction_fn=lambda z: logdensity_fn(z) - guide_logdensity_fn(z),
        reward_fn=lambda z: pieces(z)[3],
        chain_variable_fn=lambda z: pieces(z)[0],
        transitions_fn=lambda z: jnp.exp(pieces(z)[1]),
        q_values_fn=lambda z: pieces(z)[6],
        initial_center=center,
        layout=layout,
        mean_mdp=mean_mdp,
        reference_policy=values.reference_policy,
        counts=counts,
    )


def sample_joint_posterior(
    mdp: TabularMDP | MDPStructure,
    demos: Demonstrations,
    model: ModelConfig = ModelConfig(),
    valuewalk: ValueWalkConfig = ValueWalkConfig(),
    chains: ChainConfig = ChainConfig(),
    nuts: NUTSConfig = NUTSConfig(),
    dynamics: DynamicsConfig = DynamicsConfig(transitions="bayesian"),
    log_prior: RewardLogPrior | None = None,
    checkpoint_path: str | os.PathLike | None = None,
):
    """Joint posterior draws of the rewards and the transition probabilities.

    ``demos`` must carry ``next_states``. The InferenceData's ``posterior`` holds ``reward``,
    the chain variable (``value`` or ``q``) and ``transitions`` ``[chain, draw, state, action,
    successor]`` (float32): ``P(successor_state[s, a, k] | s, a)``, with ``successor_state``
    in ``constant_data`` (the support; for ``support="all"`` simply ``k``). Convergence is
    judged on the rewards. :func:`dense_transitions` expands the draws to ``[.., S, A, S]``.
    """
    require_x64()
    if valuewalk.correction == "refraction":
        raise InputError("correction refraction needs transitions known or empirical; "
                         "bayesian dynamics use the guide", field=("correction", "transitions"))
    start = time.perf_counter()
    target = build_joint_target(mdp, demos, model, valuewalk, dynamics, log_prior)
    dimension = target.initial_center.shape[0]
    rng = np.random.default_rng(chains.seed)
    initial = target.initial_center[None] + rng.normal(size=(chains.num_chains, dimension))
    draw_correction = valuewalk.correction == "draw" and valuewalk.is_exact
    pairs = demonstrated_pairs(as_structure(mdp).terminal, demos)
    pair_log_likelihood = pair_log_likelihood_fn(pairs, model.rationality)
    setup_seconds = time.perf_counter() - start
    sampled = sample(
        Target(target.logdensity_fn, initial,
               fingerprint(target.mean_mdp, demos, model, log_prior, valuewalk, dynamics,
                           target.counts),
               monitored_fn=target.reward_fn,
               derived={"chain_variable": target.chain_variable_fn,
                        "transitions": target.transitions_fn,
                        "pair_log_likelihood": lambda z: pair_log_likelihood(
                            target.q_values_fn(z))},
               kernel_options={"guide_logdensity_fn": target.guide_logdensity_fn,
                               "log_correction_fn": target.log_correction_fn
                               if draw_correction else None}),
        nuts, chains, checkpoint_path)
    run = sampled.run
    attrs, constant, constant_dims = dynamics_record(target.counts, dynamics)
    data = tabular_inference_data(
        run, run.monitored, sampled.values["chain_variable"],
        "value" if model.reward_type == "state" else "q",
        method="valuewalk", configs={"model": model, "valuewalk": valuewalk, "chains": chains,
                                     "nuts": nuts, "dynamics": dynamics},
        seed=chains.seed, setup_seconds=setup_seconds,
        extra_attrs={"reference_policy": target.reference_policy.tolist(), **attrs},
        constant_data={**constant, "successor_state": target.layout.successor_indices.astype(
            np.int64)},
        constant_dims={**constant_dims, "successor_state": ["state", "action", "successor"]},
        likelihood=likelihood_groups(pairs, demos, sampled.values["pair_log_likelihood"]))
    transitions = sampled.values["transitions"].astype(np.float32)
    data.posterior["transitions"] = (("chain", "draw", "state", "action", "successor"),
                                     transitions)
    return data


def dense_transitions(data) -> np.ndarray:
    """``[C, N, S, A, S]`` transition draws of a bayesian-dynamics posterior file."""
    sparse = data.posterior["transitions"].values
    successors = data.constant_data["successor_state"].values
    chains, draws, num_states, num_actions, _ = sparse.shape
    dense = np.zeros((chains, draws, num_states, num_actions, num_states), sparse.dtype)
    s, a = np.meshgrid(np.arange(num_states), np.arange(num_actions), indexing="ij")
    for k in range(successors.shape[2]):
        np.add.at(dense, (slice(None), slice(None), s, a, successors[:, :, k]),
                  sparse[:, :, :, :, k])
    return dense

"""ValueWalk over values and transition probabilities jointly (``--transitions bayesian``).

The position is ``z = (u, theta)``: ``u`` the whitened chain variable (``V [S]`` or ``Q [S, A]``,
whitened as in :mod:`valuewalk.tabular.inference.valuewalk` around the MAP of the
Dirichlet-posterior-mean
MDP) and ``theta [F]`` the whitened free logits of ``P`` (:class:`~valuewalk.tabular.mdp.dynamics.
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
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.core.driver import ChainConfig
from valuewalk.core.errors import InputError
from valuewalk.core.kernels.nuts import NUTSConfig
from valuewalk.core.precision import require_x64
from valuewalk.core.sampling import infer
from valuewalk.data.demonstrations import Demonstrations
from valuewalk.tabular.inference.valuewalk import ValueWalkConfig
from valuewalk.tabular.inference.valuewalk.target import (
    ValueWalkModel,
    prepare,
    smooth_density,
    target_functions,
)
from valuewalk.tabular.likelihood import demonstrated_pairs, likelihood_groups
from valuewalk.tabular.mdp import MDPStructure, TabularMDP
from valuewalk.tabular.mdp.banded import BlockLayout
from valuewalk.tabular.mdp.bellman import (
    SparseMDP,
    log_abs_det_jacobian,
    reward_from_q_values,
    reward_from_state_values,
)
from valuewalk.tabular.mdp.dynamics import (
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
from valuewalk.tabular.model import ModelConfig, fingerprint
from valuewalk.tabular.priors import RewardLogPrior
from valuewalk.tabular.results import tabular_inference_data

__all__ = ["JointModel", "JointProblem", "prepare_joint", "sample_joint_posterior",
           "dense_transitions"]


@dataclass(frozen=True)
class JointModel:
    """The joint posterior of values and transition probabilities as a
    :class:`~valuewalk.core.model.Model` over ``z = (u [D], theta [F])`` (module docstring):
    the values part is the :class:`~valuewalk.tabular.inference.valuewalk.target.ValueWalkModel` of
    the
    Dirichlet-posterior-mean MDP (its whitening of ``u``, its prior and likelihood), and every
    array is data (:func:`prepare_joint`: the values model's data, the simplex layout, the
    continuation, the MAP's greedy policy, the distinct demonstrated pairs). Equal models on
    data of the same shapes share every compiled program.

    ``values``: ``reward``, ``chain_variable`` (V or Q), ``transitions [S, A, K]`` and
    ``pair_log_likelihood [M]`` of the distinct demonstrated pairs.
    """

    values_model: ValueWalkModel
    config: ValueWalkConfig
    reward_type: str
    size: int
    block_layout: tuple[int, int] | None = None
    draw_correction: bool = False
    monitored: str = "reward"

    def _determinant_layout(self, data) -> BlockLayout | None:
        if self.block_layout is None:
            return None
        arrays = data["block_layout"]
        return BlockLayout(arrays["slot_positions"], arrays["diagonal_positions"],
                           arrays["order"], *self.block_layout)

    def pieces(self, z, data):
        """``(variable, log_p, sparse, reward, weights, smooth, q_values)`` at ``z``."""
        values = target_functions(self.values_model, data["values"])
        shape = self.values_model.shape
        layout = data["simplex"]
        variable = values.chain_variable_fn(z[:self.size].reshape(shape))
        log_p = transition_log_probabilities(layout, z[self.size:])
        sparse = SparseMDP(layout.successor_indices, jnp.exp(log_p), data["continuation"])
        temperature = self.config.temperature
        if self.reward_type == "state":
            reward, q_values, weights = reward_from_state_values(sparse, variable, temperature)
        else:
            reward, weights = reward_from_q_values(sparse, variable, temperature)
            q_values = variable
        density_of, _ = smooth_density(self.values_model, data["values"])
        smooth = density_of(reward, q_values) + transition_log_density(layout, log_p)
        return variable, log_p, sparse, reward, weights, smooth, q_values

    def _density(self, z, data, guide: bool):
        _, _, sparse, _, weights, smooth, _ = self.pieces(z, data)
        if not self.config.jacobian:
            return smooth
        if guide and self.config.temperature is None:
            weights = data["reference_weights"]
        return smooth + log_abs_det_jacobian(sparse, weights, self._determinant_layout(data))

    def logdensity(self, position, data):
        return self._density(position, data, guide=False)

    def guide_logdensity(self, position, data):
        return self._density(position, data, guide=True)

    def values(self, position, data) -> dict:
        variable, log_p, _, reward, _, _, q_values = self.pieces(position, data)
        states, actions = data["pair_states"], data["pair_actions"]
        pair_log_likelihood = jax.nn.log_softmax(
            data["values"]["rationality"] * q_values[states], axis=-1)[
                jnp.arange(states.shape[0]), actions]
        return {"reward": reward, "chain_variable": variable, "transitions": jnp.exp(log_p),
                "pair_log_likelihood": pair_log_likelihood}

    def kernel_options(self, data) -> dict:
        def guide(z):
            return self.guide_logdensity(z, data)

        correction = None
        if self.draw_correction:
            def correction(z):
                return self.logdensity(z, data) - guide(z)

        return {"guide_logdensity_fn": guide, "log_correction_fn": correction}


class JointProblem(NamedTuple):
    """What :func:`prepare_joint` gives: the model and its data, where the chains centre
    (``initial_center [D + F]``: the MAP values and the Dirichlet mean), and the host record
    (the layout, the mean MDP, the MAP's greedy policy, the transition counts ``[S, A, S]``)."""

    model: JointModel
    data: dict
    initial_center: np.ndarray
    layout: SimplexLayout
    mean_mdp: TabularMDP
    reference_policy: np.ndarray
    counts: np.ndarray


def prepare_joint(mdp: TabularMDP | MDPStructure, demos: Demonstrations, model: ModelConfig,
                  config: ValueWalkConfig, dynamics: DynamicsConfig,
                  log_prior: RewardLogPrior | None = None) -> JointProblem:
    """The joint model for ``mdp`` (its structure) and ``demos`` (with ``next_states``), and its
    data: the values part prepared on the Dirichlet-posterior-mean MDP
    (:func:`valuewalk.tabular.inference.valuewalk.target.prepare`)."""
    if model.reward_type == "state-action-state":
        raise InputError("reward_type state-action-state needs transitions known or empirical",
                         field=("reward_type", "transitions"))
    structure = as_structure(mdp)
    counts, support = observed_transitions(structure, demos, dynamics)
    layout = simplex_layout(structure, counts, support, dynamics.dirichlet_concentration)
    mean_mdp = dirichlet_mean_mdp(structure, counts, support, dynamics.dirichlet_concentration)
    values_model, values_data = prepare(mean_mdp, demos, model, config, log_prior)
    reference_policy = np.asarray(values_data["reference_policy"])
    _, block = config.determinant_layout(layout.successor_indices, layout.valid)
    pairs = demonstrated_pairs(structure.terminal, demos)
    data = {"values": values_data,
            "simplex": SimplexLayout(*(jax.tree.map(jnp.asarray, field) for field in layout)),
            "continuation": jnp.asarray(structure.continuation),
            "reference_weights": jax.nn.one_hot(jnp.asarray(reference_policy),
                                                structure.num_actions),
            "pair_states": jnp.asarray(pairs.states), "pair_actions": jnp.asarray(pairs.actions)}
    if block is not None:
        data["block_layout"] = {"slot_positions": jnp.asarray(block.slot_positions),
                                "diagonal_positions": jnp.asarray(block.diagonal_positions),
                                "order": jnp.asarray(block.order)}
    shape = values_model.shape
    joint = JointModel(values_model, config, model.reward_type, int(np.prod(shape)),
                       None if block is None else (block.block_size, block.num_blocks),
                       draw_correction=config.correction == "draw" and config.is_exact)
    position = target_functions(values_model, values_data).position_fn(
        values_data["map_variable"])
    center = np.concatenate([np.asarray(position).ravel(), np.zeros(layout.num_free)])
    return JointProblem(joint, data, center, layout, mean_mdp, reference_policy, counts)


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
    The model's programs take the data as arguments (:class:`JointModel`).
    """
    require_x64()
    if valuewalk.correction == "refraction":
        raise InputError("correction refraction needs transitions known or empirical; "
                         "bayesian dynamics use the guide", field=("correction", "transitions"))
    start = time.perf_counter()
    problem = prepare_joint(mdp, demos, model, valuewalk, dynamics, log_prior)
    dimension = problem.initial_center.shape[0]
    rng = np.random.default_rng(chains.seed)
    initial = problem.initial_center[None] + rng.normal(size=(chains.num_chains, dimension))
    pairs = demonstrated_pairs(as_structure(mdp).terminal, demos)
    setup_seconds = time.perf_counter() - start
    sampled = infer(problem.model, problem.data, initial, nuts, chains,
                    fingerprint(problem.mean_mdp, demos, model, log_prior, valuewalk, dynamics,
                                problem.counts),
                    checkpoint_path,
                    derived=("chain_variable", "transitions", "pair_log_likelihood"))
    run = sampled.run
    attrs, constant, constant_dims = dynamics_record(problem.counts, dynamics)
    data = tabular_inference_data(
        run, run.monitored, sampled.values["chain_variable"],
        "value" if model.reward_type == "state" else "q",
        method="valuewalk", configs={"model": model, "valuewalk": valuewalk, "chains": chains,
                                     "nuts": nuts, "dynamics": dynamics},
        seed=chains.seed, setup_seconds=setup_seconds,
        extra_attrs={"reference_policy": problem.reference_policy.tolist(), **attrs},
        constant_data={**constant, "successor_state": problem.layout.successor_indices.astype(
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

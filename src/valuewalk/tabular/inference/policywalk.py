"""PolicyWalk (Ramachandran & Amir 2007): Metropolis random walk over rewards on a grid.

Each step changes one randomly chosen reward entry by ``+step`` or ``-step`` (``step`` = delta,
default 1 as in the authors' code), solves the MDP for Q*_R by policy iteration warm-started
from the current optimal policy, and accepts on prior x Boltzmann likelihood. The chain lives on
the lattice ``R_0 + delta Z^D``; its draws follow the exact posterior restricted to that lattice,
whose moments equal the continuous posterior's up to terms of order ``exp(-2 pi^2 sd^2 /
delta^2)`` (Poisson summation), negligible once the posterior sd exceeds delta.

Written to be fair to the baseline (as fast as we could make it):

* Policy evaluation is incremental. A chain carries ``M = (I - diag(c) P_pi)^-1``; a change of
  one reward entry moves the values by ``delta * M[:, s]`` (O(S)), so a proposal that keeps the
  optimal policy costs ``O(S A K)`` for its Q-values instead of a dense solve.
* Policy improvement switches one state at a time (the largest gain first) and updates ``M`` by
  Sherman-Morrison (``O(S^2)`` per switch); policy iteration with single switches converges to
  the same optimum.
* ``M``, the values and Q are recomputed from scratch (policy iteration with dense solves) at
  every kept draw, so round-off cannot accumulate over more than ``thin`` steps, and a resumed
  run repeats the uninterrupted one bit for bit.
* The chain is a kernel of the one driver (:mod:`valuewalk.core.driver`) over a reward-space
  model (:class:`PolicyWalkModel`, the MDP and the demonstrations its data, arguments of the
  compiled programs): one kept draw is a fresh solve and ``thin`` Metropolis steps; chains are
  ``vmap``-ed on small MDPs and run one after the other on larger ones (see
  ``SEQUENTIAL_CHAINS_FROM_STATES``).
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass
from typing import NamedTuple

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.core.driver import ChainConfig
from valuewalk.core.errors import InputError
from valuewalk.core.kernels import Kernel
from valuewalk.core.model import ByIdentity
from valuewalk.core.options import option
from valuewalk.core.precision import require_x64
from valuewalk.core.sampling import infer
from valuewalk.data.demonstrations import Demonstrations
from valuewalk.tabular.inference.reward_space import starting_reward
from valuewalk.tabular.likelihood import (
    demonstrated_pairs,
    likelihood_groups,
    per_pair_of_q_draws,
)
from valuewalk.tabular.mdp import TabularMDP
from valuewalk.tabular.mdp.bellman import SparseMDP, expected_next
from valuewalk.tabular.mdp.planning import (
    DenseMDP,
    improvable,
    policy_iteration,
    policy_matrix,
    reward_per_action,
)
from valuewalk.tabular.model import (
    ModelConfig,
    boltzmann_log_likelihood,
    demonstration_counts,
    fingerprint,
    likelihood_rows,
    log_prior_of,
)
from valuewalk.tabular.priors import RewardLogPrior
from valuewalk.tabular.results import tabular_inference_data

__all__ = [
    "SEQUENTIAL_CHAINS_FROM_STATES", "PROPOSALS", "PolicyWalkConfig", "ChainState",
    "PolicyWalkInfo", "PolicyWalkModel", "prepare_policywalk", "build_chain", "build_kernel",
    "sample_policywalk",
]

# Measured on the 2-core benchmark machine: vmap is faster on small MDPs, one chain after the
# other on large ones (vmap turns the branches into selects of S x S matrices).
SEQUENTIAL_CHAINS_FROM_STATES = 32
PROPOSALS = ("grid", "uniform")


@dataclass(frozen=True)
class PolicyWalkConfig:
    """PolicyWalk settings (per chain); chains, seed, chunks and progress come from the
    :class:`~valuewalk.core.driver.ChainConfig`.

    Attributes
    ----------
    num_steps : Metropolis steps per chain after burn-in (paper: 1,000,000).
    thin : keep every ``thin``-th state (paper: 100), so ``num_steps // thin`` draws per chain.
    burn_in : steps per chain discarded first (rounded up to a multiple of ``thin``).
    step : the grid step delta of the proposal (paper: 1).
    proposal : ``grid`` (one entry moves by +-step, the original) or ``uniform`` (by
        ``step * U(-1, 1)``: the same exact posterior without the lattice, for tests that need
        continuous draws, such as Kolmogorov-Smirnov).
    """

    num_steps: int = option(1_000_000, "Metropolis steps per chain after burn-in")
    thin: int = option(100, "keep every N-th step")
    burn_in: int = option(10_000, "steps per chain discarded first")
    step: float = option(1.0, "grid step delta: one reward entry moves by +-delta")
    proposal: str = option(
        "grid", "grid: +-delta (the original); uniform: delta * U(-1, 1), the same posterior "
        "without the lattice", choices=PROPOSALS)

    def __post_init__(self) -> None:
        if int(self.thin) < 1:
            raise InputError("thin must be at least 1")
        if self.num_steps < self.thin:
            raise InputError(f"steps ({self.num_steps}) must be at least thin ({self.thin})")
        if self.burn_in < 0:
            raise InputError("burn-in must be non-negative")
        if self.proposal not in PROPOSALS:
            raise InputError(f"proposal must be grid or uniform, got {self.proposal!r}")
        if not (np.isfinite(self.step) and self.step > 0):
            raise InputError(f"step must be positive and finite, got {self.step}")

    @property
    def num_draws(self) -> int:
        return self.num_steps // self.thin

    def kernel_on(self, model: PolicyWalkModel, data) -> Kernel:
        """PolicyWalk's kernel on a reward-space model and its data (:func:`build_kernel`):
        a model's own sampler, built by :class:`~valuewalk.core.model.KernelOf` inside the
        compiled programs as a registered one is."""
        return build_kernel(model, data, self)

    @property
    def num_burn_in_draws(self) -> int:
        return -(-self.burn_in // self.thin)


class ChainState(NamedTuple):
    """One PolicyWalk chain: the reward and everything derived from it.

    reward [S] or [S, A]; policy int [S] (optimal for the reward); inverse [S, S] =
    (I - diag(c) P_policy)^-1; values [S] = V*; q_values [S, A] = Q*; logdensity scalar.
    """

    reward: jax.Array
    policy: jax.Array
    inverse: jax.Array
    values: jax.Array
    q_values: jax.Array
    logdensity: jax.Array


class PolicyWalkInfo(NamedTuple):
    """Recorded at every kept draw: the acceptance rate and the number of policy switches over
    its ``thin`` steps, and Q*_R [S, A] of the draw."""

    acceptance_rate: jax.Array
    policy_switches: jax.Array
    q_values: jax.Array


@dataclass(frozen=True)
class PolicyWalkModel:
    """The exact reward posterior in reward space, as a :class:`~valuewalk.core.model.Model`:
    the position is the reward ``[S]`` or ``[S, A]``, its density the prior plus the Boltzmann
    likelihood at ``Q*_R`` (policy iteration from ``data["start_policy"]``). Every array is
    data (:func:`prepare_policywalk`: the MDP's dense transitions and successor lists, the
    demonstrations' counts, the rationality, the starting policy); ``model.rationality`` is 1
    here. PolicyWalk's kernel (:meth:`PolicyWalkConfig.kernel_on`) moves on it with the
    incremental solves of the module docstring, a kernel built inside the compiled programs
    from the model and the data like any registered sampler's."""

    model: ModelConfig
    shape: tuple[int, ...]
    log_prior: ByIdentity | None = None
    monitored: str = "reward"

    def log_posterior(self, reward, q_values, data):
        """``log p(R) + sum_n log softmax(alpha Q(s_n, .))[a_n]`` at ``q_values = Q*_R``."""
        prior = log_prior_of(self.model, self.log_prior)
        return prior(reward) + boltzmann_log_likelihood(q_values, data["rows"], data["counts"],
                                                        data["rationality"])

    def logdensity(self, position, data):
        reward_sa = reward_per_action(position, data["dense"].transitions.shape[1])
        q_values, _ = policy_iteration(data["dense"], reward_sa, data["start_policy"])
        return self.log_posterior(position, q_values, data)

    def values(self, position, data):
        return {"reward": position}

    def kernel_options(self, data):
        return {}


def prepare_policywalk(mdp: TabularMDP, demos: Demonstrations, model: ModelConfig,
                       start_policy: np.ndarray, log_prior: RewardLogPrior | None = None
                       ) -> tuple[PolicyWalkModel, dict]:
    """The reward-space model for ``mdp`` and ``demos`` and its data."""
    counts = np.asarray(demonstration_counts(mdp, demos))
    rows = likelihood_rows(counts)
    data = {"dense": DenseMDP.from_mdp(mdp), "sparse": SparseMDP.from_mdp(mdp),
            "rows": jnp.asarray(rows), "counts": jnp.asarray(counts[rows]),
            "rationality": jnp.asarray(model.rationality, dtype=float),
            "start_policy": jnp.asarray(start_policy)}
    return PolicyWalkModel(dataclasses.replace(model, rationality=1.0),
                           tuple(model.reward_shape(mdp)),
                           None if log_prior is None else ByIdentity(log_prior)), data


def build_chain(model: PolicyWalkModel, data, config: PolicyWalkConfig):
    """``(refresh, run_block)``: pure functions of one chain on ``model`` and its ``data``.

    ``refresh(reward, policy) -> ChainState`` solves the MDP from scratch (warm-started at
    ``policy``); ``run_block(state, keys [thin]) -> (state, (acceptance rate, switches))`` runs
    ``thin`` Metropolis steps.
    """
    dense, sparse = data["dense"], data["sparse"]
    num_states, num_actions = dense.transitions.shape[:2]
    states = jnp.arange(num_states)
    reward_shape = model.shape
    dimension = int(np.prod(reward_shape))
    state_reward = len(reward_shape) == 1

    def log_posterior(reward, q_values):
        return model.log_posterior(reward, q_values, data)

    def refresh(reward, policy):
        reward_sa = reward_per_action(reward, num_actions)
        q_values, policy = policy_iteration(dense, reward_sa, policy)
        inverse = jnp.linalg.inv(policy_matrix(dense, policy))
        values = q_values[states, policy]
        return ChainState(reward, policy, inverse, values, q_values,
                          log_posterior(reward, q_values))

    def improve(reward_sa, policy, inverse, values, q_values):
        """Policy iteration by single switches with Sherman-Morrison updates of ``inverse``."""

        def cond(carry):
            policy, _, _, q_values, switches = carry
            return (jnp.any(improvable(q_values, policy))
                    & (switches < 10 * num_states * num_actions))

        def body(carry):
            policy, inverse, values, q_values, switches = carry
            gain = jnp.where(improvable(q_values, policy),
                             q_values.max(axis=-1) - q_values[states, policy], -jnp.inf)
            s = jnp.argmax(gain)
            new_action = jnp.argmax(q_values[s]).astype(policy.dtype)
            # Row s of (I - diag(c) P_pi) changes by -u^T.
            u = dense.continuation[s] * (dense.transitions[s, new_action]
                                         - dense.transitions[s, policy[s]])
            u_inverse = u @ inverse
            inverse = inverse + jnp.outer(inverse[:, s], u_inverse) / (1.0 - u_inverse[s])
            policy = policy.at[s].set(new_action)
            values = inverse @ reward_sa[states, policy]
            q_values = reward_sa + sparse.continuation[:, None] * expected_next(sparse, values)
            return policy, inverse, values, q_values, switches + 1

        return jax.lax.while_loop(cond, body, (policy, inverse, values, q_values, 0))

    def metropolis_step(state: ChainState, key):
        index_key, sign_key, accept_key = jax.random.split(key, 3)
        index = jax.random.randint(index_key, (), 0, dimension)
        if config.proposal == "grid":
            delta = jnp.where(jax.random.bernoulli(sign_key), config.step, -config.step)
        else:
            delta = config.step * jax.random.uniform(sign_key, minval=-1.0, maxval=1.0)
        reward = state.reward.ravel().at[index].add(delta).reshape(reward_shape)
        reward_sa = reward_per_action(reward, num_actions)
        if state_reward:
            s, policy_delta = index, delta
        else:
            s = index // num_actions
            policy_delta = jnp.where(state.policy[s] == index % num_actions, delta, 0.0)
        values = state.values + policy_delta * state.inverse[:, s]
        q_values = reward_sa + sparse.continuation[:, None] * expected_next(sparse, values)
        policy, inverse, values, q_values, switches = improve(
            reward_sa, state.policy, state.inverse, values, q_values)
        proposal = ChainState(reward, policy, inverse, values, q_values,
                              log_posterior(reward, q_values))
        accepted = jnp.log(jax.random.uniform(accept_key)) < proposal.logdensity - state.logdensity
        state = jax.lax.cond(accepted, lambda: proposal, lambda: state)
        return state, (accepted, switches)

    def run_block(state, keys):
        state, (accepted, switches) = jax.lax.scan(metropolis_step, state, keys)
        return state, (accepted.mean(), switches.sum())

    return refresh, run_block


def build_kernel(model: PolicyWalkModel, data, config: PolicyWalkConfig) -> Kernel:
    """PolicyWalk as a driver kernel on ``model`` and its ``data``: a position is a reward; one
    step is one kept draw (a fresh solve, then ``thin`` Metropolis steps). No warmup: the
    driver discards burn-in draws. The starting policy is data (a function of the MDP and the
    demonstrations, which the run's fingerprint holds)."""
    refresh, run_block = build_chain(model, data, config)

    def step(rng_key, state: ChainState, parameters):
        state = refresh(state.reward, state.policy)
        state, (acceptance_rate, switches) = run_block(state,
                                                       jax.random.split(rng_key, config.thin))
        return state, PolicyWalkInfo(acceptance_rate, switches, state.q_values)

    num_states = data["dense"].transitions.shape[0]
    return Kernel(
        name="policywalk",
        # num_steps and burn_in reach the driver as draw counts; these change the draws:
        settings={"thin": config.thin, "step": config.step, "proposal": config.proposal},
        init=lambda reward, rng_key=None: refresh(reward, data["start_policy"]),
        step=step,
        position=lambda state: state.reward,
        warmup=None,
        default_parameters=lambda position: jnp.zeros(()),
        chain_map="sequential" if num_states >= SEQUENTIAL_CHAINS_FROM_STATES else "vmap",
    )


def sample_policywalk(
    mdp: TabularMDP,
    demos: Demonstrations,
    model: ModelConfig = ModelConfig(),
    config: PolicyWalkConfig = PolicyWalkConfig(),
    chains: ChainConfig = ChainConfig(),
    log_prior: RewardLogPrior | None = None,
    checkpoint_path: str | os.PathLike | None = None,
) -> az.InferenceData:
    """PolicyWalk draws of the exact reward posterior, as an InferenceData.

    ``chains`` gives the number of chains, the seed, the chunk size and progress; the number of
    draws is ``config.num_draws`` after ``config.num_burn_in_draws`` discarded ones.
    ``posterior`` holds ``reward`` ``[chain, draw, state(, action)]`` and ``q`` (Q*_R)
    ``[chain, draw, state, action]``; ``sample_stats`` the acceptance rate and the number of
    policy switches over each thinning block.
    """
    require_x64()
    start = time.perf_counter()
    reward0, policy0 = starting_reward(mdp, demos, model, log_prior)
    policywalk, data = prepare_policywalk(mdp, demos, model, policy0, log_prior)
    rng = np.random.default_rng(chains.seed)
    # Chains start on lattices around the MAP, dispersed by a few grid steps.
    spread = rng.normal(size=(chains.num_chains,) + reward0.shape)
    rewards = reward0[None] + config.step * spread * 3
    driven = dataclasses.replace(chains, num_warmup=config.num_burn_in_draws,
                                 num_samples=config.num_draws)
    setup_seconds = time.perf_counter() - start
    run = infer(policywalk, data, rewards, config, driven,
                fingerprint(mdp, demos, model, log_prior, "policywalk"), checkpoint_path).run
    q_values = run.draws.pop("q_values")  # a posterior variable, not a sampler statistic
    pairs = demonstrated_pairs(mdp.terminal, demos)
    return tabular_inference_data(
        run, run.draws["position"], q_values, "q", method="policywalk",
        configs={"model": model, "policywalk": config, "chains": driven}, seed=chains.seed,
        setup_seconds=setup_seconds,
        likelihood=likelihood_groups(pairs, demos, per_pair_of_q_draws(
            pairs, model.rationality, q_values)))

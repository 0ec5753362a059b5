"""Independent references for the posterior tests: no code shared with valuewalk's sampler.

- ``optimal_q``: Q* by enumerating every deterministic policy (tiny MDPs), vectorised over a batch.
- ``quadrature_moments``: posterior mean and sd of a 2-state state-reward problem on a grid.
- ``random_walk_metropolis``: a plain Gaussian random-walk Metropolis over rewards, with Q*
  recomputed exactly at every step, vectorised over many chains.
- ``joint_dynamics_metropolis``: the joint posterior of rewards and Dirichlet transitions,
  Metropolis within Gibbs with exact planning.
- ``transition_reward_metropolis``: random-walk Metropolis over state-action-state rewards.
"""

from __future__ import annotations

import itertools

import numpy as np


def optimal_q(transitions, discount, terminal, rewards):
    """Q* for a batch of rewards by enumerating deterministic policies.

    transitions [S, A, S]; terminal [S] bool; rewards [B, S] or [B, S, A]. Returns [B, S, A].
    The optimal policy's value dominates every other policy's in every state, so
    V* = max over policies of V^pi (elementwise).
    """
    num_states, num_actions, _ = transitions.shape
    rewards = np.asarray(rewards, dtype=float)
    if rewards.ndim == 2:
        rewards = np.repeat(rewards[:, :, None], num_actions, axis=2)
    keep = discount * (1.0 - np.asarray(terminal, dtype=float))
    best = np.full(rewards.shape[:2], -np.inf)
    for policy in itertools.product(range(num_actions), repeat=num_states):
        policy = np.array(policy)
        p_pi = transitions[np.arange(num_states), policy] * keep[:, None]
        r_pi = rewards[:, np.arange(num_states), policy]  # [B, S]
        values = np.linalg.solve(np.eye(num_states) - p_pi, r_pi.T).T
        best = np.maximum(best, values)
    return rewards + keep[None, :, None] * np.einsum("sat,bt->bsa", transitions, best)


def optimal_q_value_iteration(transitions, discount, terminal, rewards, iterations=500):
    """Q* by value iteration (for MDPs with too many policies to enumerate); batch as above."""
    num_actions = transitions.shape[1]
    rewards = np.asarray(rewards, dtype=float)
    if rewards.ndim == 2:
        rewards = np.repeat(rewards[:, :, None], num_actions, axis=2)
    keep = discount * (1.0 - np.asarray(terminal, dtype=float))
    q_values = rewards.copy()
    for _ in range(iterations):  # contraction by gamma: 0.9^500 ~ 1e-23
        q_values = rewards + keep[None, :, None] * np.einsum(
            "sat,bt->bsa", transitions, q_values.max(axis=2))
    return q_values


def log_likelihood(q_values, counts, rationality):
    """Boltzmann log likelihood, batch [B, S, A] -> [B]."""
    logits = rationality * q_values
    logits = logits - logits.max(axis=2, keepdims=True)
    log_probs = logits - np.log(np.exp(logits).sum(axis=2, keepdims=True))
    return np.einsum("bsa,sa->b", log_probs, counts)


def quadrature_moments(transitions, discount, terminal, counts, rationality, prior_std,
                       half_width=None, points=401, prior="normal"):
    """Posterior mean [2] and sd [2] of the state rewards of a 2-state MDP under a zero-mean
    Normal or Laplace prior of standard deviation ``prior_std`` per state."""
    half_width = half_width or 6 * prior_std
    axis = np.linspace(-half_width, half_width, points)
    r0, r1 = np.meshgrid(axis, axis, indexing="ij")
    rewards = np.stack([r0.ravel(), r1.ravel()], axis=1)
    q_values = optimal_q(transitions, discount, terminal, rewards)
    if prior == "normal":
        log_prior = -0.5 * np.sum(rewards**2, axis=1) / prior_std**2
    else:  # Laplace with scale prior_std / sqrt(2), so that its sd is prior_std
        log_prior = -np.sqrt(2.0) * np.sum(np.abs(rewards), axis=1) / prior_std
    log_post = log_likelihood(q_values, counts, rationality) + log_prior
    weights = np.exp(log_post - log_post.max())
    weights /= weights.sum()
    mean = weights @ rewards
    sd = np.sqrt(weights @ (rewards - mean) ** 2)
    return mean, sd


def random_walk_metropolis(transitions, discount, terminal, counts, rationality, prior_std,
                           reward_shape, num_chains=64, num_steps=6000, burn_in=1000,
                           step=None, seed=0):
    """Draws [num_chains * (num_steps - burn_in), *reward_shape] of the exact reward posterior."""
    rng = np.random.default_rng(seed)
    dimension = int(np.prod(reward_shape))
    step = step or 2.4 / np.sqrt(dimension) * prior_std * 0.35

    num_policies = transitions.shape[1] ** transitions.shape[0]
    solve = optimal_q if num_policies <= 512 else optimal_q_value_iteration

    def log_post(flat):
        rewards = flat.reshape((flat.shape[0],) + tuple(reward_shape))
        q_values = solve(transitions, discount, terminal, rewards)
        return log_likelihood(q_values, counts, rationality) - 0.5 * np.sum(
            flat**2, axis=1) / prior_std**2

    current = rng.normal(scale=prior_std * 0.3, size=(num_chains, dimension))
    current_lp = log_post(current)
    kept = []
    for index in range(num_steps):
        proposal = current + step * rng.normal(size=current.shape)
        proposal_lp = log_post(proposal)
        accept = np.log(rng.uniform(size=num_chains)) < proposal_lp - current_lp
        current = np.where(accept[:, None], proposal, current)
        current_lp = np.where(accept, proposal_lp, current_lp)
        if index >= burn_in:
            kept.append(current.copy())
    draws = np.stack(kept, axis=1)  # [C, N, D]
    return draws.reshape((num_chains, -1) + tuple(reward_shape))


def joint_dynamics_metropolis(num_states, num_actions, discount, terminal, transition_counts,
                              counts, rationality, prior_std, concentration, num_chains=64,
                              num_steps=6000, burn_in=1000, step=None, seed=0):
    """Draws of the joint posterior of state rewards and transitions (support: every state).

    ``p(R, P | D) ∝ N(R; 0, prior_std^2) prod_sa Dir(P_sa; concentration + xi_sa)
    prod_n softmax(alpha Q*_{R,P}(s_n, .))[a_n]``, by Metropolis within Gibbs: a Gaussian random
    walk on R, then an independence proposal of every P_sa from its Dirichlet factor (so its
    acceptance ratio is the action likelihood's). Q* by policy enumeration, vectorised over the
    chains. Returns ``rewards [C, N, S]`` and ``transitions [C, N, S, A, S]``.
    """
    rng = np.random.default_rng(seed)
    step = step or 0.8 * prior_std / np.sqrt(num_states)
    alphas = concentration + np.asarray(transition_counts, dtype=float)  # [S, A, S]
    keep = discount * (1.0 - np.asarray(terminal, dtype=float))
    policies = np.array(list(itertools.product(range(num_actions), repeat=num_states)))

    def draw_transitions(size):
        gammas = rng.gamma(alphas[None], size=(size,) + alphas.shape)
        return gammas / gammas.sum(axis=3, keepdims=True)

    def action_log_likelihood(rewards, transitions):  # [B, S], [B, S, A, S] -> [B]
        best = np.full(rewards.shape, -np.inf)
        rows = np.arange(num_states)
        for policy in policies:
            p_pi = transitions[:, rows, policy] * keep[None, :, None]  # [B, S, S]
            values = np.linalg.solve(np.eye(num_states)[None] - p_pi, rewards[..., None])[..., 0]
            best = np.maximum(best, values)
        q_values = rewards[:, :, None] + keep[None, :, None] * np.einsum(
            "bsat,bt->bsa", transitions, best)
        return log_likelihood(q_values, counts, rationality)

    rewards = rng.normal(scale=prior_std * 0.3, size=(num_chains, num_states))
    transitions = draw_transitions(num_chains)
    current = action_log_likelihood(rewards, transitions)
    kept_r, kept_p = [], []
    for index in range(num_steps):
        proposal = rewards + step * rng.normal(size=rewards.shape)
        proposal_ll = action_log_likelihood(proposal, transitions)
        log_ratio = proposal_ll - current - 0.5 * np.sum(proposal**2 - rewards**2,
                                                         axis=1) / prior_std**2
        accept = np.log(rng.uniform(size=num_chains)) < log_ratio
        rewards = np.where(accept[:, None], proposal, rewards)
        current = np.where(accept, proposal_ll, current)
        proposal_p = draw_transitions(num_chains)
        proposal_ll = action_log_likelihood(rewards, proposal_p)
        accept = np.log(rng.uniform(size=num_chains)) < proposal_ll - current
        transitions = np.where(accept[:, None, None, None], proposal_p, transitions)
        current = np.where(accept, proposal_ll, current)
        if index >= burn_in:
            kept_r.append(rewards.copy())
            kept_p.append(transitions.copy())
    return np.stack(kept_r, axis=1), np.stack(kept_p, axis=1)


def transition_reward_metropolis(transitions, discount, terminal, counts, rationality, prior_std,
                                 num_chains=64, num_steps=6000, burn_in=1000, step=None, seed=0):
    """Draws ``[C, N, E]`` of state-action-state rewards R(s, a, s') on the entries with
    P(s'|s,a) > 0 (row-major order), under independent Normal(0, prior_std^2) priors.

    The expert's Q* depends on R only through ``r(s, a) = sum_s' P(s'|s,a) R(s, a, s')``, the
    expected reward of a pair, so Q* is that of the state-action reward r (policy enumeration).
    """
    rng = np.random.default_rng(seed)
    entries = np.nonzero(transitions > 0)
    dimension = entries[0].size
    step = step or 2.4 / np.sqrt(dimension) * prior_std * 0.35

    def log_post(flat):  # [B, E]
        dense = np.zeros((flat.shape[0],) + transitions.shape)
        dense[(slice(None),) + entries] = flat
        expected = np.einsum("sat,bsat->bsa", transitions, dense)
        q_values = optimal_q(transitions, discount, terminal, expected)
        return log_likelihood(q_values, counts, rationality) - 0.5 * np.sum(
            flat**2, axis=1) / prior_std**2

    current = rng.normal(scale=prior_std * 0.3, size=(num_chains, dimension))
    current_lp = log_post(current)
    kept = []
    for index in range(num_steps):
        proposal = current + step * rng.normal(size=current.shape)
        proposal_lp = log_post(proposal)
        accept = np.log(rng.uniform(size=num_chains)) < proposal_lp - current_lp
        current = np.where(accept[:, None], proposal, current)
        current_lp = np.where(accept, proposal_lp, current_lp)
        if index >= burn_in:
            kept.append(current.copy())
    return np.stack(kept, axis=1)


def optimal_q_policy_iteration(transitions, discount, terminal, rewards, policy=None,
                               max_iterations=100):
    """Q* [B, S, A] and the greedy policy [B, S] by policy iteration for state rewards
    [B, S], warm-started from ``policy`` [B, S] (one linear solve per iteration; a policy that
    does not change ends it)."""
    num_states = transitions.shape[0]
    keep = discount * (1.0 - np.asarray(terminal, dtype=float))
    batch = rewards.shape[0]
    policy = np.zeros((batch, num_states), int) if policy is None else policy.copy()
    states = np.arange(num_states)
    identity = np.eye(num_states)
    for _ in range(max_iterations):
        p_pi = transitions[states[None, :], policy] * keep[None, :, None]  # [B, S, S]
        values = np.linalg.solve(identity - p_pi, rewards[..., None])[..., 0]
        q_values = rewards[:, :, None] + keep[None, :, None] * np.einsum(
            "sat,bt->bsa", transitions, values)
        improved = q_values.argmax(axis=2)
        current = np.take_along_axis(q_values, policy[..., None], 2)[..., 0]
        # keep the current action unless another is strictly better (no cycling on ties)
        better = q_values.max(axis=2) > current + 1e-10
        if not better.any():
            return q_values, policy
        policy = np.where(better, improved, policy)
    raise RuntimeError("policy iteration did not converge")


def adaptive_metropolis_state_rewards(transitions, discount, terminal, counts, rationality,
                                      prior_std, num_chains=32, num_adapt=6000,
                                      num_steps=20000, thin=10, seed=0, wide=4.0,
                                      wide_share=0.2):
    """Draws [C, N, S] of the exact state-reward posterior (Normal(0, prior_std^2) prior,
    Boltzmann likelihood with Q* by policy iteration) by random-walk Metropolis whose Gaussian
    proposal covariance is learnt from the pooled chains during ``num_adapt`` steps (Haario
    et al.'s scaling 2.38^2 / d, tuned towards 25% acceptance), then fixed for ``num_steps``
    steps, every ``thin``-th kept.

    One proposal in ``wide_share`` is ``wide`` times larger (a symmetric mixture, so the
    Metropolis ratio is unchanged): rewards of states the expert avoids have tails as wide as
    the prior, where the likelihood is flat, and steps tuned to the bulk cross them slowly."""
    rng = np.random.default_rng(seed)
    num_states = transitions.shape[0]
    policies = np.zeros((num_chains, num_states), int)

    def log_post(rewards, policy):
        q_values, policy = optimal_q_policy_iteration(transitions, discount, terminal, rewards,
                                                      policy)
        return (log_likelihood(q_values, counts, rationality)
                - 0.5 * np.sum(rewards**2, axis=1) / prior_std**2), policy

    current = rng.normal(scale=prior_std * 0.1, size=(num_chains, num_states))
    current_lp, policies = log_post(current, policies)
    factor = np.eye(num_states) * prior_std * 0.05
    scale = 2.38 / np.sqrt(num_states)
    history, kept = [], []
    for index in range(num_adapt + num_steps):
        widths = np.where(rng.uniform(size=(num_chains, 1)) < wide_share, wide, 1.0)
        proposal = current + scale * widths * (rng.normal(size=current.shape) @ factor.T)
        proposal_lp, proposal_policies = log_post(proposal, policies)
        accept = np.log(rng.uniform(size=num_chains)) < proposal_lp - current_lp
        current = np.where(accept[:, None], proposal, current)
        current_lp = np.where(accept, proposal_lp, current_lp)
        policies = np.where(accept[:, None], proposal_policies, policies)
        if index < num_adapt:
            history.append(current.copy())
            scale *= np.exp((accept.mean() - 0.25) / np.sqrt(index + 1.0) * 0.5)
            if index % 500 == 499:
                recent = np.concatenate(history[len(history) // 2:])
                covariance = np.cov(recent.T) + 1e-8 * np.eye(num_states)
                factor = np.linalg.cholesky(covariance)
                scale = 2.38 / np.sqrt(num_states)
        elif (index - num_adapt) % thin == 0:
            kept.append(current.copy())
    return np.stack(kept, axis=1)

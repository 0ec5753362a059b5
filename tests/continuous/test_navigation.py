"""The safe-navigation environment, its density and importance-sampled successors."""

import numpy as np
import pytest
from scipy.stats import norm

from valuewalk.continuous import navigation
from valuewalk.continuous.environments import make_env
from valuewalk.core.errors import InputError


def test_environment_follows_its_specification():
    env = make_env(navigation.ENV_ID)
    starts = np.stack([env.reset(seed=seed)[0] for seed in range(400)])
    assert abs(starts.mean()) < 0.15 and abs(starts.std() - 1) < 0.1  # N(0, I)
    env.reset(seed=0)
    simulator = env.unwrapped
    simulator.state = np.array([0.0, 0.0])
    observation, reward, terminated, _, info = env.step(np.array([3.0, -0.5]))  # clipped to 1
    assert abs(observation[0] - 1.0) < 0.5 and abs(observation[1] + 0.5) < 0.5
    assert reward == -1 and not terminated and not info["hazard"]
    simulator.state = np.array([4.5, 4.5])
    _, reward, terminated, _, info = env.step(np.array([0.5, 0.5]))
    assert reward == -50 and info["hazard"] and not terminated  # the hazard does not end it
    simulator.state = np.array([9.95, 0.0])
    observation, reward, terminated, _, info = env.step(np.array([1.0, 0.0]))
    assert reward == -50 and info["left_box"] and observation[0] == 10.0 and not terminated
    simulator.state = np.array([9.0, 9.0])
    _, reward, terminated, _, _ = env.step(np.array([0.5, 0.5]))
    assert reward == 10 and terminated
    env.reset(seed=1)
    steps, truncated = 0, False
    while not truncated:
        _, _, terminated, truncated, _ = env.step(np.array([-1.0, 0.0]))  # away from the goal
        steps += 1
        assert not terminated
    assert steps == navigation.MAX_STEPS


def test_the_expert_reaches_the_goal_around_the_hazard():
    from valuewalk.continuous.experts import generate_demonstrations

    data = generate_demonstrations(navigation.ENV_ID, 60, seed=3, progress=False)
    assert data.actions.shape[1] == 2 and data.actions.dtype == np.float64
    assert not navigation.in_hazard(data.next_observations).any()
    ends = data.next_observations[data.terminated]
    assert len(ends) >= 55 and navigation.in_goal(ends).all()
    assert np.median(data.returns) > -10


def _simulated(state, action, count, seed=0):
    env = make_env(navigation.ENV_ID)
    env.reset(seed=seed)
    draws = np.zeros((count, 2))
    for k in range(count):
        env.unwrapped.state = np.array(state, float)
        draws[k] = env.step(np.array(action, float))[0]
    return draws


@pytest.mark.parametrize("state, action", [((0.0, 0.0), (0.5, -0.3)),
                                            ((9.93, -9.96), (1.0, -0.2))])
def test_importance_weights_agree_with_the_simulator(state, action):
    """E_p[f(s')] from the simulator against mean_k w_k f(s'_k) from the proposal, for the
    wall atom and a coordinate; the wrong noise sd (a negative control) must disagree."""
    count = 20_000
    simulated = _simulated(state, action, count)
    states, actions = np.array([state]), np.array([action])
    proposed, log_q = navigation.propose_successors(states, actions, count,
                                                    np.random.default_rng(5))
    log_p = navigation.transition_log_density(states, actions, proposed)
    weights = np.exp(log_p - log_q)[0]
    assert abs(weights.mean() - 1) < 4 * weights.std() / np.sqrt(count)  # normalised
    tests = {"x": lambda s: s[:, 0], "at the x wall": lambda s: np.abs(s[:, 0]) >= 10,
             "y": lambda s: s[:, 1]}
    for name, f in tests.items():
        truth, estimate = f(simulated).mean(), (weights * f(proposed[0])).mean()
        error = np.sqrt(f(simulated).var() / count + (weights * f(proposed[0])).var() / count)
        assert abs(truth - estimate) < 4 * error + 1e-12, name
    # negative control: the density of a wrong noise sd (0.2 instead of 0.1)
    wrong = navigation._clipped_gaussian_log_density(proposed, (states + np.clip(
        actions, -1, 1))[:, None], 0.2)
    wrong_weights = np.exp(wrong - log_q)[0]
    gaps = [abs(f(simulated).mean() - (wrong_weights * f(proposed[0])).mean())
            / np.sqrt(f(simulated).var() / count + (wrong_weights * f(proposed[0])).var()
                      / count + 1e-30) for f in tests.values()]
    if state[0] > 9:  # near the wall the atom's mass depends on the sd
        assert max(gaps) > 8


def test_wall_atom_mass_matches_the_normal_tail():
    states, actions = np.array([[9.95, 0.0]]), np.array([[0.0, 0.0]])
    at_wall = np.array([[[10.0, 0.0]]])
    log_p = navigation.transition_log_density(states, actions, at_wall)[0, 0]
    expected = np.log(norm.sf(0.05 / 0.1)) + norm.logpdf(0.0, 0.0, 0.1)
    assert log_p == pytest.approx(expected, rel=1e-10)


def test_importance_set_agrees_with_the_simulator_set_in_the_model():
    """The rewards of a fixed network at the evaluation points: importance-weighted against
    simulated successors, each with 512 successors per point, within 4 combined MC errors."""
    import jax
    import jax.numpy as jnp
    from jax.flatten_util import ravel_pytree

    from valuewalk.continuous.box_actions import ActionBox
    from valuewalk.continuous.config import ContinuousConfig
    from valuewalk.continuous.experts import generate_demonstrations
    from valuewalk.continuous.successors import successor_set
    from valuewalk.continuous.target import ContinuousTarget

    data = generate_demonstrations(navigation.ENV_ID, 1, seed=0, progress=False)
    config = ContinuousConfig(hidden_sizes=(4,), lengthscale=1.0)
    box = ActionBox((-1.0, -1.0), (1.0, 1.0), 64, 64)
    sets = {kind: successor_set(kind, navigation.ENV_ID, data, None, 512, seed=1)
            for kind in ("simulator", "importance")}
    targets = {kind: ContinuousTarget(data, box, config, s) for kind, s in sets.items()}
    size = ravel_pytree(targets["simulator"].init_params(jax.random.key(0)))[0].size
    theta = jnp.asarray(np.random.default_rng(0).normal(size=size))
    rewards, errors = {}, {}
    for kind, target in targets.items():
        rewards[kind] = np.asarray(target.reward_fn(theta))
        params = target.unravel(theta)
        successors = sets[kind]
        values = np.asarray(target.q_on_set(params, jnp.asarray(successors.next_observations),
                                            jnp.asarray(target.action_set[:box.value_size]))
                            ).max(-1)
        weights = 1.0 if successors.weights is None else successors.weights
        terms = 0.95 * weights * successors.continues * values
        errors[kind] = terms.std(axis=1) / np.sqrt(terms.shape[1])
    combined = np.hypot(errors["simulator"], errors["importance"])
    difference = np.abs(rewards["simulator"] - rewards["importance"])
    certain = combined == 0  # every successor ended the episode in both sets
    assert np.all(difference[certain] < 1e-12)
    gap = difference[~certain] / combined[~certain]
    assert gap.max() < 4.5 and np.mean(gap) < 1.5


def test_importance_successors_refuse_environments_without_a_density(cartpole):
    from valuewalk.continuous.successors import successor_set

    with pytest.raises(InputError, match="transition density"):
        successor_set("importance", "CartPole-v1", cartpole, 2, 4)
    with pytest.raises(InputError, match="successors must be one of"):
        successor_set("magic", "CartPole-v1", cartpole, 2, 4)


def test_importance_set_at_its_default_size_is_accurate():
    """At the default K (16), the self-normalised importance rewards of a fixed network stay
    close to a 512-successor simulator reference, and far closer than the paper's unnormalised
    weights at the same K (RESULTS.md, "importance successors")."""
    import jax
    import jax.numpy as jnp
    from jax.flatten_util import ravel_pytree

    from valuewalk.continuous.box_actions import ActionBox
    from valuewalk.continuous.config import ContinuousConfig
    from valuewalk.continuous.experts import generate_demonstrations
    from valuewalk.continuous.successors import DEFAULT_NUM_SUCCESSORS, successor_set
    from valuewalk.continuous.target import ContinuousTarget

    data = generate_demonstrations(navigation.ENV_ID, 1, seed=0, progress=False)
    config = ContinuousConfig(hidden_sizes=(4,), lengthscale=1.0)
    box = ActionBox((-1.0, -1.0), (1.0, 1.0), 64, 64)
    reference = ContinuousTarget(data, box, config, successor_set(
        "simulator", navigation.ENV_ID, data, None, 512, seed=1))
    size = ravel_pytree(reference.init_params(jax.random.key(0)))[0].size
    theta = jnp.asarray(np.random.default_rng(0).normal(size=size))
    expected = np.asarray(reference.reward_fn(theta))
    scale = np.sqrt(np.mean(expected ** 2))
    errors = {}
    for kind in ("importance", "importance-unnormalised"):
        successors = successor_set(kind, navigation.ENV_ID, data, None, None, seed=2)
        assert successors.next_observations.shape[1] == DEFAULT_NUM_SUCCESSORS[kind] == 16
        target = ContinuousTarget(data, box, config, successors, q_model=reference.q_model)
        errors[kind] = np.sqrt(np.mean((np.asarray(target.reward_fn(theta)) - expected) ** 2))
    print({kind: error / scale for kind, error in errors.items()})  # shown by pytest -s
    assert errors["importance"] < 0.05 * scale
    assert errors["importance"] < 0.25 * errors["importance-unnormalised"]


def test_the_grid_as_an_mdp_has_the_planners_values_and_its_start_distribution():
    """``grid_mdp`` (terminal goal cells, zero reward there) gives the Q-values of
    ``grid_apprentice``'s value iteration, so BROIL and the greedy apprentices plan in one
    model; ``grid_start`` is the clipped N(0, I) start on the cells, and the stochastic
    policy's actions follow its probabilities."""
    from valuewalk.continuous import navigation
    from valuewalk.experiments.navigation import (
        GRID_ACTIONS,
        Grid,
        grid_apprentice,
        grid_mdp,
        grid_policy_act,
        grid_start,
    )
    from valuewalk.tabular.mdp import optimal_q_values

    grid = Grid.over(navigation.BOUND, 2.0)
    terminal = navigation.in_goal(grid.centres)
    rng = np.random.default_rng(0)
    reward = np.where(terminal[:, None], 0.0, rng.normal(size=(len(grid.centres),
                                                               len(GRID_ACTIONS))))
    _, planned = grid_apprentice(reward, grid, GRID_ACTIONS, 0.95, terminal, tolerance=1e-12)
    solved, _ = optimal_q_values(grid_mdp(grid, GRID_ACTIONS, 0.95, terminal), reward)
    np.testing.assert_allclose(solved, planned, atol=1e-8)
    start = grid_start(grid, seed=0)
    assert start.sum() == pytest.approx(1.0) and start[grid.nearest(np.zeros((1, 2)))[0]] > 0.1
    assert start[grid.nearest(np.array([[8.0, 8.0]]))[0]] == 0.0  # 8 sd away
    policy = np.zeros((len(grid.centres), len(GRID_ACTIONS)))
    policy[:, 3], policy[:, 7] = 0.25, 0.75
    actions = grid_policy_act(policy, grid, GRID_ACTIONS, seed=0)(np.zeros((4000, 2)))
    share = np.mean(np.all(actions == GRID_ACTIONS[7], axis=1))
    assert abs(share - 0.75) < 0.03 and np.all(np.all(actions == GRID_ACTIONS[3], axis=1)
                                               | np.all(actions == GRID_ACTIONS[7], axis=1))


def test_broil_with_coverage_sets_a_policy_in_every_cell_and_is_optimal_for_its_start():
    """Issue 58: BROIL's start distribution with ``broil_coverage`` spread over every cell
    reaches every cell, so no cell keeps the uniform fallback that walked into the hazard;
    BROIL's objective under that start is at least every other grid apprentice's. Without
    coverage (the negative control) cells away from the start keep the uniform policy."""
    from valuewalk.continuous.reward_gp import fit_reward_gp
    from valuewalk.experiments.navigation import NavigationConfig, plan_grid_apprentices
    from valuewalk.tabular.decisions.robust import evaluate

    rng = np.random.default_rng(4)
    points = np.concatenate([rng.uniform(-1, 9, size=(60, 2)), rng.uniform(-1, 1, (60, 2))], 1)
    draws = rng.normal(-1.0, 0.3, size=(40, 60))
    gp = fit_reward_gp(points, draws, 1.0, "none", seed=0, far_reward=-3.0)

    def plan(coverage):
        config = NavigationConfig(out_dir="unused", grid_spacing=2.0, broil_coverage=coverage)
        return config, plan_grid_apprentices(gp, config, 0.95, risk_weights=(0.0,))

    config, covered = plan(0.1)
    assert set(covered.policies) == {"rl_mean_reward", "rl_risk_averse", "rl_broil",
                                     "rl_broil_lambda0", "rl_true_reward"}
    uniform = 1.0 / covered.policies["rl_broil"][1].shape[1]
    live = ~covered.mdp.terminal
    assert not np.any(np.all(np.isclose(covered.policies["rl_broil"][1][live], uniform), axis=1))
    start = 0.9 * covered.start + 0.1 / len(covered.start)
    objective = {}
    for name, (_, policy) in covered.policies.items():
        scored = evaluate(covered.mdp, policy, covered.reward_draws, start, config.cvar_alpha)
        objective[name] = 0.5 * scored.expected_return + 0.5 * scored.cvar
    assert objective["rl_broil"] >= max(objective.values()) - 1e-6 * abs(objective["rl_broil"])
    _, bare = plan(0.0)
    assert np.any(np.all(np.isclose(bare.policies["rl_broil"][1][live], uniform), axis=1))

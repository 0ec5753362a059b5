"""Acquisition functions: Reward-EIG against the Jensen-Shannon divergence (SciPy), the
trajectory EIG's nested Monte Carlo against exact enumeration (its bias measured), and the
baselines' invariants."""

import dataclasses
import itertools

import numpy as np
import pytest
from scipy.spatial.distance import jensenshannon

from valuewalk.core.errors import InputError
from valuewalk.tabular.decisions import active
from valuewalk.tabular.mdp import TabularMDP


def draws_of_q(rng, num_draws, num_states=4, num_actions=3, spread=1.0):
    return rng.normal(size=(num_draws, num_states, num_actions)) * spread


def test_reward_eig_of_two_draws_is_their_jensen_shannon_divergence(rng):
    policies = active.boltzmann_policies(draws_of_q(rng, 2), rationality=2.0)
    scores = active.reward_eig(policies)
    for state in range(policies.shape[1]):
        expected = jensenshannon(policies[0, state], policies[1, state]) ** 2  # nats
        assert scores.value[state] == pytest.approx(expected, rel=1e-9)


def test_reward_eig_vanishes_where_the_draws_agree_and_is_bounded(rng):
    q = draws_of_q(rng, 200)
    q[:, 0] = q[0, 0]  # every draw has the same Q at state 0
    policies = active.boltzmann_policies(q, 1.0)
    scores = active.reward_eig(policies)
    assert abs(scores.value[0]) < 1e-12
    assert np.all(scores.value >= -1e-12) and np.all(scores.value <= np.log(3) + 1e-12)
    entropy = active.action_entropy(policies)
    assert np.all(entropy.value >= scores.value - 1e-12)  # H[p] >= I(a; R)
    assert np.all(np.isfinite(scores.error[1:]))


def test_optimal_action_eig_is_zero_without_weight_or_disagreement(rng):
    q = draws_of_q(rng, 100)
    q[:, :, 0] += 100.0  # action 0 optimal everywhere in every draw
    policies = active.boltzmann_policies(draws_of_q(rng, 100), 1.0)
    scores = active.optimal_action_eig(policies, q, np.full(4, 0.25))
    np.testing.assert_allclose(scores.value, 0.0, atol=1e-12)
    free = draws_of_q(rng, 100)
    linked = active.boltzmann_policies(free, 3.0)  # answers follow the draws' own Q
    assert np.all(active.optimal_action_eig(linked, free, np.zeros(4)).value == 0)
    assert active.optimal_action_eig(linked, free, np.full(4, 0.25)).value.min() > 0


def corridor():
    """3 states in a line, 2 actions (left, right), slippery, state 2 terminal."""
    transitions = np.zeros((3, 2, 3))
    for state in range(3):
        transitions[state, 0, max(state - 1, 0)] += 0.8
        transitions[state, 1, min(state + 1, 2)] += 0.8
        transitions[state, :, state] += 0.2
    return TabularMDP(transitions, 0.9, np.array([False, False, True]))


def exact_trajectory_eig(mdp, policies, start, length):
    """``I(tau; R)`` over the empirical distribution of the draws, by enumerating every
    trajectory of ``length`` steps (the dynamics' factors cancel, but enter the weights)."""
    num_states, num_actions = mdp.num_states, mdp.num_actions
    total = 0.0
    for actions in itertools.product(range(num_actions), repeat=length):
        for states_after in itertools.product(range(num_states), repeat=length - 1):
            states = (start, *states_after)
            dynamics, likelihood = 1.0, np.ones(len(policies))
            for step, (state, action) in enumerate(zip(states, actions)):
                likelihood *= policies[:, state, action]
                if step + 1 < length:
                    dynamics *= mdp.transitions[state, action, states[step + 1]]
            if mdp.terminal[list(states[:-1])].any():
                continue  # the enumeration stops at terminal states as the simulator does
            joint = dynamics * likelihood
            marginal = joint.mean()
            if marginal > 0:
                total += np.mean(joint * np.log(likelihood / likelihood.mean()))
    return total


def test_trajectory_eig_matches_enumeration_and_its_bias_shrinks_with_inner_draws(rng):
    mdp = corridor()
    policies = active.boltzmann_policies(draws_of_q(rng, 100, 3, 2, spread=1.5), 1.0)
    exact = exact_trajectory_eig(mdp, policies, 0, 2)
    many = active.trajectory_eig(mdp, policies, [0], 2, num_outer=4000, seed=1)
    few = active.trajectory_eig(mdp, policies, [0], 2, num_outer=4000, num_inner=3, seed=1)
    print(f"exact {exact:.4f}, nested M=99 {many.value[0]:.4f} +- {many.error[0]:.4f}, "
          f"M=3 {few.value[0]:.4f} +- {few.error[0]:.4f}")
    assert abs(many.value[0] - exact) < 4 * many.error[0] + 0.01
    assert few.value[0] - exact > 4 * few.error[0]  # biased high with few inner draws
    # the prior-contrastive bound: below the exact value, at most log(M + 1) = log 4, and
    # below the leave-one-out estimate on the same trajectories
    assert few.lower[0] <= np.log(4) and few.lower[0] < exact < few.value[0]
    assert few.lower[0] < many.lower[0] <= many.value[0]
    assert abs(many.lower[0] - exact) < 4 * many.error[0] + 0.01
    one_step = active.trajectory_eig(mdp, policies, [0], 1, num_outer=4000, seed=2)
    plug_in = active.reward_eig(policies).value[0]
    assert abs(one_step.value[0] - plug_in) < 4 * one_step.error[0] + 0.01
    with pytest.raises(InputError, match="at least 1"):
        active.trajectory_eig(mdp, policies, [0], 0)


def test_query_ranks_a_gridworld_posteriors_states(tmp_path, capsys):
    """``valuewalk query`` on a small posterior: every non-terminal state scored, best first,
    the heat map written; the error names the acquisition flag for a bad combination."""
    import pandas as pd

    from valuewalk.cli import main

    out = tmp_path / "grid"
    assert main(["gridworld", "--size", "3", "--out", str(out), "--chains", "2", "--warmup",
                 "30", "--samples", "20", "--max-tree-depth", "5", "--no-progress"]) == 0
    capsys.readouterr()
    arguments = ["query", "--mdp", str(out / "gridworld3_mdp.npz"), "--posterior",
                 str(out / "gridworld3_posterior.nc"), "--top", "3"]
    assert main([*arguments, "--out", str(tmp_path / "eig.csv")]) == 0
    printed = capsys.readouterr().out
    table = pd.read_csv(tmp_path / "eig.csv")
    assert len(table) == 8 and (tmp_path / "eig.png").exists()  # state 8 is terminal
    assert np.all(np.diff(table["value"]) <= 0)
    assert f"state {table['state'][0]:>5d}" in printed
    assert main([*arguments, "--acquisition", "action-entropy", "--trajectory-length", "3",
                 "--out", str(tmp_path / "bad.csv")]) == 2
    assert ("--trajectory-length scores trajectories by their reward EIG or at random; give "
            "--acquisition reward-eig or random") in capsys.readouterr().err
    assert main([*arguments, "--trajectory-length", "3", "--out",
                 str(tmp_path / "trajectory.csv")]) == 0
    assert "lower" in pd.read_csv(tmp_path / "trajectory.csv")  # its lower bound beside it
    assert main([*arguments, "--max-draws", "1", "--out", str(tmp_path / "few.csv")]) == 2
    assert "--max-draws must be at least 2" in capsys.readouterr().err
    assert main([*arguments, "--max-draws", "10", "--out", str(tmp_path / "few.csv")]) == 0
    few = pd.read_csv(tmp_path / "few.csv")  # fewer draws: a noisier estimate of the same
    assert len(few) == 8 and not np.allclose(few.sort_values("state")["value"],
                                             table.sort_values("state")["value"])
    # optimal-action EIG weighs the states the mean-reward apprentice (the loop's regret
    # policy) visits from the given start: from the goal's neighbour (state 1, next to the
    # terminal state 2 in the paper's gridworld) it visits fewer states than from the far
    # corner (state 6), so the two weightings rank differently or at least score differently
    from valuewalk.core.results import load_posterior
    from valuewalk.tabular.decisions import active
    from valuewalk.tabular.mdp.io import load_mdp

    mdp, posterior = load_mdp(out / "gridworld3_mdp.npz"), load_posterior(
        out / "gridworld3_posterior.nc")
    near, far = (active.rank(mdp, posterior, "optimal-action-eig", start_state=s)
                 for s in (1, 6))
    assert not np.allclose(near.sort_values("state")["value"],
                           far.sort_values("state")["value"])
    # no start state: the visits from a uniform start over the non-terminal states, the start
    # distribution of the loop's regret_uniform_start (a terminal start would only add the
    # terminal state's own visit and shrink every other weight)
    from valuewalk.tabular.mdp import optimal_q_values

    q_draws = active.posterior_q_draws(mdp, posterior)
    rewards = posterior.posterior["reward"].values
    apprentice = optimal_q_values(mdp, rewards.reshape(-1, mdp.num_states).mean(0))[1]
    uniform = ~mdp.terminal / np.count_nonzero(~mdp.terminal)
    alpha = active.posterior_rationality(posterior)
    expected = active.optimal_action_eig(active.boltzmann_policies(q_draws, alpha), q_draws,
                                         active.visitation(mdp, apprentice, uniform)).value
    ranked = active.rank(mdp, posterior, "optimal-action-eig", q_draws=q_draws)
    np.testing.assert_allclose(ranked.sort_values("state")["value"],
                               expected[~mdp.terminal], rtol=1e-12)
    # the command's --start-state is the rank's start_state; a state outside is one line
    assert main([*arguments, "--acquisition", "optimal-action-eig", "--start-state", "6",
                 "--out", str(tmp_path / "far.csv")]) == 0
    np.testing.assert_allclose(pd.read_csv(tmp_path / "far.csv").sort_values("state")["value"],
                               far.sort_values("state")["value"], rtol=1e-9)
    capsys.readouterr()
    assert main([*arguments, "--acquisition", "optimal-action-eig", "--start-state", "9",
                 "--out", str(tmp_path / "bad.csv")]) == 2
    assert "--start-state must be a state of the MDP (0 to 8), got 9" in capsys.readouterr().err


@pytest.mark.slow  # three posteriors (the fast CLI test below runs two rounds of the loop)
def test_the_active_loop_adds_one_answer_a_round_and_scores_its_apprentice():
    from compilations import compilations

    from valuewalk.core.driver import ChainConfig
    from valuewalk.experiments.active import ActiveConfig, apprentice_regret, run_active
    from valuewalk.tabular.mdp import optimal_q_values
    from valuewalk.tabular.mdp.gridworld import gridworld

    mdp, reward = gridworld(3)
    best = optimal_q_values(mdp, reward)[1]
    assert apprentice_regret(mdp, reward, best, 0) == pytest.approx(0.0, abs=1e-9)
    worst = np.full(mdp.num_states, 4)  # always "stay": never reaches the goal
    assert apprentice_regret(mdp, reward, worst, 0) > 1.0
    assert apprentice_regret(mdp, reward, best, None) == pytest.approx(0.0, abs=1e-9)
    assert apprentice_regret(mdp, reward, worst, None) == pytest.approx(np.mean(
        [apprentice_regret(mdp, reward, worst, s) for s in np.flatnonzero(~mdp.terminal)]))
    config = ActiveConfig(rounds=2, initial_pairs=4, warm_start=False, chains=ChainConfig(
        num_chains=2, num_warmup=40, num_samples=30, progress=False))
    with compilations() as count:
        run_active(mdp, reward, dataclasses.replace(config, rounds=1))
        one_round = count()
    with compilations() as count:
        table = run_active(mdp, reward, config)
        two_rounds = count()
    # the rounds' posteriors share programs where their shapes agree: the loop again with one
    # more round compiles less than its first two rounds did (the likelihood's rows grow in
    # powers of two, so most rounds have a shape seen before)
    assert two_rounds < one_round
    assert list(table["round"]) == [0, 1, 2] and list(np.diff(table["pairs"])) == [1, 1]
    assert table["queried_state"].iloc[0] == -1
    assert not mdp.terminal[table["queried_state"].iloc[1:]].any()
    assert (table["regret_mean_reward"] >= -1e-9).all() and (table["seconds"] > 0).all()
    assert (table["regret_uniform_start"] >= -1e-9).all()
    assert set(table["variant"]) == {"exact"}


def test_the_active_loops_settings_are_checked_in_one_line():
    from valuewalk.experiments.active import ActiveConfig

    with pytest.raises(InputError, match="rounds must be at least 1"):
        ActiveConfig(rounds=0)
    with pytest.raises(InputError, match="variant must be one of"):
        ActiveConfig(variant="soft")
    with pytest.raises(InputError, match="eig_start must be one of state, uniform, got 'all'"):
        ActiveConfig(eig_start="all")


def test_the_active_command_runs_on_an_mdp_file_with_a_true_reward(tmp_path, capsys):
    """``valuewalk active --mdp``: one query on a gridworld file, its table and figure; a file
    without a true reward is refused in one line."""
    import pandas as pd

    from valuewalk.cli import main
    from valuewalk.tabular.mdp.gridworld import gridworld
    from valuewalk.tabular.mdp.io import save_mdp

    mdp, reward = gridworld(3)
    save_mdp(tmp_path / "with.npz", mdp, reward)
    save_mdp(tmp_path / "without.npz", mdp)
    common = ["--rounds", "1", "--chains", "2", "--warmup", "30", "--samples", "20",
              "--acquisition", "action-entropy", "--out", str(tmp_path / "out")]
    assert main(["active", "--mdp", str(tmp_path / "without.npz"), *common]) == 2
    err = capsys.readouterr().err
    assert "holds no true reward" in err and len(err.strip().splitlines()) == 1
    assert main(["active", "--mdp", str(tmp_path / "with.npz"), *common, "--variant",
                 "paper"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"active learning on {tmp_path / 'with.npz'} (9 states)")
    assert "the paper's approximate posterior" in out.splitlines()[0]
    table = pd.read_csv(tmp_path / "out" / "active_action-entropy_seed0.csv")
    assert list(table["round"]) == [0, 1] and list(table["pairs"]) == [5, 6]
    assert set(table["variant"]) == {"paper"}
    # where a round's seconds went: a warmup and draws inside the round's own seconds, at
    # least the asked draws a chain, NUTS's leapfrog steps (at most 2^depth - 1 a draw)
    assert (table["warmup_seconds"] > 0).all() and (table["draw_seconds"] > 0).all()
    assert (table["warmup_seconds"] + table["draw_seconds"] < table["seconds"]).all()
    assert (table["draws"] >= 20).all()
    assert table["leapfrog_steps"].between(1, 1023).all()
    assert "leapfrog steps a draw" in out
    assert (tmp_path / "out" / "active_action-entropy_seed0.png").exists()


def _moment_gaps(first, second):
    """Per reward, ``|difference of posterior means (sds)|`` over the combined MCSE."""
    import arviz as az

    gaps = []
    for statistic, reduce in (("mean", "mean"), ("sd", "std")):
        values = [getattr(data.posterior["reward"], reduce)(("chain", "draw")).values
                  for data in (first, second)]
        errors = [az.mcse(data, var_names=["reward"], method=statistic)["reward"].values
                  for data in (first, second)]
        gaps.append(np.abs(values[0] - values[1]) / np.hypot(*errors))
    return float(np.max(gaps))


def test_a_warm_started_round_gives_the_fresh_posterior():
    """Two rounds of a loop on a fixed data set: the second starts from the first's chains and
    tuned parameters (50 warmup iterations re-tuning the step size, the mass matrix kept) on
    data with one more pair, and its
    posterior agrees with a fresh run's on the same data within 4 combined MCSEs on every
    reward's mean and sd; the same comparison against the first round's posterior (one pair
    fewer, a different posterior) is the negative control that must fail."""
    from valuewalk.core.driver import ChainConfig
    from valuewalk.data.demonstrations import Demonstrations
    from valuewalk.tabular.inference.valuewalk.sampling import sample_warm
    from valuewalk.tabular.mdp.gridworld import boltzmann_demonstrations, gridworld
    from valuewalk.tabular.model import ModelConfig

    mdp, reward = gridworld(3)
    demos = boltzmann_demonstrations(mdp, reward, 12, 1.0, seed=3)
    fewer = Demonstrations(demos.states[:-1], demos.actions[:-1])
    model = ModelConfig(rationality=1.0, prior_std=3.0)
    chains = ChainConfig(num_chains=4, num_warmup=300, num_samples=2000, seed=0,
                         progress=False)
    first, ended = sample_warm(mdp, fewer, model, chains=chains)
    warm, warm_ended = sample_warm(mdp, demos, model, chains=dataclasses.replace(
        chains, num_warmup=50, seed=1), warm_start=ended)
    fresh, _ = sample_warm(mdp, demos, model, chains=dataclasses.replace(chains, seed=2))
    assert "re-tuning the step size" in warm.posterior.attrs["warm_start"]
    assert fresh.posterior.attrs["warm_start"] == "none"
    # the warm run's mass matrix is the first run's draws' variance in its own coordinates
    # (every chain alike, not the first run's per-chain matrices), and its step size is tuned
    # again
    from valuewalk.tabular.inference.valuewalk.sampling import warm_parameters

    metric = np.asarray(warm_ended.parameters.inverse_mass_matrix)
    assert np.allclose(metric, metric[0]) and not np.allclose(
        metric, np.asarray(ended.parameters.inverse_mass_matrix))
    assert len(ended.draws) == 4 * first.posterior.sizes["draw"]
    # without draws the warm start's own parameters stand
    assert warm_parameters(ended._replace(draws=None), None, False) is ended.parameters
    assert not np.allclose(warm.sample_stats["step_size"].values[:, 0],
                           np.asarray(ended.parameters.step_size))
    np.testing.assert_allclose(warm.sample_stats["step_size"].values[:, 0],
                               np.asarray(warm_ended.parameters.step_size))
    assert _moment_gaps(warm, fresh) < 4.0
    assert _moment_gaps(first, fresh) > 4.0


def test_the_loops_rounds_compile_once():
    """With the likelihood's rows padded to what the loop's last round needs, the rounds share
    their programs (counted per round through the loop's report; the counter's control: round
    0 compiles). Warm rounds: round 1 compiles the warm start's tuning (the step size re-tuned
    from the previous round's, a warmup of its own length), and no round after it compiles.
    Fresh rounds, after the warm loop: none compiles, round 0 included, since the warm loop's
    round 0 was a fresh round of the same shapes."""
    from compilations import compilations

    from valuewalk.core.driver import ChainConfig
    from valuewalk.experiments.active import ActiveConfig, run_active
    from valuewalk.tabular.mdp.gridworld import gridworld

    mdp, reward = gridworld(3)
    config = ActiveConfig(acquisition="action-entropy", rounds=5, initial_pairs=3,
                          chains=ChainConfig(num_chains=2, num_warmup=30, num_samples=30,
                                             progress=False), seed=4, warm_start=True)
    after_round = []
    with compilations() as count:
        table = run_active(mdp, reward, config, report=lambda line: after_round.append(count()))
    assert list(table["pairs"]) == [3, 4, 5, 6, 7, 8]
    per_round = np.diff([0, *after_round])
    assert per_round[0] > 0 and per_round[1] > 0, per_round  # round 0; round 1's warm tuning
    assert list(per_round[2:]) == [0] * 4, per_round
    after_round = []
    with compilations() as count:
        run_active(mdp, reward, dataclasses.replace(config, warm_start=False),
                   report=lambda line: after_round.append(count()))
    assert list(np.diff([0, *after_round])) == [0] * 6


def _optimal_action_eig_by_loops(policies, q_draws, weights):
    """The optimal-action EIG of the module docstring, one target and one action at a time
    (the estimator before it was vectorised), over all the draws."""
    greedy = q_draws.argmax(axis=-1)
    marginal = active._entropy(policies.mean(axis=0))
    total = np.zeros(policies.shape[1])
    for target in np.flatnonzero(weights > 0):
        conditional = np.zeros(policies.shape[1])
        for action in range(policies.shape[2]):
            group = greedy[:, target] == action
            if group.any():
                conditional += group.mean() * active._entropy(policies[group].mean(axis=0))
        total += weights[target] * (marginal - conditional)
    return total


def test_optimal_action_eig_equals_its_loops_and_truncates_to_the_most_visited(rng):
    free = draws_of_q(rng, 120)
    policies = active.boltzmann_policies(free, 2.0)
    weights = rng.dirichlet(np.ones(4))
    weights[1] = 0.0
    scores = active.optimal_action_eig(policies, free, weights, num_batches=1)
    np.testing.assert_allclose(scores.value, _optimal_action_eig_by_loops(policies, free, weights),
                               rtol=1e-10, atol=1e-14)
    top = active.target_states(weights, max_targets=2)
    assert len(top) == 2 and set(top) == set(np.argsort(-weights)[:2])
    truncated = active.optimal_action_eig(policies, free, weights, num_batches=1, max_targets=2)
    kept = np.where(np.isin(np.arange(4), top), weights, 0.0)
    np.testing.assert_allclose(truncated.value,
                               _optimal_action_eig_by_loops(policies, free, kept), rtol=1e-10)
    assert not np.allclose(truncated.value, scores.value)  # the truncation is a real change


def test_q_star_draws_do_not_depend_on_where_policy_iteration_starts():
    """The greedy starts from a posterior's sampled values save iterations only: Q*_R of the
    draws is the same from action 0 everywhere, from random policies and from the values'
    greedy policies (posterior_q_draws with and without the ``value`` variable)."""
    import arviz as az

    from valuewalk.tabular.likelihood import q_star_draws
    from valuewalk.tabular.mdp import optimal_q_values
    from valuewalk.tabular.mdp.random_mdp import random_mdp

    mdp, _ = random_mdp(30, 3, seed=2)
    rng = np.random.default_rng(5)
    rewards = rng.normal(size=(1, 6, mdp.num_states))
    plain = q_star_draws(mdp, rewards)
    started = q_star_draws(mdp, rewards, rng.integers(3, size=(1, 6, mdp.num_states)))
    np.testing.assert_allclose(started, plain, atol=1e-8)
    exact = np.stack([optimal_q_values(mdp, r)[0] for r in rewards[0]])
    np.testing.assert_allclose(plain[0], exact, atol=1e-6)
    values = exact.max(axis=-1) + 0.3 * rng.normal(size=(6, mdp.num_states))  # near V*
    with_values = az.from_dict(posterior={"reward": rewards, "value": values[None]})
    without = az.from_dict(posterior={"reward": rewards})
    np.testing.assert_allclose(active.posterior_q_draws(mdp, with_values),
                               active.posterior_q_draws(mdp, without), atol=1e-8)

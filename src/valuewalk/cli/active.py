"""Decisions from a tabular posterior: ``valuewalk query`` (where a demonstration teaches the
most), ``valuewalk active`` (the simulated loop) and ``valuewalk apprentice`` (the mean-reward
and the risk-aware BROIL policies, with their return and CVaR under the posterior)."""

from __future__ import annotations

import os

__all__ = ["add_commands", "command_query", "command_active", "command_apprentice"]


def add_commands(commands) -> None:
    from valuewalk.cli.options import name_flags
    from valuewalk.tabular.decisions.active import ACQUISITIONS
    from valuewalk.tabular.decisions.robust import BROIL_METHODS, COLUMNS_FROM_STATES

    query = commands.add_parser(
        "query", help="rank states by what an expert's answer there would teach",
        description="Score every non-terminal state of the MDP as a query to the expert, from "
                    "the reward posterior's draws (Q*_R of each, the Boltzmann expert of the "
                    "posterior's alpha), print the top K with their Monte Carlo errors and "
                    "write all of them to a CSV file (and, for a square gridworld, a heat map).")
    query.add_argument("--mdp", required=True, help="MDP .npz (the one the posterior is of)")
    query.add_argument("--posterior", required=True, help="posterior file (.nc)")
    query.add_argument("--acquisition", default="reward-eig", choices=ACQUISITIONS,
                       help="reward-eig: information about the reward; optimal-action-eig: "
                            "about the optimal actions where the apprentice goes; "
                            "action-entropy, reward-variance, random: baselines "
                            "(default: reward-eig)")
    query.add_argument("--trajectory-length", type=int, default=None,
                       help="score an H-step demonstration from each start state instead "
                            "(nested Monte Carlo reward EIG, or random starts with "
                            "--acquisition random)")
    query.add_argument("--top", type=int, default=5, help="states to print (default: 5)")
    query.add_argument("--max-draws", type=int, default=1000,
                       help="posterior draws to score with, evenly spread: each costs a Q* "
                            "solve, and the Monte Carlo errors grow as fewer are taken "
                            "(default: 1000)")
    query.add_argument("--alpha", type=float, default=None,
                       help="the expert's rationality (default: the posterior's)")
    query.add_argument("--start-state", type=int, default=None,
                       help="optimal-action-eig: the state the apprentice's visits start "
                            "from, which weight its targets (default: None, a uniform start "
                            "over the non-terminal states)")
    query.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    query.add_argument("--out", required=True, help="CSV file of every state's score")
    query.set_defaults(handler=command_query)
    name_flags(query, acquisition="--acquisition", trajectory_length="--trajectory-length")

    from valuewalk.cli.options import add_options
    from valuewalk.core.driver import ChainConfig
    from valuewalk.experiments.active import ACTIVE_CHAINS, ActiveConfig

    loop = commands.add_parser(
        "active", help="a simulated active-learning loop on a gridworld or an MDP file",
        description="On a SIZE x SIZE gridworld with its true reward (or an MDP file that "
                    "holds one, key true_reward): sample the posterior, "
                    "ask the simulated Boltzmann expert at the state the acquisition ranks "
                    "first, add the answer, resample; write DIR/active_ACQUISITION_seedK.csv "
                    "(per round: pairs, the queried state, the regret of the apprentice, the "
                    "posterior's reward variance, R-hat, ESS, seconds) and a figure.")
    problem = loop.add_mutually_exclusive_group(required=True)
    problem.add_argument("--size", type=int, help="gridworld width = height")
    problem.add_argument("--mdp", help="an MDP .npz with its true reward (key true_reward, as "
                                       "valuewalk gridworld writes)")
    loop.add_argument("--out", required=True, help="output directory")
    add_options(loop, ActiveConfig)
    add_options(loop, ChainConfig, "each round's chains", exclude=("seed", "progress"),
                defaults={name: getattr(ACTIVE_CHAINS, name) for name in (
                    "num_chains", "num_warmup", "num_samples", "target_ess", "max_minutes")})
    loop.set_defaults(handler=command_active)

    apprentice = commands.add_parser(
        "apprentice", help="the mean-reward, quantile and BROIL policies of a tabular "
                           "posterior",
        description="Solve for the apprentice of the posterior-mean reward, the greedy policy "
                    "of each state's reward quantile, and the BROIL policy "
                    "(lambda E[return] + (1 - lambda) CVaR_alpha[return] over the posterior's "
                    "reward draws, a linear programme over occupancy measures, solved whole or "
                    "by column generation), print each "
                    "one's expected return and CVaR under the posterior, and, where the MDP "
                    "file holds a true reward (key true_reward), its true return.")
    apprentice.add_argument("--mdp", required=True, help="MDP .npz (the posterior's)")
    apprentice.add_argument("--posterior", required=True, help="posterior file (.nc)")
    apprentice.add_argument("--risk-weight", type=float, default=0.5,
                            help="lambda in [0, 1]: 1 is the mean-reward policy (default: 0.5)")
    apprentice.add_argument("--cvar-alpha", type=float, default=0.95,
                            help="the CVaR level in [0, 1) (default: 0.95)")
    apprentice.add_argument("--start-state", type=int, default=0,
                            help="where the returns start (default: 0)")
    apprentice.add_argument("--max-draws", type=int, default=500,
                            help="posterior draws in the programme (default: 500)")
    apprentice.add_argument("--apprentice", default="all",
                            choices=("mean", "quantile", "broil", "all"),
                            help="which apprentice: greedy for the posterior-mean reward, "
                                 "greedy for each state's --quantile of the reward, BROIL, "
                                 "or all three (default: all)")
    apprentice.add_argument("--broil-method", default="auto", choices=BROIL_METHODS,
                            help="how BROIL's programme is solved: whole by HiGHS "
                                 "(programme), by column generation over deterministic "
                                 "policies (columns, for large MDPs), or columns from "
                                 f"{COLUMNS_FROM_STATES:,} states (auto) (default: auto)")
    apprentice.add_argument("--quantile", type=float, default=0.1,
                            help="the quantile apprentice's level in (0, 1) (default: 0.1)")
    apprentice.add_argument("--out", default=None,
                            help="write the policies [S, A] to this .npz (key: policy_NAME)")
    apprentice.set_defaults(handler=command_apprentice)
    name_flags(apprentice, risk_weight="--risk-weight", cvar_alpha="--cvar-alpha",
               quantile="--quantile")


def command_query(args) -> None:
    from valuewalk.core.atomic import replacing
    from valuewalk.core.errors import InputError
    from valuewalk.core.results import load_posterior
    from valuewalk.tabular.decisions.active import rank
    from valuewalk.tabular.mdp.io import load_mdp

    if not args.out.endswith(".csv"):
        raise InputError(f"--out must name a .csv file, got {args.out}")
    if args.top < 1:
        raise InputError(f"--top must be at least 1, got {args.top}")
    if args.max_draws < 2:
        raise InputError(f"--max-draws must be at least 2, got {args.max_draws}")
    mdp = load_mdp(args.mdp)
    if args.start_state is not None and not 0 <= args.start_state < mdp.num_states:
        raise InputError(f"--start-state must be a state of the MDP (0 to "
                         f"{mdp.num_states - 1}), got {args.start_state}")
    posterior = load_posterior(args.posterior)
    table = rank(mdp, posterior, args.acquisition, args.trajectory_length, args.alpha, args.seed,
                 max_draws=args.max_draws, start_state=args.start_state)
    what = (f"{args.trajectory_length}-step demonstration from the state"
            if args.trajectory_length else "answer at the state")
    print(f"{args.acquisition} of an expert's {what} (nats; +- Monte Carlo error)"
          + (f"; {table.attrs['note']}" if "note" in table.attrs else "") + ":")
    for row in table.head(args.top).itertuples():
        print(f"  state {row.state:>5d}  {row.value:.4f} +- {row.error:.4f}")

    with replacing(args.out) as temporary:
        table.to_csv(temporary, index=False)
    size = int(round(mdp.num_states ** 0.5))
    if size * size == mdp.num_states:
        from valuewalk.tabular.plots import acquisition_figure

        figure = os.path.splitext(args.out)[0] + ".png"
        acquisition_figure(table, size, figure, args.acquisition)
        print(f"wrote {args.out} and {figure}")
    else:
        print(f"wrote {args.out}")


def command_active(args) -> None:
    import dataclasses

    from valuewalk.cli.options import config_from_args
    from valuewalk.core.atomic import replacing
    from valuewalk.core.driver import ChainConfig
    from valuewalk.experiments.active import ActiveConfig, run_active
    from valuewalk.tabular.mdp.gridworld import gridworld
    from valuewalk.tabular.plots import active_figure

    if args.mdp is not None:
        from valuewalk.core.errors import InputError
        from valuewalk.core.npz import read_npz
        from valuewalk.tabular.mdp.io import load_mdp

        mdp, true_reward = load_mdp(args.mdp), read_npz(args.mdp, "MDP").get("true_reward")
        if true_reward is None:
            raise InputError(f"{args.mdp} holds no true reward (key true_reward): the loop "
                             "simulates the expert from it")
        where = f"{args.mdp} ({mdp.num_states} states)"
    else:
        mdp, true_reward = gridworld(args.size)
        where = f"the {args.size}x{args.size} gridworld"
    config = config_from_args(ActiveConfig, args,
                              chains=config_from_args(ChainConfig, args, progress=False))
    config = dataclasses.replace(config, chains=dataclasses.replace(config.chains,
                                                                    seed=config.seed))
    os.makedirs(args.out, exist_ok=True)
    print(f"active learning on {where}: {config.acquisition}, "
          f"{config.rounds} queries of "
          + (f"{config.trajectory_length} steps" if config.trajectory_length else "one action")
          + f", {config.initial_pairs} pairs to start, seed {config.seed}; "
          + ("the exact posterior" if config.variant == "exact" else
             "the paper's approximate posterior (softmax policy, no Jacobian)"), flush=True)
    table = run_active(mdp, true_reward, config, report=lambda line: print(line, flush=True))
    stem = os.path.join(args.out, f"active_{config.acquisition}_seed{config.seed}")
    with replacing(stem + ".csv") as temporary:
        table.to_csv(temporary, index=False)
    active_figure({config.acquisition: [table]}, stem + ".png")
    print(f"wrote {stem}.csv and {stem}.png")


def _broil_apprentice(mdp, rewards, start, args):
    """``(RobustPolicy, note or None)``: BROIL by ``--broil-method``, and for the column
    generation a line with its bounds."""
    from valuewalk.tabular.decisions.robust import (
        COLUMNS_FROM_STATES,
        broil_by_columns,
        broil_policy,
    )

    method = args.broil_method
    if method == "auto":
        method = "columns" if mdp.num_states >= COLUMNS_FROM_STATES else "programme"
    if method == "programme":
        return broil_policy(mdp, rewards, start, args.risk_weight, args.cvar_alpha,
                            method="programme"), None
    result, record = broil_by_columns(mdp, rewards, start, args.risk_weight, args.cvar_alpha)
    gap = (record.upper - record.lower) / (1 + abs(record.lower))
    return result, (f"BROIL by column generation: {record.columns} policies, "
                    f"{record.iterations} master solves, relative gap {gap:.1e} " +
                    ("(converged)" if record.converged else
                     "(NOT CONVERGED: the policy's objective is within the gap of the "
                     "optimum)"))


def _print_apprentices(mdp, policies, start, true_reward, cvar_alpha) -> None:
    """The table of ``policies`` (name -> RobustPolicy): E[return], CVaR and, where the MDP
    file holds one, the true return."""
    from valuewalk.tabular.decisions.robust import returns_of

    header = f"{'apprentice':<22} {'E[return]':>10} {f'CVaR {cvar_alpha:g}':>10}"
    print(header + (f" {'true return':>12}" if true_reward is not None else ""))
    for name, result in policies.items():
        line = f"{name:<22} {result.expected_return:>10.3f} {result.cvar:>10.3f}"
        if true_reward is not None:
            line += f" {float(returns_of(mdp, result.policy, true_reward[None], start)[0]):>12.3f}"
        print(line)


def command_apprentice(args) -> None:
    import numpy as np

    from valuewalk.core.errors import InputError
    from valuewalk.core.npz import read_npz
    from valuewalk.core.results import load_posterior
    from valuewalk.tabular.decisions.robust import evaluate
    from valuewalk.tabular.mdp import optimal_q_values
    from valuewalk.tabular.mdp.io import load_mdp

    mdp = load_mdp(args.mdp)
    if not 0 <= args.start_state < mdp.num_states:
        raise InputError(f"--start-state must lie in [0, {mdp.num_states}), got "
                         f"{args.start_state}")
    rewards = np.asarray(load_posterior(args.posterior).posterior["reward"].values)
    if rewards.shape[2] != mdp.num_states or rewards.ndim > 4:
        raise InputError(f"the posterior's rewards {rewards.shape[2:]} do not fit the MDP's "
                         f"{mdp.num_states} states and {mdp.num_actions} actions")
    flat = rewards.reshape((-1,) + rewards.shape[2:])
    flat = flat[np.unique(np.linspace(0, len(flat) - 1, min(args.max_draws, len(flat)))
                          .astype(int))]
    if not 0 < args.quantile < 1:
        raise InputError(f"--quantile must lie in (0, 1), got {args.quantile}")
    if args.out is not None and not args.out.endswith(".npz"):
        raise InputError(f"--out must name a .npz file, got {args.out}")
    start = np.eye(mdp.num_states)[args.start_state]
    true_reward = read_npz(args.mdp, "MDP").get("true_reward")
    chosen = ("mean", "quantile", "broil") if args.apprentice == "all" else (args.apprentice,)
    policies = {}

    def greedy_for(reward):
        policy = np.eye(mdp.num_actions)[optimal_q_values(mdp, reward)[1]]
        return evaluate(mdp, policy, flat, start, args.cvar_alpha)

    if "mean" in chosen:  # lambda = 1 of BROIL, without the programme
        policies["mean reward"] = greedy_for(flat.mean(axis=0))
    if "quantile" in chosen:
        policies[f"quantile {args.quantile:g}"] = greedy_for(
            np.quantile(flat, args.quantile, axis=0))
    note = None
    if "broil" in chosen:
        name = f"BROIL (lambda {args.risk_weight:g})"
        policies[name], note = _broil_apprentice(mdp, flat, start, args)
    _print_apprentices(mdp, policies, start, true_reward, args.cvar_alpha)
    if note:
        print(note)
    if args.out is not None:
        from valuewalk.core.npz import write_npz

        write_npz(args.out, **{f"policy_{name.split()[0].lower()}": result.policy
                               for name, result in policies.items()})
        print(f"wrote {args.out}")

"""``valuewalk query``: rank the states of an MDP by where a demonstration teaches the most."""

from __future__ import annotations

import os

__all__ = ["add_commands", "command_query", "command_active"]


def add_commands(commands) -> None:
    from valuewalk.cli.options import name_flags
    from valuewalk.tabular.active import ACQUISITIONS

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
                            "(nested Monte Carlo reward EIG)")
    query.add_argument("--top", type=int, default=5, help="states to print (default: 5)")
    query.add_argument("--alpha", type=float, default=None,
                       help="the expert's rationality (default: the posterior's)")
    query.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    query.add_argument("--out", required=True, help="CSV file of every state's score")
    query.set_defaults(handler=command_query)
    name_flags(query, acquisition="--acquisition", trajectory_length="--trajectory-length")

    from valuewalk.cli.options import add_options
    from valuewalk.core.driver import ChainConfig
    from valuewalk.tabular.active_loop import ACTIVE_CHAINS, ActiveConfig

    loop = commands.add_parser(
        "active", help="a simulated active-learning loop on a gridworld",
        description="On a SIZE x SIZE gridworld with its true reward: sample the posterior, "
                    "ask the simulated Boltzmann expert at the state the acquisition ranks "
                    "first, add the answer, resample; write DIR/active_ACQUISITION_seedK.csv "
                    "(per round: pairs, the queried state, the regret of the apprentice, the "
                    "posterior's reward variance, R-hat, ESS, seconds) and a figure.")
    loop.add_argument("--size", type=int, required=True, help="gridworld width = height")
    loop.add_argument("--out", required=True, help="output directory")
    add_options(loop, ActiveConfig)
    add_options(loop, ChainConfig, "each round's chains", exclude=("seed",),
                defaults={name: getattr(ACTIVE_CHAINS, name) for name in (
                    "num_chains", "num_warmup", "num_samples", "progress")})
    loop.set_defaults(handler=command_active)


def command_query(args) -> None:
    from valuewalk.core.errors import InputError
    from valuewalk.core.results import load_posterior
    from valuewalk.tabular.active import rank
    from valuewalk.tabular.io import load_mdp

    if not args.out.endswith(".csv"):
        raise InputError(f"--out must name a .csv file, got {args.out}")
    if args.top < 1:
        raise InputError(f"--top must be at least 1, got {args.top}")
    mdp = load_mdp(args.mdp)
    posterior = load_posterior(args.posterior)
    table = rank(mdp, posterior, args.acquisition, args.trajectory_length, args.alpha,
                         args.seed)
    what = (f"{args.trajectory_length}-step demonstration from the state"
            if args.trajectory_length else "answer at the state")
    print(f"{args.acquisition} of an expert's {what} (nats; +- Monte Carlo error):")
    for row in table.head(args.top).itertuples():
        print(f"  state {row.state:>5d}  {row.value:.4f} +- {row.error:.4f}")
    from valuewalk.core.atomic import replacing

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
    from valuewalk.tabular.active_loop import ActiveConfig, run_active
    from valuewalk.tabular.gridworld import gridworld
    from valuewalk.tabular.plots import active_figure

    mdp, true_reward = gridworld(args.size)
    config = config_from_args(ActiveConfig, args, chains=config_from_args(ChainConfig, args))
    config = dataclasses.replace(config, chains=dataclasses.replace(config.chains,
                                                                    seed=config.seed))
    os.makedirs(args.out, exist_ok=True)
    print(f"active learning on the {args.size}x{args.size} gridworld: {config.acquisition}, "
          f"{config.rounds} queries of "
          + (f"{config.trajectory_length} steps" if config.trajectory_length else "one action")
          + f", {config.initial_pairs} pairs to start, seed {config.seed}", flush=True)
    table = run_active(mdp, true_reward, config, report=lambda line: print(line, flush=True))
    stem = os.path.join(args.out, f"active_{config.acquisition}_seed{config.seed}")
    with replacing(stem + ".csv") as temporary:
        table.to_csv(temporary, index=False)
    active_figure({config.acquisition: [table]}, stem + ".png")
    print(f"wrote {stem}.csv and {stem}.png")

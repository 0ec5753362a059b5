"""The ``valuewalk`` command line.

``valuewalk sample``   posterior over rewards of an MDP file given a demonstrations file
                       (``--method`` valuewalk, policywalk, policywalk-hmc, avril, mb-avril).
``valuewalk gridworld`` the paper's gridworld: files, posterior and figures in one directory
                       (``--compare``: the baselines, Figure 1 complete and the KS table).
``valuewalk demos generate`` scripted-expert demonstrations for gymnasium environments.
``valuewalk control run|sweep`` continuous-state imitation: ValueWalk, AVRIL, BC.

Bad input exits with status 2 and one line naming the problem (no traceback, no output file).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings

# The same as valuewalk.tabular.methods.METHODS (a test checks): importing that module here
# would load JAX before argparse can answer --help.
METHODS = ("valuewalk", "policywalk", "policywalk-hmc", "avril", "mb-avril")


def _add_target_options(parser: argparse.ArgumentParser, default_alpha: float) -> None:
    group = parser.add_argument_group("model")
    group.add_argument("--reward", choices=("state", "state-action"), default="state",
                       help="state-only rewards R[S] (chain over V[S]) or R[S,A] (chain over "
                            "Q[S,A]) (default: state)")
    group.add_argument("--alpha", type=float, default=default_alpha,
                       help=f"expert rationality alpha in P[a|s] ∝ exp(alpha Q*(s,a)) "
                            f"(default: {default_alpha:g})")
    group.add_argument("--prior", choices=("normal", "laplace"), default="normal",
                       help="independent prior on every reward entry (default: normal)")
    group.add_argument("--prior-mean", type=float, default=0.0, help="prior mean (default: 0)")
    group.add_argument("--prior-std", type=float, default=10.0,
                       help="prior standard deviation (default: 10)")
    group.add_argument("--policy", choices=("hard", "soft"), default="hard",
                       help="policy in the inverse Bellman map: hard argmax (exact) or softmax "
                            "(the paper's cheaper variant) (default: hard)")
    group.add_argument("--policy-temperature", type=float, default=10.0,
                       help="inverse temperature beta of the soft policy (default: 10)")
    group.add_argument("--no-jacobian", action="store_true",
                       help="drop log|det(I - gamma P_pi)| (approximate; the exact posterior "
                            "needs it)")


def _add_sampler_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("sampler (NUTS)")
    group.add_argument("--chains", type=int, default=4, help="number of chains (default: 4)")
    group.add_argument("--warmup", type=int, default=1000,
                       help="adaptation iterations per chain (default: 1000)")
    group.add_argument("--samples", type=int, default=1000,
                       help="kept draws per chain (default: 1000)")
    group.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    group.add_argument("--mass", choices=("diagonal", "dense"), default="diagonal",
                       help="mass matrix adapted in warmup (default: diagonal, measured faster "
                            "on the gridworlds)")
    group.add_argument("--max-tree-depth", type=int, default=10,
                       help="NUTS maximum tree depth (default: 10)")
    group.add_argument("--checkpoint", default=None,
                       help="checkpoint file (.npz) written while sampling; rerun the same "
                            "command to resume after an interruption (default: OUT.ckpt.npz)")
    group.add_argument("--no-progress", action="store_true", help="hide progress bars")


def _add_method_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group(
        "PolicyWalk (--method policywalk; also uses --chains, --seed, --no-progress)")
    group.add_argument("--pw-steps", type=int, default=1_000_000,
                       help="Metropolis steps per chain after burn-in (default: 1000000)")
    group.add_argument("--pw-thin", type=int, default=100,
                       help="keep every N-th step (default: 100)")
    group.add_argument("--pw-burn-in", type=int, default=10_000,
                       help="steps per chain discarded first (default: 10000)")
    group.add_argument("--pw-step", type=float, default=1.0,
                       help="grid step delta: one reward entry moves by +-delta (default: 1)")
    group.add_argument("--pw-proposal", choices=("grid", "uniform"), default="grid",
                       help="grid: +-delta (the original); uniform: delta * U(-1, 1), the same "
                            "posterior without the lattice (default: grid; gridworld --compare "
                            "uses uniform, see its help)")
    group = parser.add_argument_group(
        "AVRIL (--method avril|mb-avril; draws written: --chains x --samples)")
    group.add_argument("--avril-steps", type=int, default=20_000,
                       help="full-batch Adam steps (default: 20000)")
    group.add_argument("--avril-learning-rate", type=float, default=1e-2,
                       help="Adam learning rate (default: 0.01)")
    group.add_argument("--avril-td-weight", type=float, default=1.0,
                       help="weight of the TD term (default: 1)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="valuewalk",
        description="Bayesian inverse reinforcement learning by MCMC in value space.",
    )
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")

    sample = commands.add_parser(
        "sample", help="sample the reward posterior of an MDP given demonstrations",
        description="Sample the reward posterior p(R | D) of a finite MDP given expert "
                    "(state, action) pairs, and write it as an ArviZ netCDF file.",
    )
    sample.add_argument("--mdp", required=True,
                        help="MDP .npz: transitions (S,A,S), gamma, optional terminal (S,)")
    sample.add_argument("--demos", required=True,
                        help="demonstrations .npz: states (N,), actions (N,), optional episode")
    sample.add_argument("--out", required=True, help="posterior file to write (.nc)")
    sample.add_argument("--method", choices=METHODS, default="valuewalk",
                        help="valuewalk (NUTS in value space, default); policywalk (Metropolis "
                             "on a reward grid, re-solving the MDP); policywalk-hmc (NUTS in "
                             "reward space, re-solving the MDP); avril, mb-avril (variational: "
                             "draws from the fitted Gaussian). All but AVRIL target the exact "
                             "posterior; --policy and --no-jacobian apply to valuewalk only")
    _add_target_options(sample, default_alpha=3.0)
    _add_sampler_options(sample)
    _add_method_options(sample)

    grid = commands.add_parser(
        "gridworld", help="the paper's gridworld experiment (Figure 1)",
        description="Build the WxW gridworld and 50 Boltzmann demonstrations (alpha = 1), "
                    "sample the exact posterior and draw the figures into DIR.",
    )
    grid.add_argument("--size", type=int, required=True, help="grid width = height (3, 6, 12, ...)")
    grid.add_argument("--out", default="out", help="output directory (default: out)")
    grid.add_argument("--pairs", type=int, default=50,
                      help="number of demonstration pairs (default: 50)")
    grid.add_argument("--demo-seed", type=int, default=0,
                      help="seed of the demonstrations (default: 0)")
    grid.add_argument("--compare", action="store_true",
                      help="also run PolicyWalk, AVRIL and MB-AVRIL: Figure 1 complete "
                           "(ValueWalk histograms with the AVRIL and MB-AVRIL densities) and a "
                           "table of per-state Kolmogorov-Smirnov tests, ValueWalk vs PolicyWalk. "
                           "PolicyWalk runs with --pw-proposal uniform here: grid draws lie on a "
                           "lattice of step delta, which a KS test on thousands of draws detects "
                           "even though the moments agree")
    _add_target_options(grid, default_alpha=1.0)
    _add_sampler_options(grid)
    _add_method_options(grid)

    demos = commands.add_parser("demos", help="expert demonstrations for gymnasium environments")
    demos_commands = demos.add_subparsers(dest="demos_command", metavar="ACTION", required=True)
    generate = demos_commands.add_parser(
        "generate", help="roll out a scripted expert and write its transitions",
        description="Roll out the scripted, epsilon-random expert of ENV_ID (CartPole-v1, "
                    "Acrobot-v1, LunarLander-v3) and write flat transitions: observations, "
                    "actions, next_observations, terminated, truncated, episode, returns.",
    )
    generate.add_argument("--env", required=True, help="gymnasium environment id")
    generate.add_argument("--trajectories", type=int, default=1000,
                          help="number of episodes (default: 1000)")
    generate.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    generate.add_argument("--epsilon", type=float, default=None,
                          help="probability of a uniformly random action (default: the "
                               "environment's preset)")
    generate.add_argument("--out", required=True, help="demonstrations file to write (.npz)")
    generate.add_argument("--no-progress", action="store_true", help="hide progress bars")

    control = commands.add_parser(
        "control", help="continuous-state imitation: ValueWalk, AVRIL, BC on gymnasium tasks")
    control_commands = control.add_subparsers(dest="control_command", metavar="ACTION",
                                              required=True)
    run = control_commands.add_parser(
        "run", help="fit one method on one training set and evaluate it",
        description="Fit METHOD on the first N trajectories of training split K of a "
                    "demonstrations file (the last 100 trajectories are held out), evaluate the "
                    "apprentice for --episodes episodes and write DIR/metrics.json (and, for "
                    "valuewalk, DIR/posterior.nc).")
    run.add_argument("--method", choices=("valuewalk", "avril", "bc"), required=True)
    run.add_argument("--trajectories", type=int, required=True,
                     help="number of training trajectories")
    run.add_argument("--split", type=int, default=0, help="training split 0..4 (default: 0)")
    run.add_argument("--out", required=True, help="output directory")
    _add_control_options(run)

    sweep = control_commands.add_parser(
        "sweep", help="every (method, trajectories, split) job; results.csv and figures",
        description="Run every job not yet finished (a job is finished when its metrics.json "
                    "exists), then write DIR/results.csv and the figures (returns against "
                    "trajectories; held-out log-likelihood and entropy).")
    sweep.add_argument("--trajectories", default="1,3,7,10,15",
                       help="comma-separated trajectory counts (default: 1,3,7,10,15)")
    sweep.add_argument("--splits", type=int, default=5, help="number of splits (default: 5)")
    sweep.add_argument("--methods", default="valuewalk,avril,bc",
                       help="comma-separated methods (default: valuewalk,avril,bc)")
    sweep.add_argument("--out", required=True, help="output directory")
    sweep.add_argument("--ray-address", default=None,
                       help="run the jobs on this Ray cluster (needs the ray extra)")
    sweep.add_argument("--workers", type=int, default=1,
                       help="local worker processes (default: 1)")
    _add_control_options(sweep)
    return parser


def _add_control_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", required=True, help="gymnasium environment id "
                        "(Box observations, Discrete actions)")
    parser.add_argument("--demos", required=True, help="demonstrations file (demos generate)")
    parser.add_argument("--episodes", type=int, default=300,
                        help="evaluation episodes of the apprentice (default: 300)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    group = parser.add_argument_group("ValueWalk NUTS budget (default: the environment preset, "
                                      "the paper's: 2000 + 5000, LunarLander 4000 + 10000)")
    group.add_argument("--chains", type=int, default=4, help="chains (default: 4)")
    group.add_argument("--warmup", type=int, default=None, help="warmup iterations per chain")
    group.add_argument("--samples", type=int, default=None, help="draws per chain")
    group.add_argument("--max-tree-depth", type=int, default=10,
                       help="NUTS maximum tree depth (default: 10)")
    group.add_argument("--apprentice", choices=("median", "mean", "quantile"), default="median",
                       help="greedy in the posterior median of Q (the paper's), the mean, or "
                            "the 10%% quantile (risk-averse) (default: median)")
    from valuewalk.control import SUCCESSOR_SETS  # light: numpy only

    group.add_argument("--successors", choices=SUCCESSOR_SETS, default="empirical",
                       help="the one recorded successor of each pair (the strictly batch "
                            "setting, default), or every demonstrated state with every action "
                            "and successors from the simulator (CartPole, Acrobot)")
    group = parser.add_argument_group("BC / AVRIL")
    group.add_argument("--training-steps", type=int, default=None,
                       help="Adam steps (default: 10000)")
    parser.add_argument("--no-progress", action="store_true", help="hide progress bars")


def _configs(args):
    from valuewalk.baselines.tabular_avril import AvrilConfig
    from valuewalk.inference import SamplerConfig
    from valuewalk.tabular.methods import MethodConfigs
    from valuewalk.tabular.policywalk import PolicyWalkConfig
    from valuewalk.tabular.valuewalk import TargetConfig

    target = TargetConfig(
        reward_type=args.reward,
        rationality=args.alpha,
        prior=args.prior,
        prior_mean=args.prior_mean,
        prior_std=args.prior_std,
        policy=args.policy,
        policy_temperature=args.policy_temperature,
        jacobian=not args.no_jacobian,
    )
    sampler = SamplerConfig(
        num_chains=args.chains,
        num_warmup=args.warmup,
        num_samples=args.samples,
        seed=args.seed,
        dense_mass=args.mass == "dense",
        max_num_doublings=args.max_tree_depth,
        progress=not args.no_progress,
    )
    policywalk = PolicyWalkConfig(
        num_chains=args.chains,
        num_steps=args.pw_steps,
        thin=args.pw_thin,
        burn_in=args.pw_burn_in,
        step=args.pw_step,
        proposal=args.pw_proposal,
        seed=args.seed,
        progress=not args.no_progress,
    )
    avril = AvrilConfig(
        num_steps=args.avril_steps,
        learning_rate=args.avril_learning_rate,
        td_weight=args.avril_td_weight,
        num_chains=args.chains,
        num_samples=args.samples,
        seed=args.seed,
    )
    return MethodConfigs(target=target, sampler=sampler, policywalk=policywalk, avril=avril)


def _sample_and_report(mdp, demos, args, out_path: str, method: str, own_checkpoint=True):
    from valuewalk.diagnostics import reward_summary, sampler_warnings
    from valuewalk.results import save_posterior
    from valuewalk.tabular.methods import run_method

    # --checkpoint names the command's own run; the --compare runs keep theirs next to their file.
    checkpoint = (own_checkpoint and args.checkpoint) or f"{out_path}.ckpt.npz"
    print(f"method {method}")
    posterior = run_method(method, mdp, demos, _configs(args), checkpoint_path=checkpoint)
    save_posterior(out_path, posterior)
    if os.path.exists(checkpoint):
        os.remove(checkpoint)
    import pandas as pd

    with pd.option_context("display.max_rows", 60, "display.max_columns", 20, "display.width", 200):
        print(reward_summary(posterior))
    print(_run_line(posterior))
    for note in sampler_warnings(posterior):
        print(f"warning: {note}", file=sys.stderr)
    print(f"wrote {out_path}")
    return posterior


def _run_line(posterior) -> str:
    """One line of timing and sampler statistics, whatever the method."""
    line = f"sampling time {posterior.posterior.attrs['sampling_time']:.1f} s"
    stats = posterior.get("sample_stats")
    if stats is not None and "n_steps" in stats:
        line += (f"; leapfrog steps per draw {float(stats['n_steps'].mean()):.1f}; "
                 f"step size {float(stats['step_size'].mean()):.3g}; "
                 f"divergences {int(stats['diverging'].sum())}")
    elif stats is not None and "policy_switches" in stats:
        line += f"; acceptance rate {float(stats['acceptance_rate'].mean()):.3f}"
    else:
        line += f"; final loss {posterior.posterior.attrs.get('final_loss', float('nan')):.4g}"
    return line


def _command_sample(args) -> None:
    from valuewalk.errors import InputError
    from valuewalk.io import load_demonstrations, load_mdp

    _configs(args)  # validate options before reading files
    mdp = load_mdp(args.mdp)
    demos = load_demonstrations(args.demos)
    try:
        demos.check_against(mdp.num_states, mdp.num_actions)
    except InputError as error:
        raise InputError(f"{args.demos} does not fit {args.mdp}: {error}") from None
    if not args.out.endswith(".nc"):
        raise InputError(f"--out must name a .nc file, got {args.out}")
    out_dir = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(out_dir):
        raise InputError(f"output directory {out_dir} does not exist")
    _sample_and_report(mdp, demos, args, args.out, args.method)


def _command_gridworld(args) -> None:
    from valuewalk import plots
    from valuewalk.envs.gridworld import boltzmann_demonstrations, gridworld
    from valuewalk.errors import InputError
    from valuewalk.io import save_demonstrations, save_mdp

    if args.size < 2:
        raise InputError(f"--size must be at least 2, got {args.size}")
    if args.pairs < 1:
        raise InputError(f"--pairs must be at least 1, got {args.pairs}")
    _configs(args)
    os.makedirs(args.out, exist_ok=True)
    mdp, true_reward = gridworld(args.size)
    demos = boltzmann_demonstrations(mdp, true_reward, args.pairs, args.alpha, seed=args.demo_seed)
    prefix = os.path.join(args.out, f"gridworld{args.size}")
    save_mdp(f"{prefix}_mdp.npz", mdp)
    save_demonstrations(f"{prefix}_demos.npz", demos)
    print(f"gridworld {args.size}x{args.size}: {len(demos)} demonstration pairs")
    posterior = _sample_and_report(mdp, demos, args, f"{prefix}_posterior.nc", "valuewalk")
    figures = plots.gridworld_figures(posterior, true_reward, args.size, demos, prefix)
    if args.compare:
        figures += _compare(mdp, demos, args, prefix, posterior, true_reward)
    for path in figures:
        print(f"wrote {path}")


def _compare(mdp, demos, args, prefix, posterior, true_reward) -> list[str]:
    """Figure 1 complete and the KS table, ValueWalk vs PolicyWalk (``--compare``)."""
    import pandas as pd

    from valuewalk import plots
    from valuewalk.diagnostics import ks_table

    continuous = argparse.Namespace(**{**vars(args), "pw_proposal": "uniform"})
    others = {method: _sample_and_report(mdp, demos, continuous,
                                         f"{prefix}_{method}_posterior.nc", method,
                                         own_checkpoint=False)
              for method in ("policywalk", "avril", "mb-avril")}
    table = ks_table(posterior, others["policywalk"])
    table_path = f"{prefix}_ks_valuewalk_vs_policywalk.csv"
    table.to_csv(table_path, index=False)
    with pd.option_context("display.max_rows", 200, "display.width", 200):
        print("two-sample Kolmogorov-Smirnov tests per state, ValueWalk vs PolicyWalk draws "
              "(each thinned to its ESS):")
        print(table.to_string(index=False, float_format=lambda x: f"{x:.3g}"))
    print(f"smallest p-value {table['p_value'].min():.3g} over {len(table)} states")
    figure = plots.comparison_figure(posterior, others, args.size,
                                     f"{prefix}_compare.png", true_reward)
    return [table_path, figure]


def _command_demos(args) -> None:
    import numpy as np

    from valuewalk.continuous.data import Transitions, save_transitions
    from valuewalk.envs.experts import generate_demonstrations
    from valuewalk.errors import InputError

    if not args.out.endswith(".npz"):
        raise InputError(f"--out must name a .npz file, got {args.out}")
    out_dir = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(out_dir):
        raise InputError(f"output directory {out_dir} does not exist")
    data = Transitions(**generate_demonstrations(args.env, args.trajectories, args.seed,
                                                 args.epsilon, progress=not args.no_progress))
    save_transitions(args.out, data)
    returns = data.returns
    print(f"{args.env}: {data.num_episodes} episodes, {len(data)} transitions; expert return "
          f"{np.mean(returns):.1f} +- {np.std(returns):.1f} (min {np.min(returns):.1f}, max "
          f"{np.max(returns):.1f})")
    print(f"wrote {args.out}")


def _job_config(args, method: str, trajectories: int, split: int, out: str):
    from valuewalk.control import JobConfig

    return JobConfig(env_id=args.env, method=method, demos_path=args.demos,
                     trajectories=trajectories, split=split, out_dir=out,
                     episodes=args.episodes, seed=args.seed, num_chains=args.chains,
                     num_warmup=args.warmup, num_samples=args.samples,
                     max_tree_depth=args.max_tree_depth, apprentice=args.apprentice,
                     successors=args.successors, training_steps=args.training_steps,
                     progress=not args.no_progress)


def _command_control(args) -> None:
    from valuewalk import control
    from valuewalk.errors import InputError

    if args.control_command == "run":
        metrics = control.run_job(_job_config(args, args.method, args.trajectories, args.split,
                                              args.out))
        print(json.dumps(metrics, indent=2))
        print(f"wrote {os.path.join(args.out, 'metrics.json')}")
        return
    try:
        counts = [int(n) for n in args.trajectories.split(",")]
    except ValueError:
        raise InputError(f"--trajectories must be comma-separated integers, got "
                         f"{args.trajectories!r}") from None
    methods = args.methods.split(",")
    for method in methods:
        if method not in control.CONTROL_METHODS:
            raise InputError(f"unknown method {method!r} in --methods")
    base = _job_config(args, methods[0], counts[0], 0, args.out)
    control.sweep(base, methods, counts, args.splits, args.ray_address, args.workers)
    print(f"wrote {os.path.join(args.out, 'results.csv')}")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.version:
        from valuewalk import __version__

        print(f"valuewalk {__version__}")
        return 0
    if args.command is None:
        parser.print_help()
        return 2
    from valuewalk.errors import InputError

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            commands = {"sample": _command_sample, "gridworld": _command_gridworld,
                        "demos": _command_demos, "control": _command_control}
            commands[args.command](args)
    except InputError as error:
        print(f"valuewalk: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("valuewalk: interrupted; rerun the same command to resume from the checkpoint",
              file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

"""``valuewalk demos generate`` and ``valuewalk control run|sweep``: parse -> config -> one
library call."""

from __future__ import annotations

import dataclasses
import functools
import json
import os

from valuewalk.cli.options import (
    add_options,
    add_sampler_options,
    config_from_args,
    name_flags,
    option_value,
    sampler_settings_from_args,
)
from valuewalk.continuous.presets import CONVERGE_RULE, ModelChoice
from valuewalk.core.driver import ChainConfig
from valuewalk.experiments.control import CONTROL_METHODS, JobConfig

__all__ = [
    "JOB_REQUIRED", "CONTROL_CHAIN_DEFAULTS", "CONTROL_CHAIN_HELP", "PER_JOB", "add_commands",
    "command_demos", "command_control_run", "command_control_sweep", "command_navigation",
    "command_reward_predict", "command_reward_slice",
]

JOB_REQUIRED = ("env_id", "demos_path")
# Control jobs draw until the rewards at the evaluation points converge, within a wall-time
# budget; warmup and draws None: those of --budget (valuewalk.continuous.presets).
CONTROL_CHAIN_DEFAULTS = {"num_warmup": None, "num_samples": None, **CONVERGE_RULE}
CONTROL_CHAIN_HELP = {
    "target_ess": "keep drawing past --samples until the min bulk ESS of the rewards reaches "
                  "this and their max R-hat is at most --max-rhat",
    "max_minutes": "wall-time budget of the job in minutes, over all its invocations (a "
                   "resumed job has what is left); at the budget it stops with what it has, "
                   "NOT CONVERGED"}
PER_JOB = ("method", "trajectories", "split", "out_dir")


def add_commands(commands) -> None:
    demos = commands.add_parser("demos", help="expert demonstrations for gymnasium environments")
    demos_commands = demos.add_subparsers(dest="demos_command", metavar="ACTION", required=True)
    generate = demos_commands.add_parser(
        "generate", help="roll out a scripted expert and write its transitions",
        description="Roll out the scripted, Boltzmann-rational expert of ENV_ID (CartPole-v1, "
                    "Acrobot-v1, LunarLander-v3, valuewalk/SafeNavigation-v0) and write flat "
                    "transitions (observations, actions, next_observations, terminated, "
                    "truncated, episode, returns), or a Minari dataset (--format minari).")
    generate.add_argument("--env", required=True, help="gymnasium environment id")
    generate.add_argument("--trajectories", type=int, default=1000,
                          help="number of episodes (default: 1000)")
    generate.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    generate.add_argument("--rationality", type=float, default=None,
                          help="the Boltzmann expert's rationality, softmax(rationality * "
                               "preferences) (default: the environment's preset)")
    generate.add_argument("--epsilon", type=float, default=None,
                          help="probability of an extra uniformly random action (default: "
                               "the expert's own, none for every scripted expert)")
    generate.add_argument("--out", required=True,
                          help="demonstrations file to write (.npz), or the directory of the "
                               "Minari dataset (--format minari)")
    generate.add_argument("--format", default="npz", choices=("npz", "minari"),
                          help="valuewalk's .npz (default) or a local Minari dataset (HDF5), "
                               "which control run --demos reads as well")
    generate.add_argument("--dataset-id", default=None,
                          help="the Minari dataset id (default: "
                               "valuewalk/<env>/expert-seed<seed>-v0)")
    generate.add_argument("--no-progress", action="store_true", help="hide progress bars")
    generate.set_defaults(handler=command_demos)
    name_flags(generate, num_trajectories="--trajectories", rationality="--rationality")

    control = commands.add_parser(
        "control", help="continuous-state imitation: ValueWalk, AVRIL, BC on gymnasium tasks")
    control_commands = control.add_subparsers(dest="control_command", metavar="ACTION",
                                              required=True)
    run = control_commands.add_parser(
        "run", help="fit one method on one training set and evaluate it",
        description="Fit METHOD on the first N trajectories of training split K of a "
                    "demonstrations file (the last --held-out trajectories, 100 by default, are "
                    "held out for the test metrics), evaluate the "
                    "apprentice for --episodes episodes and write DIR/metrics.json (and, for "
                    "valuewalk, DIR/posterior.nc).")
    add_options(run, JobConfig, required=JOB_REQUIRED + ("method", "trajectories", "out_dir"))
    _add_sampler_options(run)
    run.set_defaults(handler=command_control_run)

    sweep = control_commands.add_parser(
        "sweep", help="every (method, trajectories, split) job; results.csv and figures",
        description="Run every job not yet finished (a job is finished when its metrics.json "
                    "exists), then write DIR/results.csv and the figures (returns against "
                    "trajectories; held-out log-likelihood and entropy).")
    sweep.add_argument("--trajectories", default="1,3,7,10,15",
                       help="comma-separated trajectory counts (default: 1,3,7,10,15)")
    sweep.add_argument("--splits", type=int, default=5, help="number of splits (default: 5)")
    sweep.add_argument("--methods", default=",".join(CONTROL_METHODS),
                       help=f"comma-separated methods (default: {','.join(CONTROL_METHODS)})")
    sweep.add_argument("--out", required=True, help="output directory")
    sweep.add_argument("--ray-address", default=None,
                       help="run the jobs on this Ray cluster (needs the ray extra)")
    sweep.add_argument("--workers", type=int, default=1,
                       help="local worker processes (default: 1)")
    add_options(sweep, JobConfig, required=JOB_REQUIRED, exclude=PER_JOB)
    _add_sampler_options(sweep)
    sweep.set_defaults(handler=command_control_sweep)
    name_flags(sweep, splits="--splits", trajectories="--trajectories",
               ray_address="--ray-address", out_dir="--out")

    from valuewalk.experiments.navigation import NAVIGATION_CHAINS, NavigationConfig

    navigation = commands.add_parser(
        "navigation", help="the safe-navigation task: continuous actions, end to end",
        description="Demonstrations of the navigation expert, continuous-action ValueWalk, the "
                    "Q-median apprentice, the reward posterior over the whole state space (a "
                    "GP fitted to the reward draws) with its held-out calibration, value-"
                    "iteration apprentices on that reward (mean and risk-averse), the BROIL "
                    "apprentice over its draws (mean and CVaR of the return), heat maps "
                    "(DIR/navigation.png) and DIR/report.json.")
    add_options(navigation, NavigationConfig, required=("out_dir",))
    add_options(navigation, ChainConfig, "chains (drawn on until --target-ess and --max-rhat "
                                         "hold, within --max-minutes)",
                exclude=("seed", "progress"),
                defaults={name: getattr(NAVIGATION_CHAINS, name) for name in (
                    "num_chains", "num_warmup", "num_samples", "target_ess", "max_rhat",
                    "max_minutes")})
    add_options(navigation, ModelChoice, "model (default: the navigation model's, "
                                         "valuewalk.experiments.navigation.NAVIGATION_MODEL)",
                help_overrides={
                    "q_model": "Q-model (default: last-layer over a 16-unit network; mlp is "
                                "the paper's network)",
                    "gp_lengthscale": "length-scale of the GP prior over state + action "
                                      "(default: the navigation model's, 1)",
                    "weight_prior_std": "sd of the Gaussian prior on every sampled parameter "
                                        "of the Q-model (default: the navigation model's, 1)",
                    "rationality": "the Boltzmann rationality alpha the model assumes "
                                   "(default: the navigation model's, 5)"})
    add_sampler_options(navigation, "sampler")
    navigation.set_defaults(handler=command_navigation)

    reward = commands.add_parser(
        "reward", help="the reward posterior at new states and actions (continuous ValueWalk)")
    reward_commands = reward.add_subparsers(dest="reward_command", metavar="ACTION",
                                            required=True)
    predict = reward_commands.add_parser(
        "predict", help="predict the reward posterior from a posterior file",
        description="Fit a (warped) Gaussian process to the reward draws stored in a "
                    "continuous ValueWalk posterior file and write the predicted reward "
                    "posterior (mean, sd, 5/25/50/75/95% quantiles, draws) at the states and "
                    "actions of --inputs (an .npz with 'states' [B, d] and 'actions' [B] "
                    "integers or [B, k]).")
    predict.add_argument("--posterior", required=True, help="posterior file (posterior.nc)")
    predict.add_argument("--inputs", required=True, help=".npz with states and actions")
    predict.add_argument("--warp", default="auto", choices=("auto", "yeo-johnson", "none"),
                         help="warp of the GP (default: auto)")
    _add_far_prior_options(predict)
    predict.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    predict.add_argument("--out", required=True, help="predictions file to write (.npz)")
    predict.set_defaults(handler=command_reward_predict)
    slice_ = reward_commands.add_parser(
        "slice", help="a 2-D slice of the predicted reward posterior, and its calibration",
        description="Fit the reward GP to a continuous ValueWalk posterior file, draw the "
                    "posterior mean and sd of the reward over two state dimensions (the others "
                    "at the evaluation points' mean, the action fixed) and print the coverage "
                    "of its 50% and 90% intervals at held-out evaluation points.")
    slice_.add_argument("--posterior", required=True, help="posterior file (posterior.nc)")
    slice_.add_argument("--dims", default="0,1",
                        help="the two state dimensions, comma-separated (default: 0,1)")
    slice_.add_argument("--action", default="0",
                        help="the action: an integer for Discrete actions, comma-separated "
                             "numbers for Box actions (default: 0)")
    slice_.add_argument("--resolution", type=int, default=60,
                        help="grid points per axis (default: 60)")
    slice_.add_argument("--warp", default="auto", choices=("auto", "yeo-johnson", "none"),
                        help="warp of the GP (default: auto)")
    _add_far_prior_options(slice_)
    slice_.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    slice_.add_argument("--out", required=True, help="figure to write (.png)")
    slice_.set_defaults(handler=command_reward_slice)


def _add_far_prior_options(parser) -> None:
    from valuewalk.continuous.reward_gp import FAR_MARGIN, FAR_PRIORS

    parser.add_argument("--far-prior", default="mean", choices=FAR_PRIORS,
                        help="the GP's prior mean away from the evaluation points: the "
                             "draws' pooled mean, or pessimistic (below every demonstrated "
                             "reward by --far-margin pooled sds: unvisited inputs taken to be "
                             "worse; valuewalk navigation's default) (default: mean)")
    parser.add_argument("--far-margin", type=float, default=FAR_MARGIN,
                        help=f"pooled sds of the pessimistic far prior (default: {FAR_MARGIN:g})")


def _far_reward(args, draws):
    from valuewalk.continuous.reward_gp import far_reward_of

    return far_reward_of(draws, args.far_prior, args.far_margin)


def _add_sampler_options(parser) -> None:
    add_options(parser, ModelChoice, "ValueWalk model (default: the environment's preset)")
    add_options(parser, ChainConfig, "ValueWalk chains (default: those of --budget: "
                                     "converge, warmup 300 and at least 200 draws; paper, the "
                                     "paper's 2000 + 5000, LunarLander 4000 + 10000, as a "
                                     "minimum; then on to convergence)",
                exclude=("seed", "progress"), defaults=CONTROL_CHAIN_DEFAULTS,
                help_overrides=CONTROL_CHAIN_HELP)
    add_sampler_options(parser, "ValueWalk sampler")


def _job_config(args, **per_job) -> JobConfig:
    from valuewalk.continuous.presets import preset_chains

    env_id, seed = option_value(JobConfig, args, "env_id"), option_value(JobConfig, args, "seed")
    progress = option_value(JobConfig, args, "progress")
    chains = preset_chains(env_id, seed=seed, num_chains=option_value(ChainConfig, args,
                                                                       "num_chains"),
                           progress=progress, budget=option_value(JobConfig, args, "budget"))
    budget = {name: option_value(ChainConfig, args, name) for name in ("num_warmup",
                                                                       "num_samples")}
    rule = {name: option_value(ChainConfig, args, name)
            for name in ("target_ess", "max_rhat", "max_minutes")}
    chains = dataclasses.replace(chains, **rule,
                                 **{k: v for k, v in budget.items() if v is not None})
    sampler = option_value(JobConfig, args, "sampler")
    return config_from_args(JobConfig, args, chains=chains,
                            model=config_from_args(ModelChoice, args),
                            sampler_settings=sampler_settings_from_args(args, sampler), **per_job)


def command_demos(args) -> None:
    import warnings

    import numpy as np

    from valuewalk.continuous.experts import generate_demonstrations
    from valuewalk.core.errors import InputError, ValueWalkWarning
    from valuewalk.data.minari import default_dataset_id, write_minari
    from valuewalk.data.transitions import NUM_TEST_TRAJECTORIES, save_transitions

    minari = args.format == "minari"
    if not minari and not args.out.endswith(".npz"):
        raise InputError(f"--out must name a .npz file, got {args.out} (or use --format minari "
                         "for a dataset directory)")
    if minari and os.path.exists(args.out):
        raise InputError(f"{args.out} exists; a Minari dataset is written to a new directory")
    out_dir = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(out_dir):
        raise InputError(f"output directory {out_dir} does not exist")
    data = generate_demonstrations(args.env, args.trajectories, args.seed, args.epsilon,
                                   progress=not args.no_progress, rationality=args.rationality)
    if minari:
        dataset_id = args.dataset_id or default_dataset_id(args.env, args.seed)
        write_minari(args.out, data, args.env, dataset_id,
                     algorithm_name=f"valuewalk scripted expert, seed {args.seed}")
    else:
        save_transitions(args.out, data)
    if data.num_episodes <= NUM_TEST_TRAJECTORIES:
        warnings.warn(f"{data.num_episodes} trajectories: control run holds out the last "
                      f"{NUM_TEST_TRAJECTORIES} for testing by default; pass it --held-out N "
                      f"with N below {data.num_episodes}, or generate more", ValueWalkWarning,
                      stacklevel=1)
    returns = data.returns
    print(f"{args.env}: {data.num_episodes} episodes, {len(data)} transitions; expert return "
          f"{np.mean(returns):.1f} +- {np.std(returns):.1f} (worst episode "
          f"{np.min(returns):.1f}, best {np.max(returns):.1f})")
    print(f"wrote {args.out}" + (f" (Minari dataset {dataset_id})" if minari else ""))


def command_control_run(args) -> None:
    from valuewalk.experiments.control import job_summary, run_job

    config = _job_config(args)
    metrics = run_job(config, report=functools.partial(print, flush=True))
    print("\n".join(job_summary(metrics, config.out_dir)))


def command_control_sweep(args) -> None:
    from valuewalk.core.errors import InputError
    from valuewalk.experiments.control import sweep

    try:
        counts = [int(n) for n in args.trajectories.split(",")]
    except ValueError:
        raise InputError(f"--trajectories must be comma-separated integers, got "
                         f"{args.trajectories!r}") from None
    methods = args.methods.split(",")
    for method in methods:
        if method not in CONTROL_METHODS:
            raise InputError(f"unknown method {method!r} in --methods")
    base = _job_config(args, method=methods[0], trajectories=counts[0], split=0,
                       out_dir=args.out)
    sweep(base, methods, counts, args.splits, args.ray_address, args.workers)
    print(f"wrote {os.path.join(args.out, 'results.csv')}")


def command_navigation(args) -> None:
    from valuewalk.experiments.navigation import NavigationConfig, run_navigation

    chains = config_from_args(ChainConfig, args, seed=option_value(NavigationConfig, args, "seed"),
                              progress=option_value(NavigationConfig, args, "progress"))
    config = config_from_args(NavigationConfig, args, chains=chains,
                              model=config_from_args(ModelChoice, args),
                              sampler_settings=sampler_settings_from_args(
                                  args, option_value(NavigationConfig, args, "sampler")))
    report = run_navigation(config, report=functools.partial(print, flush=True))
    status = "converged" if report["converged"] else (
        f"NOT CONVERGED (max R-hat {report['max_rhat_reward']:.3f}, min ESS "
        f"{report['min_ess_reward']:.0f})")
    print(f"posterior: {report['draws_per_chain']} draws per chain, {status}")
    level = f"{config.cvar_alpha:g}"
    print(f"{'policy':<16} {'return':>10} {'hazard rate':>12}   under the posterior (grid): "
          f"{'E[return]':>10} {f'CVaR {level}':>10}")
    for name, row in report["apprentices"].items():
        line = f"{name:<16} {row['mean_return']:>10.1f} {row['hazard_rate']:>12.2f}"
        if "posterior_expected_return" in row:
            line += (f"   {'':28}{row['posterior_expected_return']:>10.1f} "
                     f"{row[f'posterior_cvar_{level}']:>10.1f}")
        print(line)
    gp = report["reward_gp"]
    print(f"reward GP: coverage of the 50% / 90% intervals at held-out points "
          f"{gp['coverage_50']:.2f} / {gp['coverage_90']:.2f}"
          + (f"; far prior pessimistic (reward {gp['far_reward']:.2f} away from the "
             "demonstrations): it pulls held-out points towards that reward, so its coverage "
             "there is below the mean prior's (experiments/navigation/README.md)"
             if gp.get("far_prior") == "pessimistic" else ""))
    print(f"held-out log-likelihood {report['test_log_likelihood']:.4f} a pair "
          f"({report['test_log_likelihood_note']})")
    print(f"posterior fit {report['sampling_seconds']:.0f} s, in all "
          f"{report['wall_seconds']:.0f} s")
    written = [os.path.join(config.out_dir, name)
               for name in ("report.json", "posterior.nc", "navigation.png")]
    print(f"wrote {', '.join(written)}")


def command_reward_predict(args) -> None:
    import numpy as np

    from valuewalk.continuous.reward_gp import QUANTILES, reward_gp_from_posterior
    from valuewalk.core.errors import InputError
    from valuewalk.core.npz import read_npz, require_keys, write_npz
    from valuewalk.core.results import load_posterior

    if not args.out.endswith(".npz"):
        raise InputError(f"--out must name a .npz file, got {args.out}")
    inputs = read_npz(args.inputs, "inputs")
    require_keys(inputs, ("states", "actions"), "inputs", args.inputs)
    posterior = load_posterior(args.posterior)
    _warn_unless_converged(posterior, args.posterior)
    gp = reward_gp_from_posterior(posterior, args.warp, seed=args.seed,
                                  far_prior=args.far_prior, far_margin=args.far_margin)
    prediction = gp.predict_reward(inputs["states"], inputs["actions"], seed=args.seed)
    write_npz(args.out, mean=prediction.mean, sd=prediction.sd, draws=prediction.draws,
              quantiles=prediction.quantiles, quantile_levels=np.asarray(QUANTILES),
              states=inputs["states"], actions=inputs["actions"])
    print(f"predicted the reward posterior at {len(prediction.mean)} inputs "
          f"({'warped' if gp.warp.lam is not None else 'unwarped'} GP, length-scale "
          f"{gp.lengthscale:.3g}); wrote {args.out}")


def _warn_unless_converged(posterior, path) -> bool:
    """Warn (one line) when the posterior file records that its chains did not converge;
    returns whether they did (a file without the record counts as converged)."""
    import warnings

    from valuewalk.core.errors import ValueWalkWarning

    attrs = posterior.posterior.attrs
    if attrs.get("converged", 1):
        return True
    warnings.warn(f"{path} did NOT CONVERGE (max R-hat {attrs['max_rhat']:.3f}, min ESS "
                  f"{attrs['min_ess']:.0f}): what is drawn from it is not the posterior yet",
                  ValueWalkWarning, stacklevel=2)
    return False


def command_reward_slice(args) -> None:
    import numpy as np

    from valuewalk.continuous.plots import reward_slice_figure
    from valuewalk.continuous.reward_gp import (
        fit_reward_gp,
        held_out_calibration,
        stored_rewards,
    )
    from valuewalk.core.errors import InputError
    from valuewalk.core.results import load_posterior

    if not args.out.endswith(".png"):
        raise InputError(f"--out must name a .png file, got {args.out}")
    if args.resolution < 2:
        raise InputError(f"--resolution must be at least 2, got {args.resolution}")
    posterior = load_posterior(args.posterior)
    converged = _warn_unless_converged(posterior, args.posterior)
    stored = stored_rewards(posterior)
    try:
        dims = [int(d) for d in args.dims.split(",")]
        action = [float(a) for a in args.action.split(",")]
    except ValueError:
        raise InputError("--dims and --action must be comma-separated numbers") from None
    action_width = len(action) if stored.num_actions is None else stored.num_actions
    state_dim = stored.points.shape[1] - action_width
    if len(dims) != 2 or dims[0] == dims[1] or not all(0 <= d < state_dim for d in dims):
        raise InputError(f"--dims must name two different state dimensions in "
                         f"[0, {state_dim}), got {args.dims}")
    far_reward = _far_reward(args, stored.draws)
    gp = fit_reward_gp(stored.points, stored.draws, stored.lengthscale, args.warp,
                       stored.num_actions, seed=args.seed, far_reward=far_reward)
    states = stored.points[:, :state_dim]
    axes = [np.linspace(states[:, d].min(), states[:, d].max(), args.resolution) for d in dims]
    grid = np.tile(states.mean(axis=0), (args.resolution**2, 1))
    mesh_y, mesh_x = np.meshgrid(axes[1], axes[0], indexing="ij")
    grid[:, dims[0]], grid[:, dims[1]] = mesh_x.ravel(), mesh_y.ravel()
    if stored.num_actions is not None:
        if len(action) != 1 or action[0] != int(action[0]):
            raise InputError(f"--action must be one integer for Discrete actions, got "
                             f"{args.action}")
        actions = np.full(len(grid), int(action[0]))
    else:
        actions = np.tile(action, (len(grid), 1))
    prediction = gp.predict_reward(grid, actions, seed=args.seed)
    shape = (args.resolution, args.resolution)
    calibration = held_out_calibration(stored.points, stored.draws, stored.lengthscale,
                                       args.warp, seed=args.seed, far_reward=far_reward)
    title = (f"{args.posterior}: action {args.action}, other dimensions at the points' mean; "
             f"held-out coverage 50%: {calibration['coverage_50']:.2f}, 90%: "
             f"{calibration['coverage_90']:.2f}" + ("" if converged else "; NOT CONVERGED"))
    reward_slice_figure(axes[0], axes[1], prediction.mean.reshape(shape),
                        prediction.sd.reshape(shape), states[:, dims],
                        (f"state[{dims[0]}]", f"state[{dims[1]}]"), title, args.out)
    print(json.dumps({"held_out_calibration": calibration, "lengthscale": gp.lengthscale,
                      "warped": gp.warp.lam is not None}, indent=2))
    print(f"wrote {args.out}")

"""``valuewalk sample`` and ``valuewalk gridworld``: parse -> configs -> one library call."""

from __future__ import annotations

import os
import sys

from valuewalk.cli.options import add_options, config_from_args
from valuewalk.core.driver import ChainConfig
from valuewalk.core.kernels.configs import DHMCConfig
from valuewalk.core.kernels.nuts import NUTSConfig
from valuewalk.experiments.gridworld import GridworldConfig
from valuewalk.tabular.inference.avril import AvrilConfig
from valuewalk.tabular.inference.policywalk import PolicyWalkConfig
from valuewalk.tabular.inference.valuewalk import ValueWalkConfig
from valuewalk.tabular.mdp.dynamics import DynamicsConfig
from valuewalk.tabular.methods import AUTO, METHODS, MethodConfigs, choose_method
from valuewalk.tabular.model import ModelConfig

__all__ = [
    "add_commands", "method_configs", "report", "run_line", "command_sample", "command_gridworld",
]


def add_commands(commands) -> None:
    sample = commands.add_parser(
        "sample", help="sample the reward posterior of an MDP given demonstrations",
        description="Sample the reward posterior p(R | D) of a finite MDP given expert "
                    "(state, action) pairs, and write it as an ArviZ netCDF file.")
    sample.add_argument("--mdp", required=True,
                        help="MDP .npz: transitions (S,A,S), gamma, optional terminal (S,); with "
                             "--transitions empirical|bayesian only gamma, num_states, "
                             "num_actions, optional terminal and transitions (as the support)")
    sample.add_argument("--demos", required=True,
                        help="demonstrations .npz: states (N,), actions (N,), optional episode "
                             "(N,) and next_states (N,) (needed by --transitions "
                             "empirical|bayesian for every pair; -1 where not recorded)")
    sample.add_argument("--out", required=True, help="posterior file to write (.nc)")
    sample.add_argument(
        "--method", choices=[AUTO, *METHODS], default=AUTO,
        help="auto (default): the exact sampler for the MDP's size and structure, said when "
             "it starts (valuewalk where its log determinant is dense or banded, else "
             "policywalk-hmc; measured converged up to 144 states, not yet above: "
             "benchmarks/RESULTS.md, 'scaling'; the paper's smooth variant, --policy soft "
             "--no-jacobian, converged at 10,000 states); "
        + "; ".join(f"{name}: {entry.help}" for name, entry in METHODS.items())
        + ". All but AVRIL target the exact posterior; the ValueWalk options apply to "
          "valuewalk only (with auto they choose it)")
    sample.add_argument("--checkpoint", default=None,
                        help="checkpoint file (.npz) written while sampling; rerun the same "
                             "command to resume after an interruption (default: OUT.ckpt.npz)")
    _add_method_options(sample)
    sample.set_defaults(handler=command_sample)

    grid = commands.add_parser(
        "gridworld", help="the paper's gridworld experiment (Figure 1)",
        description="Build the WxW gridworld and Boltzmann demonstrations (at --alpha, 1 by "
                    "default; the model assumes the same alpha), sample the exact posterior "
                    "and draw the figures into DIR.")
    add_options(grid, GridworldConfig, required=("size",))
    _add_method_options(grid)
    grid.set_defaults(handler=command_gridworld)


def _add_method_options(parser) -> None:
    add_options(parser, ModelConfig, "model")
    add_options(parser, DynamicsConfig, "dynamics (known, or estimated from the demonstrations' "
                                        "next states)")
    add_options(parser, ValueWalkConfig, "ValueWalk (--method valuewalk, valuewalk-dhmc)")
    add_options(parser, ChainConfig, "chains (every method; AVRIL writes --chains x --samples "
                                     "draws; PolicyWalk counts its own steps)")
    add_options(parser, NUTSConfig, "NUTS (valuewalk, policywalk-hmc)")
    add_options(parser, DHMCConfig, "discontinuous HMC (--method valuewalk-dhmc)")
    add_options(parser, PolicyWalkConfig, "PolicyWalk (--method policywalk)")
    add_options(parser, AvrilConfig, "AVRIL (--method avril|mb-avril)")


def method_configs(args, method: str) -> MethodConfigs:
    """The configs of every method from the parsed options; ValueWalk-only options are
    refused for the other methods."""
    from valuewalk.core.errors import InputError

    valuewalk = config_from_args(ValueWalkConfig, args)
    if not method.startswith("valuewalk") and valuewalk != ValueWalkConfig():
        raise InputError(f"{method} samples the exact posterior: --policy, --no-jacobian, "
                         "--preconditioner and --correction are ValueWalk options")
    return MethodConfigs(
        model=config_from_args(ModelConfig, args),
        chains=config_from_args(ChainConfig, args),
        valuewalk=valuewalk,
        nuts=config_from_args(NUTSConfig, args),
        dhmc=config_from_args(DHMCConfig, args),
        policywalk=config_from_args(PolicyWalkConfig, args),
        avril=config_from_args(AvrilConfig, args),
        dynamics=config_from_args(DynamicsConfig, args),
    )


def report(method: str, posterior, path) -> None:
    """Print the summary, one line of sampler figures and the warnings of a written posterior."""
    import pandas as pd

    from valuewalk.core.diagnostics import diagnose

    diagnosis = diagnose(posterior)
    print(f"method {method}")
    with pd.option_context("display.max_rows", 60, "display.max_columns", 20,
                           "display.width", 200):
        print(diagnosis.summary)
    print(run_line(posterior))
    for note in diagnosis.warnings:
        print(f"valuewalk: warning: {note}", file=sys.stderr)
    print(f"wrote {path}")


def run_line(posterior) -> str:
    """One line of timing and sampler statistics: the time and dynamics of every run, then the
    figures of the method the file names (its :class:`~valuewalk.tabular.methods.Method`'s
    ``run_line``)."""
    attrs = posterior.posterior.attrs
    line = f"sampling time {attrs['sampling_time']:.1f} s"
    if attrs.get("chain_devices", 1) > 1:
        line += f" (chains split over {attrs['chain_devices']} CPU devices)"
    stats = posterior.get("sample_stats")
    if "transitions" in attrs:
        line += (f"; {attrs['transitions']} dynamics from {attrs['observed_transitions']} "
                 f"observed transitions")
    entry = METHODS.get(attrs["method"])
    if entry is not None and entry.run_line is not None:  # the method's own figures
        line += "; " + entry.run_line(attrs, stats)
    return line


def command_sample(args) -> None:
    from valuewalk.core.errors import InputError
    from valuewalk.data.demonstrations import load_demonstrations
    from valuewalk.tabular.mdp.io import load_mdp, load_mdp_structure
    from valuewalk.tabular.methods import sample_to_file

    # validates options before reading files (auto: the ValueWalk options choose ValueWalk)
    configs = method_configs(args, "valuewalk" if args.method == AUTO else args.method)
    mdp = (load_mdp(args.mdp) if configs.dynamics.is_known
           else load_mdp_structure(args.mdp))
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
    print(model_line(configs.model, len(demos.states)), flush=True)
    method = args.method
    if method == AUTO:
        method, reason = choose_method(mdp, configs)
        print(f"method auto: {method} ({reason})", flush=True)
    posterior = sample_to_file(method, mdp, demos, args.out, configs,
                               checkpoint_path=args.checkpoint)
    report(method, posterior, args.out)


def model_line(model, num_pairs: int | None = None) -> str:
    """What the posterior assumes, the rationality above all (a rationality that differs from
    the expert's gives another posterior, silently): the run's first line."""
    pairs = "" if num_pairs is None else f"{num_pairs} demonstration pairs, "
    return (f"model: {pairs}{model.reward_type} rewards, rationality alpha = "
            f"{model.rationality:g} (--alpha), prior {model.prior}(mean {model.prior_mean:g}, "
            f"sd {model.prior_std:g})")


def command_gridworld(args) -> None:
    from valuewalk.experiments.gridworld import gridworld_experiment
    from valuewalk.tabular.mdp.gridworld import gridworld

    config = config_from_args(GridworldConfig, args)
    configs = method_configs(args, "valuewalk")
    # a gridworld's log determinant is dense or banded: auto's choice is always ValueWalk
    method, reason = choose_method(gridworld(config.size)[0], configs)

    def announce(line: str) -> None:
        print(line)
        print(model_line(configs.model), flush=True)
        print(f"method auto: {method} ({reason})", flush=True)

    result = gridworld_experiment(config, configs, report=report, announce=announce)
    table = result["ks_table"]
    if table is not None:
        import pandas as pd

        with pd.option_context("display.max_rows", 200, "display.width", 200):
            print("two-sample Kolmogorov-Smirnov tests per state, ValueWalk vs PolicyWalk draws "
                  "(each thinned to its ESS):")
            print(table.to_string(index=False, float_format=lambda x: f"{x:.3g}"))
        print(f"smallest p-value {table['p_value'].min():.3g} over {len(table)} states")
    for path in result["files"]:
        if path.endswith((".png", ".csv")):
            print(f"wrote {path}")

"""The paper's gridworld experiment (Figure 1): files, posteriors, figures and the KS table."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from dataclasses import dataclass

from valuewalk.core.errors import InputError
from valuewalk.core.options import option
from valuewalk.tabular.mdp import MDPStructure
from valuewalk.tabular.mdp.dynamics import TRANSITION_MODES, DynamicsConfig
from valuewalk.tabular.methods import MethodConfigs, sample_to_file

__all__ = ["COMPARED_METHODS", "GridworldConfig", "gridworld_experiment"]

COMPARED_METHODS = ("policywalk", "avril", "mb-avril")


@dataclass(frozen=True)
class GridworldConfig:
    """The gridworld run.

    Attributes
    ----------
    size : grid width = height.
    out_dir : output directory.
    num_pairs : demonstration pairs from a Boltzmann expert (the model's rationality).
    demo_seed : seed of the demonstrations.
    compare : also run PolicyWalk (uniform proposal), AVRIL and MB-AVRIL.
    """

    size: int = option(None, "grid width = height (3, 6, 12, ...)")
    out_dir: str = option("out", "output directory")
    num_pairs: int = option(50, "number of demonstration pairs")
    demo_seed: int = option(0, "seed of the demonstrations")
    compare: bool = option(
        False, "also run PolicyWalk, AVRIL and MB-AVRIL: Figure 1 complete (ValueWalk "
        "histograms with the AVRIL and MB-AVRIL densities) and a table of per-state "
        "Kolmogorov-Smirnov tests, ValueWalk vs PolicyWalk. PolicyWalk runs with --pw-proposal "
        "uniform here: grid draws lie on a lattice of step delta, which a KS test on thousands "
        "of draws detects even though the moments agree")

    def __post_init__(self) -> None:
        if self.size is None or self.size < 2:
            raise InputError(f"size must be at least 2, got {self.size}", "size")
        if self.num_pairs < 1:
            raise InputError(f"num_pairs must be at least 1, got {self.num_pairs}")


def gridworld_experiment(config: GridworldConfig, configs: MethodConfigs = MethodConfigs(),
                         report: Callable | None = None,
                         announce: Callable[[str], None] | None = None) -> dict:
    """Run the experiment into ``config.out_dir``.

    ``announce(line)`` is called once the demonstrations are drawn, with their count (the
    unfinished last episode is dropped, so it can be below ``config.num_pairs``) and the
    rationality; ``report(method, posterior, path)`` after each posterior is written. Returns
    ``{"posteriors": method -> InferenceData, "files": [paths written], "ks_table": DataFrame
    or None}``.

    With ``configs.dynamics.transitions`` empirical or bayesian, ValueWalk runs three times:
    with the known dynamics, and with the dynamics estimated from the demonstrations' triples
    alone in both unknown modes (posteriors ``empirical`` and ``bayesian``), and two figures
    compare them: the per-state reward histograms of the three on the same axes, and the
    bayesian posterior of ``P(.|s,a)`` for the most demonstrated pairs.
    """
    from valuewalk.data.demonstrations import save_demonstrations
    from valuewalk.tabular import plots
    from valuewalk.tabular.mdp.gridworld import boltzmann_demonstrations, gridworld
    from valuewalk.tabular.mdp.io import save_mdp

    if configs.model.reward_type == "state-action-state":
        raise InputError("the gridworld figures are drawn per state; sample state-action-state "
                         "rewards with valuewalk sample")
    os.makedirs(config.out_dir, exist_ok=True)
    mdp, true_reward = gridworld(config.size)
    demos = boltzmann_demonstrations(mdp, true_reward, config.num_pairs,
                                     configs.model.rationality, seed=config.demo_seed)
    if announce is not None:
        kept = len(demos)
        asked = "" if kept == config.num_pairs else (
            f" ({config.num_pairs} asked for; the unfinished last episode is dropped)")
        announce(f"gridworld {config.size}x{config.size}: {kept} demonstration pairs{asked} "
                 f"from a Boltzmann expert at alpha = {configs.model.rationality:g}, the "
                 "model's rationality")
    prefix = os.path.join(config.out_dir, f"gridworld{config.size}")
    files = [f"{prefix}_mdp.npz", f"{prefix}_demos.npz"]
    save_mdp(files[0], mdp, true_reward)
    save_demonstrations(files[1], demos)

    def run(method: str, method_configs: MethodConfigs):
        path = f"{prefix}_posterior.nc" if method == "valuewalk" else \
            f"{prefix}_{method}_posterior.nc"
        posterior = sample_to_file(method, mdp, demos, path, method_configs)
        files.append(path)
        if report is not None:
            report(method, posterior, path)
        return posterior

    known = dataclasses.replace(configs, dynamics=DynamicsConfig())
    posteriors = {"valuewalk": run("valuewalk", known)}
    files += plots.gridworld_figures(posteriors["valuewalk"], true_reward, config.size, demos,
                                     prefix)
    if not configs.dynamics.is_known:
        files += _unknown_dynamics(mdp, demos, configs, prefix, posteriors, true_reward,
                                   config.size, report)
    table = None
    if config.compare:
        from valuewalk.core.diagnostics import ks_table

        continuous = dataclasses.replace(
            configs, policywalk=dataclasses.replace(configs.policywalk, proposal="uniform"))
        for method in COMPARED_METHODS:
            posteriors[method] = run(method, continuous)
        table = ks_table(posteriors["valuewalk"], posteriors["policywalk"])
        table_path = f"{prefix}_ks_valuewalk_vs_policywalk.csv"
        table.to_csv(table_path, index=False)
        others = {method: posteriors[method] for method in COMPARED_METHODS}
        files += [table_path, plots.comparison_figure(
            posteriors["valuewalk"], others, config.size, f"{prefix}_compare.png", true_reward)]
    return {"posteriors": posteriors, "files": files, "ks_table": table, "demos": demos}


def _unknown_dynamics(mdp, demos, configs: MethodConfigs, prefix: str, posteriors: dict,
                      true_reward, size: int, report) -> list[str]:
    from valuewalk.tabular import plots

    structure = MDPStructure.from_mdp(mdp)  # the transitions' non-zeros serve --support mdp
    files = []
    for mode in TRANSITION_MODES[1:]:
        mode_configs = dataclasses.replace(
            configs, dynamics=dataclasses.replace(configs.dynamics, transitions=mode))
        path = f"{prefix}_{mode}_posterior.nc"
        posteriors[mode] = sample_to_file("valuewalk", structure, demos, path, mode_configs)
        files.append(path)
        if report is not None:
            report(f"valuewalk, {mode} dynamics", posteriors[mode], path)
    by_mode = {"known": posteriors["valuewalk"], "empirical": posteriors["empirical"],
               "bayesian": posteriors["bayesian"]}
    files.append(plots.dynamics_histograms(by_mode, size, f"{prefix}_dynamics_histograms.png",
                                           true_reward))
    files.append(plots.transition_posterior_figure(posteriors["bayesian"], mdp.transitions,
                                                   f"{prefix}_transition_posterior.png"))
    return files

"""Every grid apprentice of the navigation task under the two far priors (issue 58, item 4).

For each seed: ``valuewalk navigation --seed S`` (its defaults: 5 expert trajectories,
``last-layer``, 4 chains to R-hat <= 1.01 and ESS >= 400) writes a posterior into the work
directory, once; then, from that posterior file's reward draws (200, evenly thinned), the
reward GP with each far prior (``mean``: the draws' pooled mean, the prior before issue 58;
``pessimistic``: below every demonstrated reward by ``--far-margin`` pooled sds), and on its
grid every apprentice: the posterior-mean reward, the 10% quantile, BROIL at lambda 0, 0.5
and 1 (CVaR 0.95, its start with 5% spread over every cell), and the planner with the true
reward; 100 episodes each, as ``valuewalk navigation`` scores them; and the reward GP's
coverage at held-out points (calibrated: 0.5 and 0.9). The expert's return and
each posterior's convergence head the table. Issue 58's goal: an apprentice within 10% of the
expert's return (>= -5.3 on seed 0) with hazard rate 0.

    python benchmarks/navigation_apprentices.py --seeds 0,1,2

``--far-margins 1,2,3,5`` scores the pessimistic prior at each margin (the rule's one
setting; ``mean`` has none), one block of rows each; ``--broil-method columns`` solves BROIL by
column generation instead of the whole programme (the same objective; where the optimum is not
unique, another of the optimal policies). Each (seed, prior, margin, method) is kept in the work
directory and not computed again.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from speed import machine  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
RISK_WEIGHTS = (0.0, 0.5, 1.0)
LABELS = {"rl_mean_reward": "posterior-mean reward", "rl_risk_averse": "10% quantile",
          "rl_broil_lambda0": "BROIL lambda 0", "rl_broil": "BROIL lambda 0.5",
          "rl_broil_lambda1": "BROIL lambda 1", "rl_true_reward": "true reward (reference)"}


def posterior_of(work: str, seed: int) -> str:
    """The seed's navigation posterior (sampled once, by the CLI with its defaults)."""
    out = os.path.join(work, f"seed{seed}")
    path = os.path.join(out, "posterior.nc")
    if not os.path.exists(path):
        subprocess.run([sys.executable, "-m", "valuewalk", "navigation", "--seed", str(seed),
                        "--out", out, "--no-progress"], check=True)
    return path


def apprentices_of(path: str, seed: int, far_prior: str, far_margin: float,
                   broil_method: str = "programme") -> dict:
    """name -> summary of every grid apprentice on the posterior at ``path``."""
    import arviz as az

    from valuewalk.continuous.navigation import ENV_ID
    from valuewalk.continuous.reward_gp import (
        far_reward_of,
        fit_reward_gp,
        held_out_calibration,
        stored_rewards,
    )
    from valuewalk.experiments.navigation import (
        NavigationConfig,
        plan_grid_apprentices,
        score_grid_apprentices,
    )

    config = NavigationConfig(out_dir="unused", seed=seed, far_prior=far_prior,
                              far_margin=far_margin, progress=False, broil_method=broil_method)
    stored = stored_rewards(az.from_netcdf(path))
    far_reward = far_reward_of(stored.draws, far_prior, far_margin)
    gp = fit_reward_gp(stored.points, stored.draws, stored.lengthscale, config.warp,
                       seed=seed, far_reward=far_reward)
    model = config.continuous_model()
    plan = plan_grid_apprentices(gp, config, model.discount, RISK_WEIGHTS)
    summaries, _ = score_grid_apprentices(plan, ENV_ID, config)
    calibration = held_out_calibration(stored.points, stored.draws, stored.lengthscale,
                                       config.warp, seed=seed, far_reward=far_reward)
    return {"far_reward": far_reward, "apprentices": summaries, "calibration": calibration}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--far-margins", default="3",
                        help="the pessimistic prior's margins (pooled sds), comma-separated")
    parser.add_argument("--broil-method", default="programme", choices=("programme", "columns"))
    parser.add_argument("--work", default=os.path.join(HERE, "_runs", "navigation_apprentices"))
    parser.add_argument("--out", default=os.path.join(HERE, "RESULTS.md"))
    args = parser.parse_args(argv)
    import arviz as az

    from valuewalk.continuous.navigation import ENV_ID
    from valuewalk.experiments.navigation import NavigationConfig, expert_summary

    seeds = [int(seed) for seed in args.seeds.split(",")]
    margins = [float(margin) for margin in args.far_margins.split(",")]
    # (far prior, margin) blocks: the mean prior has no margin (its rows at the first one)
    blocks = [("mean", margins[0])] + [("pessimistic", margin) for margin in margins]
    method = "" if args.broil_method == "programme" else f"_{args.broil_method}"
    os.makedirs(args.work, exist_ok=True)
    results, heads = {}, []
    for seed in seeds:
        path = posterior_of(args.work, seed)
        attrs = az.from_netcdf(path).posterior.attrs
        expert = expert_summary(ENV_ID, NavigationConfig(out_dir="unused", seed=seed))
        heads.append(f"seed {seed}: posterior "
                     + ("converged" if attrs.get("converged") else "**NOT CONVERGED**")
                     + f" (max R-hat {float(attrs['max_rhat']):.3f}, min ESS "
                       f"{float(attrs['min_ess']):.0f}); expert {expert['mean_return']:.1f}")
        for far_prior, margin in blocks:
            cache = os.path.join(args.work, f"seed{seed}", f"apprentices_{far_prior}"
                                 f"_margin{margin:g}{method}.json")
            if not os.path.exists(cache):
                from valuewalk.core.atomic import write_json

                write_json(cache, apprentices_of(path, seed, far_prior, margin,
                                                 args.broil_method))
            with open(cache) as handle:
                results[seed, far_prior, margin] = json.load(handle)
            print(seed, far_prior, margin, json.dumps(results[seed, far_prior, margin]),
                  flush=True)
    lines = [f"Machine: {machine()}. `python benchmarks/navigation_apprentices.py --seeds "
             f"{args.seeds} --far-margins {args.far_margins}"
             + ("" if args.broil_method == "programme" else
                f" --broil-method {args.broil_method}")
             + "`; see its docstring. BROIL solved by "
             + ("the whole programme" if args.broil_method == "programme" else
                "column generation") + ". " + "; ".join(heads) + ".", "",
             "Mean return (hazard rate) over 100 episodes a seed; the last column is the "
             "mean over the seeds.", "",
             "| far prior | apprentice | " + " | ".join(f"seed {s}" for s in seeds)
             + " | mean |", "|---|---|" + "---|" * (len(seeds) + 1)]
    for far_prior, margin in blocks:
        far = ("the draws' pooled mean" if far_prior == "mean" else f"margin {margin:g}, far "
               "reward " + ", ".join(f"{results[s, far_prior, margin]['far_reward']:.2f}"
                                     for s in seeds))
        for name, label in LABELS.items():
            rows = [results[s, far_prior, margin]["apprentices"][name] for s in seeds]
            cells = [f"{row['mean_return']:.1f} ({row['hazard_rate']:.2f})" for row in rows]
            mean = np.mean([row["mean_return"] for row in rows])
            hazard = np.mean([row["hazard_rate"] for row in rows])
            lines.append(f"| {far_prior} ({far}) | {label} | "
                         + " | ".join(cells) + f" | {mean:.1f} ({hazard:.2f}) |")
        coverage = [results[s, far_prior, margin]["calibration"] for s in seeds]
        lines.append(f"| {far_prior}" + ("" if far_prior == "mean" else f", margin {margin:g}")
                     + " | reward GP coverage of the 50% / 90% intervals at "
                     "held-out points | " + " | ".join(
                         f"{c['coverage_50']:.2f} / {c['coverage_90']:.2f}" for c in coverage)
                     + f" | {np.mean([c['coverage_50'] for c in coverage]):.2f} / "
                     f"{np.mean([c['coverage_90'] for c in coverage]):.2f} |")
    table = "\n".join(lines) + "\n"
    print(table)
    if args.out:
        from valuewalk.core.sections import write_section

        write_section(args.out, "navigation apprentices" + method.replace("_", " "), table)
    return 0


if __name__ == "__main__":
    sys.exit(main())

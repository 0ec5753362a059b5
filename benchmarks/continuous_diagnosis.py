"""Why the default Q-model trails the network on LunarLander (issue 54, item 1): one factor at a
time against the default, on every split.

Each row is one ``control run`` job (``valuewalk.experiments.control.run_job``) with the default of
``control run`` on the environment as it was when the diagnosis began (its preset: on
LunarLander ``features``, 256 random Fourier features an action, N(0, 1) weights, alpha 3;
``BASE_OPTIONS`` pins the weights' sd 1, since the preset takes sd 3 on the strength of this
table) and one factor changed:

* ``prior-sd-S``: the sd of the weight prior (``--weight-prior-std S``);
* ``features-F``: F random Fourier features an action (``--num-features F``);
* ``feature-scale-rule``: the features' output scale chosen by the held-out rule among 1, 3
  and 10 (``ModelChoice(feature_scale=None)``);
* ``evidence-rule``: the length-scale chosen by the Laplace evidence at the MAP instead of
  the held-out rule (``--feature-rule evidence``); ``evidence-rule-scale`` the scale too;
* ``alpha-A``: the rationality the model assumes (``--alpha A``; the expert's was 100);
* ``linearised``: the paper's (24, 24) network linearised at its MAP (``--q-model linearised``);
  ``linearised-sd-S`` the same with the weight prior's sd S; ``linearised-features``: the
  linearised network plus the features term (``--q-model linearised-features``);
  ``last-layer`` and ``mlp``: those Q-models (``--q-model``), the network the preset's (on an
  environment without one, a 16-unit layer);
* reference rows: ``bc``, behavioural cloning on the same split (``--method bc``, Discrete
  actions only); ``random``, uniformly random actions (Box actions: over the box; its held-out
  log-likelihood is the uniform density's, ``-log vol(box)``) over the same 300 evaluation
  episodes; ``expert``, the demonstrator's return on the 100 held-out trajectories.

``--env Pendulum-v1`` runs the table on the Box-action environment without a model preset
(issue 54 item 5; its expert is ``valuewalk.continuous.experts.pendulum_controller``): there the
default row is what ``control run`` took for an environment it has no preset for when the
table began (``features`` on state ⊕ action, the weights' sd 1, alpha 3; ``BASE_OPTIONS_OF``
pins it, since the default for Box actions is ``last-layer`` on the strength of this table).

The data are the grid's (``demos generate --trajectories 1000 --seed 0``, the last 100 held
out, the rest dealt into 5 splits); the chains are ``control run``'s (4 chains of NUTS, warmup
300, at least 200 draws, then on to R-hat <= 1.01 and ESS >= 400 on the rewards at the
evaluation points) within ``--max-minutes``; the return is the posterior-median apprentice's
over 300 episodes; the held-out log-likelihood is per pair, on the 100 held-out trajectories.
The per-dimension length-scale and the successor set are not factors here: the features model
has one length-scale (its rule picks it), and LunarLander has no simulator successor set.

Rows are kept in ``benchmarks/continuous_diagnosis.json`` (by name) and skipped on the next
run, so the table is built in pieces; the section "ENV diagnosis" of RESULTS.md is rewritten
after every row. Beside the factors: the grid's 5-split rows of the paper's network and of BC
(``experiments/grid/ENV/results.csv``, read, not rerun) and of the default at the grid's time.

Usage: python benchmarks/continuous_diagnosis.py [--env LunarLander-v3]
       [--factors default,prior-sd-3] [--counts 3,15] [--splits 0,1,2,3,4] [--max-minutes 20]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pandas as pd
from continuous_models import GRID, demonstrations
from records import load_records, record_row
from speed import machine

import valuewalk as vw
from valuewalk.continuous.presets import ModelChoice
from valuewalk.core.driver import ChainConfig
from valuewalk.core.sections import write_section

vw.enable_x64()

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
RECORDS = os.path.join(HERE, "continuous_diagnosis.json")
WARMUP, MIN_SAMPLES = 300, 200


BASE_OPTIONS = {"weight_prior_std": 1.0}  # the LunarLander preset's until issue 54 chose 3
# Pendulum's default row is the default for Box actions without a preset as the table began
# (features); the default is last-layer since, on the strength of this table
BASE_OPTIONS_OF = {"Pendulum-v1": {**BASE_OPTIONS, "q_model": "features"}}


def factor_options(factor: str, env_id: str = "LunarLander-v3") -> dict:
    """The ``ModelChoice`` fields of a factor's row: the environment's base options and what
    the factor's name changes."""
    return {**BASE_OPTIONS_OF.get(env_id, BASE_OPTIONS), **_factor_changes(factor)}


def _factor_changes(factor: str) -> dict:
    if factor == "default":
        return {}
    if factor.startswith("prior-sd-"):
        return {"weight_prior_std": float(factor.removeprefix("prior-sd-"))}
    if factor.startswith("features-"):
        return {"num_features": int(factor.removeprefix("features-"))}
    if factor == "feature-scale-rule":
        return {"feature_scale": None}
    if factor == "evidence-rule":
        return {"feature_rule": "evidence"}
    if factor == "evidence-rule-scale":
        return {"feature_rule": "evidence", "feature_scale": None}
    if factor.startswith("alpha-"):
        return {"rationality": float(factor.removeprefix("alpha-"))}
    if factor in ("linearised", "linearised-features", "last-layer", "mlp"):
        return {"q_model": factor}
    if factor.startswith("linearised-sd-"):
        return {"q_model": "linearised",
                "weight_prior_std": float(factor.removeprefix("linearised-sd-"))}
    raise SystemExit(f"unknown factor {factor!r}")


ENVIRONMENTS = (*GRID, "Pendulum-v1")  # Pendulum: no model preset, Box actions
REFERENCE_ROWS = ("bc", "random", "expert")  # not ValueWalk: no convergence to report


def run_row(env_id: str, factor: str, count: int, split: int, work: str,
            max_minutes: float) -> dict:
    from valuewalk.experiments.control import JobConfig, run_job

    chains = ChainConfig(num_chains=4, num_warmup=WARMUP, num_samples=MIN_SAMPLES, seed=0,
                         progress=False, target_ess=400.0, max_rhat=1.01,
                         max_minutes=max_minutes)
    out = os.path.join(work, f"{env_id}_{factor}_n{count}_split{split}")
    start = time.perf_counter()
    if factor in ("random", "expert"):
        return reference_row(env_id, factor, count, split, work)
    bc = factor == "bc"
    model = ModelChoice(**({} if bc else factor_options(factor, env_id)))
    metrics = run_job(JobConfig(env_id=env_id, method="bc" if bc else "valuewalk",
                                demos_path=demonstrations(env_id, work), trajectories=count,
                                split=split, out_dir=out, episodes=300, seed=0, chains=chains,
                                progress=False, model=model))
    return {"name": f"{env_id}:{factor}:{count}:{split}", "env_id": env_id, "factor": factor,
            "trajectories": count, "split": split, "converged": metrics.get("converged"),
            "max_rhat": metrics.get("max_rhat_reward"),
            "min_ess": metrics.get("min_ess_reward"),
            "convergence_points": metrics.get("convergence_points"),
            "fit_s": metrics["fit_time_s"], "wall_s": time.perf_counter() - start,
            "leapfrog_per_draw": metrics.get("leapfrog_per_draw"),
            "test_log_likelihood": metrics["test_log_likelihood"],
            "mean_return": metrics["mean_return"], "std_return": metrics["std_return"],
            "q_model": metrics.get("q_model", "bc"),
            "weight_prior_std": metrics.get("weight_prior_std"),
            "rationality": metrics.get("rationality"), "machine": machine()}


def reference_row(env_id: str, factor: str, count: int, split: int, work: str) -> dict:
    """The ``random`` or ``expert`` row (see the module docstring)."""
    from valuewalk.continuous.apprentice import rollouts
    from valuewalk.continuous.environments import make_env
    from valuewalk.data.transitions import NUM_TEST_TRAJECTORIES, load_transitions

    start = time.perf_counter()
    if factor == "expert":
        returns = load_transitions(demonstrations(env_id, work), env_id).returns[
            -NUM_TEST_TRAJECTORIES:]
        held_out = float("nan")
    else:
        env = make_env(env_id)
        space = env.action_space
        env.close()
        rng = np.random.default_rng(0)
        if hasattr(space, "n"):
            def act(observations):
                return rng.integers(space.n, size=len(observations))
            held_out = -float(np.log(space.n))
        else:
            def act(observations):
                return rng.uniform(space.low, space.high, (len(observations), *space.shape))
            held_out = -float(np.sum(np.log(space.high - space.low)))
        returns = rollouts(env_id, act, 300, seed=0, progress=False).returns
    return {"name": f"{env_id}:{factor}:{count}:{split}", "env_id": env_id, "factor": factor,
            "trajectories": count, "split": split, "converged": None, "max_rhat": None,
            "min_ess": None, "convergence_points": None, "fit_s": 0.0,
            "wall_s": time.perf_counter() - start, "leapfrog_per_draw": None,
            "test_log_likelihood": held_out, "mean_return": float(np.mean(returns)),
            "std_return": float(np.std(returns)), "q_model": factor, "weight_prior_std": None,
            "rationality": None, "machine": machine()}


def grid_means(env_id: str) -> list[dict]:
    """The grid's per-count means over splits of the network, BC and the default then."""
    if env_id not in GRID:
        return []
    folder = os.path.join(ROOT, "experiments", "grid", GRID[env_id])
    rows = []
    for label, path, method in (
            ("paper's network (mlp; grid rule R-hat <= 1.05, ESS >= 100)", "results.csv",
             "valuewalk"),
            ("BC", "results.csv", "bc"),
            ("default at the grid's time (200 stored points)", "default/results.csv",
             "valuewalk")):
        file = os.path.join(folder, path)
        if not os.path.exists(file):
            continue
        table = pd.read_csv(file)
        for count, group in table[table.method == method].groupby("trajectories"):
            converged = group["converged"].astype(bool).sum() if "converged" in group else None
            rows.append({"label": label, "trajectories": int(count), "splits": len(group),
                         "converged": None if method == "bc" else int(converged),
                         "held_out": group.test_log_likelihood.to_numpy(),
                         "returns": group.mean_return.to_numpy()})
    return rows


def mean_se(values) -> str:
    values = np.asarray(values, float)
    if np.all(np.isnan(values)):
        return ""
    if values.size == 1:
        return f"{values[0]:.3f}" if abs(values[0]) < 10 else f"{values[0]:.1f}"
    se = values.std(ddof=1) / np.sqrt(values.size)
    if np.nanmax(np.abs(values)) < 10:
        return f"{values.mean():.3f} ± {se:.3f}"
    return f"{values.mean():.1f} ± {se:.1f}"


def table_text(records: dict, env_id: str) -> str:
    rows = [r for r in records.values() if r["env_id"] == env_id]
    lines = ["| n | factor | splits | converged | held-out log-lik (mean ± SE) | Δ held-out vs "
             "default, same splits | return (mean ± SE) | Δ return vs default | fit s (mean) | "
             "leapfrog a draw |", "|" + "---|" * 10]
    by_key = {(r["factor"], r["trajectories"], r["split"]): r for r in rows}
    factors = sorted({r["factor"] for r in rows}, key=lambda f: (f != "default", f))
    for count in sorted({r["trajectories"] for r in rows}):
        for factor in factors:
            done = sorted(split for (f, n, split) in by_key if f == factor and n == count)
            if not done:
                continue
            group = [by_key[(factor, count, split)] for split in done]
            paired = [split for split in done if ("default", count, split) in by_key]
            delta_held = [by_key[(factor, count, s)]["test_log_likelihood"]
                          - by_key[("default", count, s)]["test_log_likelihood"] for s in paired]
            delta_return = [by_key[(factor, count, s)]["mean_return"]
                            - by_key[("default", count, s)]["mean_return"] for s in paired]
            compared = factor not in ("default", *REFERENCE_ROWS) and paired
            fit = ("" if factor in REFERENCE_ROWS
                   else f"{np.mean([r['fit_s'] for r in group]):,.0f}")
            converged = sum(bool(r["converged"]) for r in group)
            status = ("" if factor in REFERENCE_ROWS else f"{converged}/{len(group)}" + (
                "" if converged == len(group) else " (**NOT CONVERGED** ones included)"))
            steps = [r["leapfrog_per_draw"] for r in group if r["leapfrog_per_draw"] is not None]
            lines.append(
                f"| {count} | {factor} | {','.join(map(str, done))} | {status} | "
                f"{mean_se([r['test_log_likelihood'] for r in group])} | "
                f"{mean_se(delta_held) if compared else ''} | "
                f"{mean_se([r['mean_return'] for r in group])} | "
                f"{mean_se(delta_return) if compared else ''} | "
                f"{fit} | "
                f"{f'{np.mean(steps):.1f}' if steps else ''} |")
    counts = sorted({r["trajectories"] for r in rows})
    reference = [r for r in grid_means(env_id) if r["trajectories"] in counts]
    if reference:
        lines += ["", "The grid's rows at these counts (all 5 splits; read from "
                  "`experiments/grid`, not rerun):", "",
                  "| n | row | splits | converged | held-out log-lik (mean ± SE) | "
                  "return (mean ± SE) |",
                  "|---|---|---|---|---|---|"]
    for r in sorted(reference, key=lambda r: (r["trajectories"], r["label"])):
        converged = "" if r["converged"] is None else f"{r['converged']}/{r['splits']}"
        lines.append(f"| {r['trajectories']} | {r['label']} | {r['splits']} | {converged} | "
                     f"{mean_se(r['held_out'])} | {mean_se(r['returns'])} |")
    machines = sorted({r["machine"] for r in rows})
    points = sorted({r["convergence_points"] for r in rows if r["convergence_points"]})
    default = ("`control run`'s default as the diagnosis began (\"default\": weight prior sd 1; "
               "the preset takes sd 3 since)" if env_id in GRID else
               "`control run`'s default for an environment without a preset as the table "
               "began (\"default\": `features` on state ⊕ action, weight prior sd 1, alpha 3; "
               "the default for Box actions is `last-layer` since, by this table)")
    return "\n".join([
        f"Issue 54 (`python benchmarks/continuous_diagnosis.py --env {env_id}`): {default} "
        "with one factor changed, per training split (`bc`, `random`, `expert`: reference rows, "
        "see the script's docstring); 4 chains of "
        f"NUTS, warmup {WARMUP}, at least {MIN_SAMPLES} draws, then on to R-hat <= 1.01 and "
        "ESS >= 400 within the row's budget (convergence checked on: "
        f"{'; '.join(points)}); return of the posterior-median apprentice over 300 episodes; "
        "held-out log-likelihood per pair on the 100 test trajectories. Δ columns: the "
        "factor's row minus the default's on the same splits (mean ± SE of the paired "
        "differences). `fit s` includes compilation, the length-scale rule's and the MAP fits "
        "and the Laplace factor, beside other work on the machine.", "", *lines, "",
        f"Machine: {'; '.join(machines) or 'none recorded'}."])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="LunarLander-v3", choices=ENVIRONMENTS)
    parser.add_argument("--factors", default="default,prior-sd-3")
    parser.add_argument("--counts", default="3,15")
    parser.add_argument("--splits", default="0,1,2,3,4")
    parser.add_argument("--max-minutes", type=float, default=20.0)
    parser.add_argument("--work", default=os.path.join(ROOT, "out", "continuous_models"))
    parser.add_argument("--rerun", action="store_true", help="rerun rows already recorded")
    parser.add_argument("--out", default=os.path.join(HERE, "RESULTS.md"))
    args = parser.parse_args(argv)
    os.makedirs(args.work, exist_ok=True)
    section = f"{args.env.split('-')[0].lower()} diagnosis"
    records = load_records(RECORDS, "name")
    for count in [int(c) for c in args.counts.split(",")]:
        for split in [int(s) for s in args.splits.split(",")]:
            for factor in args.factors.split(","):
                name = f"{args.env}:{factor}:{count}:{split}"
                if name in records and not args.rerun:
                    continue
                print(f"running {name}", flush=True)
                row = run_row(args.env, factor, count, split, args.work, args.max_minutes)
                print({k: v for k, v in row.items() if k != "machine"}, flush=True)
                records = record_row(RECORDS, "name", row)
                write_section(args.out, section, table_text(records, args.env))
    text = table_text(records, args.env)
    print(text)
    write_section(args.out, section, text)


if __name__ == "__main__":
    main()

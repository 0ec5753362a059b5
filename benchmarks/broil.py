"""The BROIL apprentice against the mean-reward apprentice on gridworlds, over seeds.

For each seed: Boltzmann demonstrations on the SIZE x SIZE gridworld (a new set of pairs per
seed), ValueWalk's exact posterior, and from its reward draws the apprentices of
``valuewalk apprentice``: the posterior-mean reward's optimal policy (BROIL at lambda = 1), the
greedy policy of each state's 10% reward quantile, and BROIL at lambda = 0.5 and 0 (CVaR level
0.95). Each one's true return from the start state and its mean and CVaR under the posterior;
the section "broil" of RESULTS.md gives the mean +- SE over the seeds, and how many of the
seeds' posteriors converged (R-hat <= 1.01 and ESS >= 400). Rows in ``benchmarks/broil.json``
(resumable: seeds already there are not run again).

    python benchmarks/broil.py --size 3 --pairs 10 --seeds 10
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
from records import load_records, record_row

import valuewalk as vw
from valuewalk.core.sections import write_section
from valuewalk.tabular.decisions.robust import broil_policy, evaluate, returns_of
from valuewalk.tabular.mdp import optimal_q_values

HERE = os.path.dirname(os.path.abspath(__file__))
CVAR_ALPHA = 0.95
QUANTILE = 0.1
APPRENTICES = ("mean reward", "quantile 0.1", "BROIL lambda 0.5", "BROIL lambda 0")


def machine() -> str:
    import platform

    return f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}"


def run_seed(size: int, pairs: int, seed: int, chains: vw.ChainConfig) -> dict:
    mdp, reward = vw.tabular.gridworld(size)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, num_pairs=pairs, rationality=1.0,
                                                seed=seed)
    configs = vw.tabular.MethodConfigs(model=vw.tabular.ModelConfig(rationality=1.0),
                                       chains=dataclasses.replace(chains, seed=seed))
    posterior = vw.tabular.sample(mdp, demos, configs, method="valuewalk")
    diagnosis = vw.diagnose(posterior)
    draws = posterior.posterior["reward"].values.reshape(-1, mdp.num_states)
    draws = draws[np.unique(np.linspace(0, len(draws) - 1, min(500, len(draws))).astype(int))]
    start = np.eye(mdp.num_states)[0]
    low = np.quantile(draws, QUANTILE, axis=0)
    policies = {
        "mean reward": broil_policy(mdp, draws, start, 1.0, CVAR_ALPHA).policy,
        "quantile 0.1": np.eye(mdp.num_actions)[optimal_q_values(mdp, low)[1]],
        "BROIL lambda 0.5": broil_policy(mdp, draws, start, 0.5, CVAR_ALPHA).policy,
        "BROIL lambda 0": broil_policy(mdp, draws, start, 0.0, CVAR_ALPHA).policy,
    }
    optimal = float(returns_of(mdp, np.eye(mdp.num_actions)[optimal_q_values(mdp, reward)[1]],
                               reward[None], start)[0])
    row = {"name": f"{size}/{pairs}/{seed}", "size": size, "pairs": pairs, "seed": seed,
           "date": datetime.date.today().isoformat(), "optimal_return": optimal,
           "converged": bool(diagnosis.converged), "max_rhat": float(diagnosis.max_rhat),
           "min_ess": float(diagnosis.min_ess), "apprentices": {}}
    for name, policy in policies.items():
        scored = evaluate(mdp, policy, draws, start, CVAR_ALPHA)
        row["apprentices"][name] = {
            "true_return": float(returns_of(mdp, policy, reward[None], start)[0]),
            "posterior_mean": scored.expected_return, "posterior_cvar": scored.cvar}
    print(f"seed {seed}: " + ", ".join(f"{name} {value['true_return']:.2f}" for name, value
                                       in row["apprentices"].items())
          + f" (optimal {optimal:.2f})" + ("" if row["converged"] else " NOT CONVERGED"),
          flush=True)
    return row


def _mean_and_error(values) -> str:
    values = np.asarray(values, dtype=np.float64)
    if len(values) == 1:
        return f"{values[0]:.2f} (1 seed)"
    return f"{values.mean():.2f} +- {values.std(ddof=1) / np.sqrt(len(values)):.2f}"


def markdown(rows: list[dict], size: int, pairs: int) -> str:
    converged = sum(row["converged"] for row in rows)
    optimal = rows[0]["optimal_return"] if rows else float("nan")
    lines = [f"## BROIL against the mean-reward apprentice, {size}x{size} gridworld, {pairs} "
             "demonstrated pairs (`python benchmarks/broil.py`)", "",
             f"Machine: {machine()}. {len(rows)} seeds (demonstrations and chains), "
             f"{converged} of them with a converged posterior (ValueWalk's exact target, "
             "4 chains; R-hat <= 1.01 and ESS >= 400); rows in `benchmarks/broil.json`. "
             f"Returns from state 0, mean +- SE over the seeds; the optimal policy's true "
             f"return is {optimal:.2f}. CVaR at level {CVAR_ALPHA} (the mean of the worst 5% "
             "of the posterior draws' returns).", "",
             "| apprentice | true return | regret | posterior E[return] | posterior CVaR "
             "| seeds where it beats the mean-reward policy's true return |",
             "|---|---|---|---|---|---|"]
    for name in APPRENTICES:
        true = [row["apprentices"][name]["true_return"] for row in rows]
        regret = [row["optimal_return"] - value for row, value in zip(rows, true, strict=True)]
        better = sum(row["apprentices"][name]["true_return"]
                     > row["apprentices"]["mean reward"]["true_return"] + 1e-9 for row in rows)
        lines.append(f"| {name} | {_mean_and_error(true)} | {_mean_and_error(regret)} | "
                     + _mean_and_error([row["apprentices"][name]["posterior_mean"]
                                        for row in rows]) + " | "
                     + _mean_and_error([row["apprentices"][name]["posterior_cvar"]
                                        for row in rows])
                     + f" | {better} of {len(rows)} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=3)
    parser.add_argument("--pairs", type=int, default=10)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--warmup", type=int, default=500)
    parser.add_argument("--samples", type=int, default=500)
    parser.add_argument("--record", default=os.path.join(HERE, "broil.json"))
    parser.add_argument("--out", default=os.path.join(HERE, "RESULTS.md"))
    args = parser.parse_args(argv)
    vw.enable_x64()
    chains = vw.ChainConfig(num_chains=4, num_warmup=args.warmup, num_samples=args.samples,
                            progress=False)
    for seed in range(args.seeds):
        if f"{args.size}/{args.pairs}/{seed}" not in load_records(args.record, "name"):
            record_row(args.record, "name", run_seed(args.size, args.pairs, seed, chains))
    rows = sorted((row for row in load_records(args.record, "name").values()
                   if row["size"] == args.size and row["pairs"] == args.pairs),
                  key=lambda row: row["seed"])
    table = markdown(rows, args.size, args.pairs)
    print(table)
    if args.out:
        write_section(args.out, f"broil-{args.size}-{args.pairs}", table)
    return 0


if __name__ == "__main__":
    sys.exit(main())

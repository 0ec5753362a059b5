"""NUTS against MAMS on continuous ValueWalk targets: effective samples per second and per gradient.

Each row is one ``sample_continuous`` run through the library (MAP starts, the driver, the
rewards at the stored evaluation points as the monitored quantities), 2 chains vmapped, the
same data and seed for both samplers; ratios are against NUTS in the same process.

* CartPole-v1, 1 trajectory of split 0 (Discrete actions, the preset network).
* Acrobot-v1 and LunarLander-v3, 3 trajectories of split 0 (the preset networks and priors).
* SafeNavigation-v0, 3 expert trajectories (Box actions, the navigation command's model).

Each problem is run with each Q-model of ``--q-models``: ``mlp`` (the paper's network, over all
its weights) and ``default`` (the environment's preset of ``control run``: ``last-layer`` on
CartPole and Acrobot, ``features`` on LunarLander and SafeNavigation, both whitened by the
Laplace factor at the MAP).

Gradients: NUTS takes one per leapfrog step, MAMS two per isokinetic McLachlan step.

Both samplers run to the same convergence rule: their warmup, at least the given draws, then
on until max R-hat <= ``--max-rhat`` and min bulk ESS >= ``--target-ess`` on the rewards, within
``--max-minutes`` a row (a row stopped by the budget is marked not converged).

Usage: python benchmarks/continuous_samplers.py [--nuts 300,300] [--mams 1000,500]
       [--mams-steps 32] [--target-ess 400] [--max-rhat 1.01] [--max-minutes 20]
       [--q-models mlp,default] [--out benchmarks/RESULTS.md]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import speed  # noqa: E402  (the machine line)

import valuewalk as vw  # noqa: E402
from valuewalk.continuous.box_actions import ActionBox  # noqa: E402
from valuewalk.continuous.config import ContinuousConfig  # noqa: E402
from valuewalk.continuous.experts import generate_demonstrations  # noqa: E402
from valuewalk.continuous.presets import PRESETS, preset_for  # noqa: E402
from valuewalk.continuous.valuewalk import sample_continuous  # noqa: E402
from valuewalk.core.diagnostics import max_rhat, min_bulk_ess  # noqa: E402
from valuewalk.core.kernels.mams import MAMSConfig  # noqa: E402
from valuewalk.core.sections import write_section  # noqa: E402
from valuewalk.data.transitions import training_and_test  # noqa: E402
from valuewalk.experiments.navigation import NavigationConfig  # noqa: E402

CHAINS = 2


def problems():
    """(name, data, action space, model) of each benchmarked target."""
    cartpole = generate_demonstrations("CartPole-v1", 110, seed=0, progress=False)
    train, _ = training_and_test(cartpole, 1, 0, num_test=100)
    rows = [("CartPole-v1, 1 trajectory", train, 2, PRESETS["CartPole-v1"].model)]
    for env_id, num_actions in (("Acrobot-v1", 3), ("LunarLander-v3", 4)):
        data = generate_demonstrations(env_id, 115, seed=0, progress=False)
        train, _ = training_and_test(data, 3, 0, num_test=100)
        rows.append((f"{env_id}, 3 trajectories", train, num_actions, PRESETS[env_id].model))
    navigation = generate_demonstrations("valuewalk/SafeNavigation-v0", 3,
                                                       seed=0, progress=False)
    defaults = NavigationConfig(out_dir="unused")
    navigation_model = ContinuousConfig(hidden_sizes=defaults.hidden_sizes,
                                        rationality=defaults.rationality,
                                        lengthscale=defaults.lengthscale)
    navigation_model = dataclasses.replace(
        navigation_model, q_model=preset_for("valuewalk/SafeNavigation-v0").model.q_model)
    box = ActionBox((-1.0, -1.0), (1.0, 1.0), defaults.normaliser_size, defaults.value_size)
    return [*rows, ("SafeNavigation-v0, 3 trajectories", navigation, box, navigation_model)]


def with_q_model(model: ContinuousConfig, which: str) -> tuple[str, ContinuousConfig]:
    """(label, model) for ``which`` = ``mlp`` (the paper's network) or ``default`` (the
    problem's preset Q-model, ``model`` as given)."""
    if which == "mlp":
        return "mlp", dataclasses.replace(model, q_model="mlp")
    if which == "default":
        return f"{model.q_model} (default)", model
    raise SystemExit(f"--q-models: unknown {which!r} (choose mlp, default)")


def run_row(name, data, action_space, model, sampler, budget, rule, seed=0,
            q_model="mlp") -> dict:
    warmup, samples = budget
    posterior, _ = sample_continuous(
        data, action_space, model,
        vw.ChainConfig(num_chains=CHAINS, num_warmup=warmup, num_samples=samples, seed=seed,
                       progress=False, **rule), sampler)
    samples = posterior.posterior.sizes["draw"]
    attrs, stats = posterior.posterior.attrs, posterior.sample_stats
    mams = isinstance(sampler, MAMSConfig)
    steps = float(stats["n_steps"].mean())
    gradients = steps * (2 if mams else 1)
    ess = min_bulk_ess(posterior)
    total_gradients = gradients * samples * CHAINS
    return {"problem": name, "pairs": len(data), "q_model": q_model,
            "sampler": f"MAMS ({sampler.target_num_integration_steps:g} steps)" if mams
            else "NUTS", "budget": f"{warmup} + {samples}", "steps": steps,
            "converged": bool(attrs["converged"]),
            "gradients": gradients,
            "acceptance": float(stats["acceptance_rate"].mean()), "ess": ess,
            "rhat": max_rhat(posterior), "seconds": attrs["sampling_time"],
            "s_per_ess": attrs["sampling_time"] / max(ess, 1e-9),
            "ess_per_1000_gradients": 1000 * ess / max(total_gradients, 1)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nuts", default="300,300", help="NUTS warmup,samples per chain")
    parser.add_argument("--mams", default="1000,500", help="MAMS tuning,samples per chain")
    parser.add_argument("--mams-steps", type=float, default=32.0)
    parser.add_argument("--target-ess", type=float, default=400.0)
    parser.add_argument("--max-rhat", type=float, default=1.01)
    parser.add_argument("--max-minutes", type=float, default=20.0)
    parser.add_argument("--q-models", default="mlp,default",
                        help="comma-separated: mlp (the paper's network), default (the preset)")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "RESULTS.md"))
    args = parser.parse_args(argv)
    vw.enable_x64()
    nuts_budget = tuple(int(x) for x in args.nuts.split(","))
    mams_budget = tuple(int(x) for x in args.mams.split(","))
    rows = []
    models = [which.strip() for which in args.q_models.split(",")]
    rule = {"target_ess": args.target_ess, "max_rhat": args.max_rhat,
            "max_minutes": args.max_minutes}
    for name, data, action_space, preset_model in problems():
        for which in models:
            label, model = with_q_model(preset_model, which)
            for sampler, budget in ((vw.NUTSConfig(), nuts_budget),
                                    (MAMSConfig(target_num_integration_steps=args.mams_steps),
                                     mams_budget)):
                rows.append(run_row(name, data, action_space, model, sampler, budget, rule,
                                    q_model=label))
                print(rows[-1], flush=True)
                if args.out:  # after every row, so that a stopped run keeps what it made
                    write_section(args.out, "continuous samplers", section(rows, args))
    print(section(rows, args))
    return 0


def section(rows, args) -> str:
    lines = [
        f"Machine: {speed.machine()}. Command: `python benchmarks/continuous_samplers.py "
        f"--nuts {args.nuts} --mams {args.mams} --mams-steps {args.mams_steps:g} "
        f"--target-ess {args.target_ess:g} --max-rhat {args.max_rhat:g} --max-minutes "
        f"{args.max_minutes:g} --q-models {args.q_models}`. "
        f"{CHAINS} chains, MAP starts, the same data and seed per problem; both samplers draw "
        "at least the draws given and then on to the same rule, max R-hat and min bulk ESS of "
        "the rewards at the stored evaluation points, within the budget; a row the budget "
        "stopped is marked not converged. Gradients per draw: "
        "NUTS 1 per leapfrog step, MAMS 2 per integration step. Ratios are against NUTS on "
        "the same problem and Q-model. `mlp`: the paper's network over all its weights; "
        "`(default)`: the preset Q-model of `control run`, linear in the sampled weights and "
        "whitened by the Laplace factor at the MAP.",
        "",
        "| problem | pairs | Q-model | sampler | warmup + draws made | steps / draw | "
        "gradients / draw | accept | min ESS | max R-hat | converged | wall s | s / ESS | "
        "ESS / 1000 gradients | s / ESS vs NUTS |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    baseline = {(row["problem"], row["q_model"]): row["s_per_ess"] for row in rows
                if row["sampler"] == "NUTS"}
    for row in rows:
        converged = row["converged"]
        lines.append(
            f"| {row['problem']} | {row['pairs']} | {row['q_model']} | {row['sampler']} | "
            f"{row['budget']} | "
            f"{row['steps']:.1f} | {row['gradients']:.1f} | {row['acceptance']:.2f} | "
            f"{row['ess']:.0f} | {row['rhat']:.3f} | {'yes' if converged else '**no**'} | "
            f"{row['seconds']:.0f} | {row['s_per_ess']:.2f} | "
            f"{row['ess_per_1000_gradients']:.2f} | "
            f"{row['s_per_ess'] / baseline[row['problem'], row['q_model']]:.2f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())

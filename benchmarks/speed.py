"""Speed table of tabular ValueWalk on the paper's gridworlds (``make bench``).

For each size and target variant: wall seconds of the whole run (MAP, preconditioner, compilation,
warmup and sampling), min bulk ESS over reward dimensions, seconds per effective sample, leapfrog
steps per draw, the cost of one gradient of the density NUTS moves on, the Metropolis acceptance
of the Jacobian correction (exact target), and max R-hat. The paper's Table 1 ValueWalk column
and the authors' code measured on this kind of machine are printed beside it as anchors.

Usage: python benchmarks/speed.py [--sizes 3,6,12] [--warmup 1000] [--samples 1000]
       [--variants exact,exact-self-loop,exact-soft-determinant,paper]
       [--out benchmarks/RESULTS.md]

An ``exact-<guide>`` variant whose guide is the one ``exact`` (``--surrogate auto``) resolves
to at that size is not run again: the ``exact`` row is that run.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax
import jax.numpy as jnp
import numpy as np

import valuewalk as vw
from valuewalk.core.diagnostics import max_rhat, min_bulk_ess
from valuewalk.core.sections import write_section
from valuewalk.tabular.inference.valuewalk import build_target
from valuewalk.tabular.inference.valuewalk.sampling import sample_posterior

vw.enable_x64()

# name -> ValueWalkConfig options
VARIANTS = {
    "exact": dict(policy="hard", jacobian=True),  # --correction auto: refraction to 300 states
    "paper": dict(policy="soft", policy_temperature=10.0, jacobian=False),
    # design alternatives for the exact target, measured against the default:
    "exact-per-draw": dict(policy="hard", jacobian=True, correction="draw"),
    "exact-no-surrogate": dict(policy="hard", jacobian=True, surrogate="none"),
    "exact-self-loop": dict(policy="hard", jacobian=True, surrogate="self-loop"),
    "exact-soft-determinant": dict(policy="hard", jacobian=True, surrogate="soft-determinant"),
    "exact-policy-whitening": dict(policy="hard", jacobian=True, preconditioner="policy"),
    "hard-no-jacobian": dict(policy="hard", jacobian=False),
}
PAPER_S_PER_ESS = {9: 0.20, 36: 0.71, 144: 0.77}
AUTHORS_CODE_HERE = {9: 0.83, 36: 2.77, 144: 6.61}


def leapfrog_microseconds(target, num_states: int, repeats: int = 500) -> float:
    """Cost of one leapfrog's value-and-gradient (exact value included), in a compiled loop."""
    value_and_grad = jax.value_and_grad(target.logdensity_fn)

    def loop(position):
        def body(carry, _):
            value, grad = value_and_grad(carry)
            return carry + 1e-9 * grad, value

        return jax.lax.scan(body, position, None, length=repeats)[1].sum()

    compiled = jax.jit(loop)
    position = jnp.zeros(num_states)
    compiled(position).block_until_ready()
    start = time.perf_counter()
    compiled(position).block_until_ready()
    return (time.perf_counter() - start) / repeats * 1e6


def guide_of(size: int, variant: str) -> str | None:
    """The guide surrogate ``variant`` resolves to on the ``size`` gridworld (``refraction``
    where it has no guide; None: not a guide variant)."""
    config = vw.tabular.ValueWalkConfig(**VARIANTS[variant])
    if "surrogate" not in VARIANTS[variant] and variant != "exact":
        return None
    mdp, _ = vw.tabular.gridworld(size)
    if config.correction_for(mdp.num_states) == "refraction":
        return "refraction"
    indices, probabilities = mdp.successors
    return config.surrogate_for(config.determinant_layout(indices, probabilities > 0)[0],
                                mdp.num_states)


def run_one(size: int, variant: str, warmup: int, samples: int, seed: int) -> dict:
    mdp, reward = vw.tabular.gridworld(size)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, 50, 1.0, seed=0)
    model = vw.tabular.ModelConfig(rationality=1.0)
    config = vw.tabular.ValueWalkConfig(**VARIANTS[variant])
    chains = vw.ChainConfig(num_chains=4, num_warmup=warmup, num_samples=samples, seed=seed,
                            progress=False)
    start = time.perf_counter()
    posterior = sample_posterior(mdp, demos, model, config, chains)
    wall = time.perf_counter() - start
    ess = min_bulk_ess(posterior)
    stats = posterior.sample_stats
    target = build_target(mdp, demos, model, config)
    return {
        "states": size * size,
        "variant": variant,
        "surrogate": "refraction" if target.jump is not None else target.surrogate,
        "wall_s": wall,
        "min_ess": ess,
        "s_per_ess": wall / ess,
        "leapfrog": float(stats["n_steps"].mean()),
        # the refractive integrator's cost is its crossings, not one value and gradient
        "grad_us": (float("nan") if target.jump is not None
                    else leapfrog_microseconds(target, size * size)),
        "mh_accept": (float(stats["correction_accepted"].mean()) if config.correction == "draw"
                      else float("nan")),
        "rhat": max_rhat(posterior),
        "divergences": int(stats["diverging"].sum()),
        "step_size": float(stats["step_size"].mean()),
    }


def markdown(rows: list[dict], header: str) -> str:
    lines = [
        header,
        "",
        "| states | variant | guide | wall s | min bulk ESS | s / ESS | paper s / ESS "
        "| authors' code here | leapfrog / draw | µs / leapfrog | MH accept | max R-hat "
        "| divergences |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        paper = PAPER_S_PER_ESS.get(row["states"])
        authors = AUTHORS_CODE_HERE.get(row["states"])
        lines.append(
            f"| {row['states']} | {row['variant']} | {row['surrogate']} | {row['wall_s']:.1f} | "
            f"{row['min_ess']:.0f} | "
            f"{row['s_per_ess']:.4f} | {paper if paper else '—'} | {authors if authors else '—'} | "
            f"{row['leapfrog']:.1f} | "
            f"{'—' if np.isnan(row['grad_us']) else format(row['grad_us'], '.0f')} | "
            f"{'—' if np.isnan(row['mh_accept']) else format(row['mh_accept'], '.2f')} | "
            f"{row['rhat']:.3f} | {row['divergences']} |"
        )
    return "\n".join(lines) + "\n"


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def machine() -> str:
    return (f"{platform.machine()}, {os.cpu_count()} cores, {_cpu_model()}, "
            f"Python {platform.python_version()}, jax {jax.__version__}, "
            f"chains vmapped on one JAX CPU device")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="3,6,12",
                        help="grid widths; 24 and 48 run but take hours with the exact target")
    parser.add_argument("--variants", default="exact,exact-self-loop,exact-soft-determinant,paper",
                        help=f"comma-separated, from {', '.join(VARIANTS)}")
    parser.add_argument("--warmup", type=int, default=1000)
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "RESULTS.md"))
    args = parser.parse_args(argv)
    rows = []
    for size in (int(s) for s in args.sizes.split(",")):
        for variant in args.variants.split(","):
            if variant.startswith("exact-") and guide_of(size, variant) == guide_of(size, "exact"):
                continue  # the exact row is this run
            row = run_one(size, variant, args.warmup, args.samples, args.seed)
            rows.append(row)
            print(markdown([row], "").strip().splitlines()[-1], flush=True)
    header = (
        f"## Tabular ValueWalk speed, gridworld, 4 chains x ({args.warmup} warmup + "
        f"{args.samples} draws)\n\nMachine: {machine()}. Date: {time.strftime('%Y-%m-%d')}. "
        f"Command: `python benchmarks/speed.py --sizes {args.sizes} --variants {args.variants} "
        f"--warmup {args.warmup} --samples {args.samples}`.\n"
        "Wall seconds include the MAP, the preconditioner, compilation, warmup and sampling. "
        "Guide rows vmap their 4 chains; refraction rows run them one after another on the one "
        "device (their kernel's chain map)."
    )
    table = markdown(rows, header)
    print(table)
    if args.out:
        write_section(args.out, "tabular speed", table)
    return 0


if __name__ == "__main__":
    sys.exit(main())

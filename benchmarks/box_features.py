"""The Box-action ``features`` Q-model's gradient: the angle-sum form against the direct cosine.

For Box actions the ``features`` model evaluates ``Q(s, a_j) = amp * cos(u(s) + v(a_j)) @ w + c``
on fixed action sets (the normaliser's J = 256 actions at every pair, V's first 64 at every
successor). The direct form takes the cosine of a ``[N, J, F]`` angle; the library's
(``FeaturesForm.on_set``) uses ``cos(u + v) = cos u cos v - sin u sin v``, two ``[N, F] x [F, J]``
products. Both are timed here on the same target, in this one process: the gradient of the
whole log density (Boltzmann term, GP prior, weight prior), 2 chains vmapped, at the MAP-free
starting parameters. The direct form is ``direct_on_set`` below (the library's code before).

Data: ``generate_demonstrations("Pendulum-v1", 175, seed=0)``, split 0 (the last 100 held
out), ``features`` with 256 features, length-scale 1 (fixed, so no rule runs).

Usage: python benchmarks/box_features.py [--counts 3,15] [--repeats 10]
       [--out benchmarks/RESULTS.md]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from jax.flatten_util import ravel_pytree  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import speed  # noqa: E402  (the machine line)

import valuewalk as vw  # noqa: E402
from valuewalk.continuous.box_actions import ActionBox  # noqa: E402
from valuewalk.continuous.config import ContinuousConfig  # noqa: E402
from valuewalk.continuous.environments import make_env  # noqa: E402
from valuewalk.continuous.experts import generate_demonstrations  # noqa: E402
from valuewalk.continuous.q_models import FeaturesForm  # noqa: E402
from valuewalk.continuous.target import build_target  # noqa: E402
from valuewalk.core.sections import write_section  # noqa: E402
from valuewalk.data.transitions import training_and_test  # noqa: E402

vw.enable_x64()
CHAINS = 2


def direct_on_set(self, arrays, params, states, inputs):
    """The Box branch of ``FeaturesForm.on_set`` as it was: the cosine of the full angle."""
    weights, bias = params
    angle = (self._state_angle(arrays, states)[..., None, :]
             + inputs @ arrays["omega"][self.observation_dim:])
    return self.amplitude * jnp.cos(angle) @ weights + bias


def gradient_ms(target, repeats: int) -> tuple[float, float]:
    """``(ms per gradient per chain, log density at the first start)``, traced afresh."""
    model, data = target.model, target.model_data
    keys = jax.random.split(jax.random.key(0), CHAINS)
    positions = jnp.stack([ravel_pytree(target.init_params(key))[0] for key in keys])
    grad = jax.jit(jax.vmap(jax.value_and_grad(lambda flat: model.logdensity(flat, data))))
    values, _ = jax.block_until_ready(grad(positions))
    start = time.perf_counter()
    for _ in range(repeats):
        result = grad(positions)
    jax.block_until_ready(result)
    return (time.perf_counter() - start) / repeats / CHAINS * 1e3, float(values[0])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--counts", default="3,15")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "RESULTS.md"))
    args = parser.parse_args(argv)
    data = generate_demonstrations("Pendulum-v1", 175, seed=0, progress=False)
    env = make_env("Pendulum-v1")
    box = ActionBox.of(env.action_space)
    env.close()
    config = ContinuousConfig(q_model="features", feature_lengthscale=1.0)
    rows = []
    library = FeaturesForm.on_set
    for count in [int(c) for c in args.counts.split(",")]:
        train, _ = training_and_test(data, count, 0)
        target = build_target(train, box, config)
        product, product_value = gradient_ms(target, args.repeats)
        FeaturesForm.on_set = direct_on_set
        try:
            direct, direct_value = gradient_ms(target, max(1, args.repeats // 5))
        finally:
            FeaturesForm.on_set = library
        rows.append((count, len(train), direct, product, abs(direct_value - product_value)))
        print(rows[-1], flush=True)
    lines = [
        f"Machine: {speed.machine()}. Date: {time.strftime('%Y-%m-%d')}. Command: "
        f"`python benchmarks/box_features.py --counts {args.counts} --repeats {args.repeats}`. "
        "Pendulum-v1 (Box actions, one dimension), `features` (256 features, length-scale 1), "
        f"the normaliser's 256-action set, V over its first 64; {CHAINS} chains vmapped; "
        "gradient of the whole log density per chain.", "",
        "| trajectories | pairs | direct cosine (ms) | angle-sum products (ms) | speed-up | "
        "|log density difference| |", "|---|---|---|---|---|---|"]
    for count, pairs, direct, product, difference in rows:
        lines.append(f"| {count} | {pairs} | {direct:,.1f} | {product:,.1f} | "
                     f"{direct / product:.1f}x | {difference:.1e} |")
    text = "\n".join(lines)
    print(text)
    if args.out:
        write_section(args.out, "box-action features", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

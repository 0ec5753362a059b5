"""How well the features model's hyperparameter rules choose (issue 54, items 2 and 8).

For each training split, each candidate (length-scale l, output scale k) of the ``features``
Q-model is fitted once to the MAP on all the training pairs, and scored three ways: the
held-out rule's score (a MAP on the first 80% of every episode, scored on the last 20%:
``valuewalk.continuous.target.held_out_scores``), the Laplace log evidence per pair at the
MAP (``evidence_scores``), and the MAP's mean Boltzmann log-likelihood per pair on the 100
test trajectories (what the choice should have maximised; a plug-in of the MAP, not the
posterior predictive the job tables report). The table says which candidate each rule picks
and the test score of that pick against the best candidate's.

Rows are kept in ``benchmarks/feature_rules.json``; the section "feature rules" of RESULTS.md
is rewritten after every split.

Usage: python benchmarks/feature_rules.py [--env LunarLander-v3] [--count 3]
       [--splits 0,1,2,3,4] [--lengthscales 0.5,1,2,4] [--scales 1,3,10]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax.numpy as jnp
import numpy as np
from continuous_models import GRID, demonstrations
from records import load_records, record_row
from speed import machine

import valuewalk as vw
from valuewalk.core.sections import write_section

vw.enable_x64()

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
RECORDS = os.path.join(HERE, "feature_rules.json")


def test_score(target, mode, test) -> float:
    """Mean Boltzmann log-likelihood per pair of ``test`` under the MAP ``mode``."""
    from valuewalk.continuous.target import ActionEncoding

    actions = ActionEncoding(target.action_space, test)
    params = target.unravel(jnp.asarray(mode))
    alpha = target.config.rationality
    on_set = target.q_values_fn(params, jnp.asarray(test.observations))
    taken = jnp.take_along_axis(on_set, jnp.asarray(test.actions)[:, None], axis=1)[:, 0]
    return float(jnp.mean(alpha * taken - actions.log_normaliser(alpha, on_set)))


def run_split(env_id: str, count: int, split: int, lengthscales, scales, work: str) -> dict:
    from valuewalk.continuous.presets import preset_for
    from valuewalk.continuous.q_models import features_q_model
    from valuewalk.continuous.target import (
        ContinuousTarget,
        evidence_scores,
        held_out_scores,
        model_inputs,
    )
    from valuewalk.data.transitions import load_transitions, training_and_test

    start = time.perf_counter()
    data = load_transitions(demonstrations(env_id, work), env_id)
    train, test = training_and_test(data, count, split, 100)
    # the weight prior's sd as when these rows were run (the LunarLander preset's was 1 until
    # issue 54's diagnosis chose 3)
    base = dataclasses.replace(preset_for(env_id, train).model, q_model="features",
                               weight_prior_std=1.0)
    num_actions = int(train.actions.max()) + 1 if env_id not in GRID else {
        "CartPole-v1": 2, "Acrobot-v1": 3, "LunarLander-v3": 4}[env_id]
    candidates = {f"l={length:g},k={scale:g}": dataclasses.replace(
        base, feature_lengthscale=length, feature_scale=scale)
        for length in lengthscales for scale in scales}
    held = held_out_scores(train, num_actions, candidates)
    evidence = evidence_scores(train, num_actions, candidates)
    inputs = model_inputs(train, num_actions, base)
    tested = {}
    for key, candidate in candidates.items():
        model = features_q_model(candidate, inputs.observation_dim, inputs.action_dim,
                                 inputs.input_shift, inputs.input_scale, inputs.discrete)
        target = ContinuousTarget(train, num_actions, candidate, q_model=model)
        tested[key] = test_score(target, target.map_fits(1, candidate.feature_seed)[0], test)
    return {"name": f"{env_id}:{count}:{split}", "env_id": env_id, "trajectories": count,
            "split": split, "held_out": held, "evidence": evidence, "test": tested,
            "seconds": time.perf_counter() - start, "machine": machine()}


def table_text(records: dict) -> str:
    lines = ["| environment | n | split | best on test (MAP) | held-out rule's pick | its test "
             "score | evidence rule's pick | its test score | fixed l=2, k=1 |",
             "|" + "---|" * 9]
    gaps = {"held-out": [], "evidence": [], "fixed": []}
    for row in sorted(records.values(), key=lambda r: (r["env_id"], r["trajectories"],
                                                         r["split"])):
        test = row["test"]
        best = max(test, key=test.get)
        picks = {rule: max(row[key], key=row[key].get)
                 for rule, key in (("held-out", "held_out"), ("evidence", "evidence"))}
        fixed = test.get("l=2,k=1", float("nan"))
        for rule, pick in picks.items():
            gaps[rule].append(test[best] - test[pick])
        gaps["fixed"].append(test[best] - fixed)
        lines.append(f"| {row['env_id']} | {row['trajectories']} | {row['split']} | {best} "
                     f"({test[best]:.3f}) | {picks['held-out']} | {test[picks['held-out']]:.3f} | "
                     f"{picks['evidence']} | {test[picks['evidence']]:.3f} | {fixed:.3f} |")
    summary = "; ".join(f"{rule}: {np.mean(values):.3f} nats a pair behind the best on average"
                        for rule, values in gaps.items() if values)
    machines = sorted({r["machine"] for r in records.values()})
    return "\n".join([
        "Issue 54 (`python benchmarks/feature_rules.py`): which (length-scale l, output scale "
        "k) of the `features` Q-model each rule picks, per training split, and the picked "
        "MAP's mean log-likelihood per pair on the 100 test trajectories (a plug-in of the "
        "MAP, not the posterior predictive of the job tables). Held-out rule: a MAP on the "
        "first 80% of every episode scored on the last 20%. Evidence rule: the Laplace "
        "approximation of the log marginal likelihood at the MAP on all training pairs.", "",
        *lines, "", f"Shortfall of each rule's pick against the best candidate: {summary}.",
        "", f"Machine: {'; '.join(machines) or 'none recorded'}."])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="LunarLander-v3", choices=tuple(GRID))
    parser.add_argument("--count", type=int, default=3)
    parser.add_argument("--splits", default="0,1,2,3,4")
    parser.add_argument("--lengthscales", default="0.5,1,2,4")
    parser.add_argument("--scales", default="1,3,10")
    parser.add_argument("--work", default=os.path.join(ROOT, "out", "continuous_models"))
    parser.add_argument("--out", default=os.path.join(HERE, "RESULTS.md"))
    args = parser.parse_args(argv)
    os.makedirs(args.work, exist_ok=True)
    records = load_records(RECORDS, "name")
    lengthscales = [float(v) for v in args.lengthscales.split(",")]
    scales = [float(v) for v in args.scales.split(",")]
    for split in [int(s) for s in args.splits.split(",")]:
        name = f"{args.env}:{args.count}:{split}"
        if name in records:
            continue
        print(f"running {name}", flush=True)
        records = record_row(RECORDS, "name", run_split(args.env, args.count, split,
                                                        lengthscales, scales, args.work))
        write_section(args.out, "feature rules", table_text(records))
    text = table_text(records)
    print(text)
    write_section(args.out, "feature rules", text)


if __name__ == "__main__":
    main()

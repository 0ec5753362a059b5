"""Continuous-control jobs: one method on one training set, evaluated; and sweeps of such jobs.

A job (``valuewalk control run``) writes ``DIR/metrics.json`` (and, for ValueWalk,
``DIR/posterior.nc``); a sweep (``valuewalk control sweep``) runs every (method, trajectories,
split) job into its own directory, skips jobs whose ``metrics.json`` exists, and collects
``results.csv`` and the figures. Jobs run in local processes, or on a Ray cluster when an
address is given (Ray is an optional extra: ``pip install -e ".[ray]"`` from a checkout).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from valuewalk.continuous.apprentice import APPRENTICE_STATISTICS
from valuewalk.continuous.presets import BUDGETS, ModelChoice
from valuewalk.continuous.successors import SUCCESSOR_SETS
from valuewalk.core.atomic import replacing, write_json
from valuewalk.core.driver import ChainConfig, budget_text
from valuewalk.core.errors import InputError
from valuewalk.core.extras import import_optional
from valuewalk.core.kernels import KERNELS, sampler_config
from valuewalk.core.options import option
from valuewalk.data.transitions import NUM_TEST_TRAJECTORIES

__all__ = [
    "Fitted", "ControlMethod", "CONTROL_METHODS", "JobConfig", "job_header",
    "run_job", "job_summary",
    "run_job_in_worker", "job_directory", "sweep", "collect", "random_policy_return",
]



class Fitted(NamedTuple):
    """What a control method gives its job.

    Attributes
    ----------
    act : ``observations [N, d] -> actions [N]`` (``[N, k]`` for Box actions): the apprentice.
    probabilities : the predictive the held-out metrics score: ``observations -> [N, A]``
        probabilities for Discrete actions, a log-density function for Box ones.
    metrics : the method's own entries of ``metrics.json`` (``resumed_time_s``: sampler
        seconds of earlier invocations, added to the job's times).
    warnings : what a user must know about the fit (``NOT CONVERGED``, R-hat, ESS,
        divergences: :func:`valuewalk.core.diagnostics.sampler_warnings`).
    """

    act: Callable
    probabilities: Callable
    metrics: dict
    warnings: tuple[str, ...] = ()


class ControlMethod(NamedTuple):
    """``fit(config, train, num_actions, box) -> Fitted`` (``num_actions`` None and ``box`` an
    :class:`~valuewalk.continuous.box_actions.ActionBox` for Box actions, else ``box`` None),
    whether it takes Box actions, and ``describe(config) -> str``: how it will fit (the
    sampler and its budget, or the training steps), for the job's first line."""

    fit: Callable
    box_actions: bool
    describe: Callable


def _fit_valuewalk(config: JobConfig, train, num_actions, box) -> Fitted:
    """The posterior (written to ``posterior.nc``), its apprentice and predictive."""
    from valuewalk.continuous.apprentice import (
        apprentice_policy,
        box_log_likelihood_fn,
        posterior_q_fn,
        predictive_probabilities_fn,
    )
    from valuewalk.continuous.presets import preset_for
    from valuewalk.continuous.successors import successor_set
    from valuewalk.continuous.valuewalk import sample_continuous
    from valuewalk.core.results import save_posterior

    preset = preset_for(config.env_id, train)
    model = config.model.resolve(preset.model)
    if config.model.q_model is None:  # said whether or not progress is shown
        shortfall = f"; {preset.shortfall}" if preset.shortfall else ""
        print(f"Q-model {model.q_model}: the default for {config.env_id} "
              f"(--q-model mlp is the paper's network){shortfall}", flush=True)
    chains = _valuewalk_chains(config)
    successors = successor_set(config.successors, config.env_id, train, num_actions,
                               config.num_successors, config.seed)
    posterior, run = sample_continuous(
        train, num_actions if box is None else box, model, chains,
        config.sampler_config,
        checkpoint_path=os.path.join(config.out_dir, "posterior.ckpt.npz"),
        extra_attrs={"env_id": config.env_id, "trajectories": config.trajectories,
                     "split": config.split}, successors=successors)
    save_posterior(os.path.join(config.out_dir, "posterior.nc"), posterior)
    if box is None:  # one posterior Q for the apprentice and the predictive
        posterior_q = posterior_q_fn(run.target.q_values_fn, run.target.unravel, run.theta)
        act = apprentice_policy(run, config.apprentice, posterior_q=posterior_q)
        probabilities = predictive_probabilities_fn(posterior_q, model.rationality)
    else:
        act = apprentice_policy(run, config.apprentice)
        probabilities = box_log_likelihood_fn(run.target, run.theta)  # log densities
    from valuewalk.core.diagnostics import sampler_warnings

    return Fitted(act, probabilities, _valuewalk_metrics(config, posterior, chains, model, box,
                                                         train, successors),
                  tuple(sampler_warnings(posterior)))


def _valuewalk_chains(config: JobConfig) -> ChainConfig:
    from valuewalk.continuous.presets import preset_chains

    return config.chains or preset_chains(config.env_id, seed=config.seed,
                                          progress=config.progress, budget=config.budget)


def _describe_valuewalk(config: JobConfig) -> str:
    return f"{config.sampler.upper()}, {budget_text(_valuewalk_chains(config))}"


def _describe_baseline(config: JobConfig) -> str:
    steps = config.training_steps
    return f"{'its default number of' if steps is None else steps} Adam steps"


def _valuewalk_metrics(config: JobConfig, posterior, chains, model, box, train,
                       successors) -> dict:
    stats = posterior.sample_stats
    attrs = posterior.posterior.attrs
    # integration steps and divergences where the sampler records them (every registered
    # one does; a sampler of a user's may not)
    steps = stats["n_steps"] if "n_steps" in stats else None
    diverging = stats["diverging"] if "diverging" in stats else None
    return {"converged": bool(attrs["converged"]),
            "max_rhat_reward": float(attrs["max_rhat"]),
            "convergence_points": attrs["reward_points_rule"],
            "min_ess_reward": float(attrs["min_ess"]),
            "num_draws": int(posterior.posterior.sizes["draw"]),
            "gradient_evaluations_sampling": None if steps is None else int(steps.sum())
            * config.sampler_config.gradients_per_step,
            "sampler": config.sampler,
            **({} if box is None else {"test_log_likelihood_note": (
                f"density over the action box, Boltzmann normaliser on the run's fixed "
                f"{box.normaliser_size}-action set")}),
            "target_ess": chains.target_ess, "max_rhat": chains.max_rhat,
            "max_minutes": chains.max_minutes,
            "leapfrog_per_draw": None if steps is None else float(steps.mean()),
            "divergences": None if diverging is None else int(diverging.sum()),
            "resumed_time_s": float(attrs.get("resumed_time", 0.0)),
            "num_warmup": chains.num_warmup,
            "warmup_done": int(attrs.get("warmup_done", chains.num_warmup)),
            "num_samples": chains.num_samples,
            "num_chains": chains.num_chains,
            "chain_devices": int(attrs.get("chain_devices", 1)),
            "max_tree_depth": getattr(config.sampler_config, "max_tree_depth", None),
            "successors": config.successors,
            # the points the Bellman map is evaluated at: the pairs themselves for the
            # empirical set, the set's own points otherwise
            "train_pairs": int(train.observations.shape[0]),
            "successor_points": int(train.observations.shape[0] if successors is None
                                    else successors.state_index.shape[0]),
            "q_model": model.q_model,
            "gp_lengthscale": model.lengthscale,
            "weight_prior_std": model.weight_prior_std, "rationality": model.rationality,
            **({"num_features": model.num_features} if model.q_model == "features"
               else {})}


def _fit_baseline(config: JobConfig, train, num_actions, box) -> Fitted:
    """An imitation baseline (:func:`valuewalk.continuous.imitation.fit_baseline`); its
    apprentice takes the most probable action."""
    import jax.numpy as jnp

    from valuewalk.continuous.imitation import fit_baseline

    fitted, num_steps = fit_baseline(config.method, train, num_actions, config.seed,
                                     config.training_steps)

    def act(observations):
        return np.asarray(jnp.argmax(fitted.probabilities(jnp.asarray(observations)), axis=-1))

    return Fitted(act, fitted.probabilities, {"final_loss": float(fitted.losses[-1]),
                                              "training_steps": num_steps})


CONTROL_METHODS = {
    "valuewalk": ControlMethod(_fit_valuewalk, box_actions=True, describe=_describe_valuewalk),
    **{name: ControlMethod(_fit_baseline, box_actions=False, describe=_describe_baseline)
       for name in ("avril", "bc", "edm")},
}


@dataclass(frozen=True)
class JobConfig:
    """One continuous-control job.

    Attributes
    ----------
    env_id, method, demos_path, trajectories, split : what to fit on.
    out_dir : where ``metrics.json`` (and ``posterior.nc``) go.
    episodes : evaluation episodes of the apprentice (paper: 300).
    seed : of the sampler / training and of the evaluation episodes.
    chains : ValueWalk's chains and budget; None takes those of ``budget``
        (:func:`valuewalk.continuous.presets.preset_chains`) with ``seed``.
    budget : ``converge`` (a warmup, a small minimum, then on until R-hat <= 1.01 and ESS >=
        400) or ``paper`` (the paper's draws), when ``chains`` is None.
    sampler : ValueWalk's sampler, a name of :data:`valuewalk.core.kernels.KERNELS`: ``nuts``,
        ``mams`` (BlackJAX's adjusted MCLMC) or ``mclmc`` (unadjusted MCLMC: biased; its bias
        is measured in ``benchmarks/RESULTS.md``, section "mclmc bias", on CartPole with 1
        trajectory only), or one registered with
        :func:`valuewalk.core.kernels.register_kernel`.
    sampler_settings : its settings, an instance of ``KERNELS[sampler]`` (None: the class's
        defaults).
    apprentice : ``median`` (the paper's), ``mean`` or ``quantile`` (risk-averse).
    successors : ValueWalk's successor set, ``empirical`` (the strictly batch setting),
        ``simulator`` (every demonstrated state with every action, stepped in the simulator) or
        ``importance`` (the same points, successors from a proposal with weights p / q; needs
        the environment's transition density); see :mod:`valuewalk.continuous.successors`.
    num_successors : successors per point of the simulator and importance sets (None: 1 for
        the simulator, 16 for importance sampling).
    model : what the job sets of ValueWalk's model on top of the environment's preset
        (:class:`valuewalk.continuous.presets.ModelChoice`; the rest is the preset's, see
        :mod:`valuewalk.continuous.presets`).
    training_steps : Adam steps of BC / AVRIL / EDM (None: their defaults).
    held_out : trajectories held out for the test metrics, the last ``held_out`` of the
        demonstrations (the paper's 100); the others are dealt into the five training splits.
    progress : show progress bars.
    """

    env_id: str = option(None, "gymnasium environment id (Box observations; Discrete or "
                         "one-dimensional Box actions)")
    method: str = option(None, "method to fit", choices=tuple(CONTROL_METHODS))
    demos_path: str = option(
        None, "demonstrations: an .npz file (demos generate), a Minari dataset directory, or "
        "minari:DATASET_ID (the local Minari database)")
    trajectories: int = option(None, "number of training trajectories")
    split: int = option(0, "training split 0..4")
    held_out: int = option(NUM_TEST_TRAJECTORIES, "trajectories held out for testing: the last "
                           "N of the demonstrations")
    out_dir: str = option(None, "output directory")
    episodes: int = option(300, "evaluation episodes of the apprentice")
    seed: int = option(0, "random seed")
    chains: ChainConfig | None = option(None, "ValueWalk chains", cli=False)
    budget: str = option("converge", "ValueWalk's budget: a warmup and a small minimum of "
                         "draws, then on until the convergence rule holds; or the paper's "
                         "2000 + 5000 draws (LunarLander 4000 + 10000) as the minimum",
                         choices=BUDGETS)
    sampler: str = option("nuts", "ValueWalk's sampler: NUTS, MAMS (adjusted MCLMC), "
                          "unadjusted MCLMC (biased: see benchmarks/RESULTS.md), or DHMC "
                          "(discontinuous HMC: density values only, one per coordinate a step)",
                          choices=lambda: tuple(KERNELS))
    sampler_settings: Any = option(None, "the sampler's settings (None: its defaults)",
                                   cli=False)
    apprentice: str = option(
        "median", "greedy in the posterior median of Q (the paper's), the mean, or the 10% "
        "quantile (risk-averse)", choices=APPRENTICE_STATISTICS)
    successors: str = option(
        "empirical", "the one recorded successor of each pair (the strictly batch setting), "
        "or every demonstrated state with every action and successors from the simulator "
        "(CartPole, Acrobot, SafeNavigation), or importance-weighted successors from a "
        "proposal (SafeNavigation, whose density is known), self-normalised or with the "
        "paper's unnormalised weights", choices=SUCCESSOR_SETS)
    num_successors: int | None = option(
        None, "successors per point of the simulator and importance sets (default: 1 for the "
        "simulator, 16 for importance sampling)")
    model: ModelChoice = option(ModelChoice(), "ValueWalk's model on top of the preset",
                                cli=False)
    training_steps: int | None = option(None, "Adam steps of BC / AVRIL / EDM (default: each "
                                                  "method's own, 10,000 for all three)")
    progress: bool = option(True, "hide progress bars")

    @property
    def sampler_config(self) -> Any:
        """The settings of ``sampler`` (their type picks the kernel,
        :func:`valuewalk.core.kernels.kernel_for`)."""
        return sampler_config(self.sampler, self.sampler_settings)

    def __post_init__(self) -> None:
        self.sampler_config  # noqa: B018 (refuses an unknown sampler or mismatched settings)
        if self.method not in CONTROL_METHODS:
            raise InputError(f"unknown method {self.method!r}; choose one of "
                             f"{', '.join(CONTROL_METHODS)}")
        if self.successors not in SUCCESSOR_SETS:
            raise InputError(f"successors must be one of {', '.join(SUCCESSOR_SETS)}, "
                             f"got {self.successors!r}")
        if self.apprentice not in APPRENTICE_STATISTICS:
            raise InputError(f"apprentice must be one of {', '.join(APPRENTICE_STATISTICS)}, "
                             f"got {self.apprentice!r}")
        if self.held_out < 1:
            raise InputError(f"held_out must be at least 1, got {self.held_out}", "held_out")
        if self.episodes < 1:
            raise InputError(f"episodes must be at least 1, got {self.episodes}", "episodes")
        if self.num_successors is not None and self.num_successors < 1:
            raise InputError(f"num_successors must be at least 1, got {self.num_successors}")


def _job_problem(config: JobConfig):
    """``(train, test, num_actions, box)`` of a job, its data checked against the
    environment."""
    from valuewalk.continuous.box_actions import ActionBox
    from valuewalk.continuous.environments import action_space_kind, make_env
    from valuewalk.data.transitions import load_transitions, training_and_test

    data = load_transitions(config.demos_path, config.env_id)
    train, test = training_and_test(data, config.trajectories, config.split, config.held_out)
    env = make_env(config.env_id)
    if not isinstance(env.observation_space, import_optional("gymnasium").spaces.Box):
        raise InputError(f"{config.env_id} must have Box observations")
    box, num_actions = None, None
    if action_space_kind(env, config.env_id) == "box":
        if not CONTROL_METHODS[config.method].box_actions:
            raise InputError(f"{config.method} takes Discrete actions; {config.env_id} has a Box "
                             "action space (valuewalk takes both)")
        box = ActionBox.of(env.action_space)
        data.check_action_box(np.asarray(box.low), np.asarray(box.high))
    else:
        num_actions = int(env.action_space.n)
        data.check_actions(num_actions)
    if env.observation_space.shape != (data.observation_dim,):
        raise InputError(f"{config.demos_path} has {data.observation_dim}-dimensional "
                         f"observations, {config.env_id} {env.observation_space.shape}")
    env.close()
    return train, test, num_actions, box


def job_header(config: JobConfig, train, test) -> str:
    """The job's first line: what is fitted on what, and how."""
    method = CONTROL_METHODS[config.method]
    count = train.num_episodes
    return (f"{config.method} on {config.env_id}: {count} training "
            f"trajector{'y' if count == 1 else 'ies'} of split {config.split} ({len(train)} "
            f"pairs), {test.num_episodes} held out "
            f"({len(test)} pairs); {method.describe(config)}; the apprentice is evaluated over "
            f"{config.episodes} episodes")


def run_job(config: JobConfig, report: Callable[[str], None] | None = None) -> dict:
    """Fit, evaluate and write ``metrics.json``; returns the metrics. ``report`` (e.g.
    ``print``) gets :func:`job_header` before the fit; what the fit warns of (an unconverged
    posterior, ...) is a :class:`~valuewalk.core.errors.ValueWalkWarning` each."""
    import warnings

    from valuewalk.continuous.apprentice import (
        evaluate_policy,
        held_out_box_metrics,
        held_out_metrics,
    )
    from valuewalk.core.errors import ValueWalkWarning

    train, test, num_actions, box = _job_problem(config)
    if report is not None:
        report(job_header(config, train, test))
    os.makedirs(config.out_dir, exist_ok=True)
    start = time.perf_counter()
    fitted = CONTROL_METHODS[config.method].fit(config, train, num_actions, box)
    for note in fitted.warnings:
        warnings.warn(note, ValueWalkWarning, stacklevel=2)
    # a resumed job's times add the sampler seconds (warmup and draws) of the invocations it
    # resumed; their set-up is not added, as this invocation repeated it
    resumed_seconds = fitted.metrics.get("resumed_time_s", 0.0)
    fit_seconds = time.perf_counter() - start + resumed_seconds
    returns = evaluate_policy(config.env_id, fitted.act, config.episodes, config.seed,
                              config.progress)
    held_out = held_out_metrics if box is None else held_out_box_metrics
    metrics = {
        "env_id": config.env_id, "method": config.method, "trajectories": config.trajectories,
        "split": config.split, "seed": config.seed, "held_out": config.held_out,
        "mean_return": float(returns.mean()), "std_return": float(returns.std()),
        "episodes": config.episodes,
        **held_out(fitted.probabilities, test, seed=config.seed),
        "wall_time_s": float(time.perf_counter() - start + resumed_seconds),
        "fit_time_s": float(fit_seconds),
        "expert_train_return": float(train.returns.mean()),
        **fitted.metrics,
    }
    path = os.path.join(config.out_dir, "metrics.json")
    write_json(path, metrics)
    # a finished job keeps its posterior and metrics, not its checkpoint (as `sample` does)
    with contextlib.suppress(FileNotFoundError):
        os.remove(os.path.join(config.out_dir, "posterior.ckpt.npz"))
    return metrics


def job_summary(metrics: dict, out_dir: str) -> list[str]:
    """The lines a finished job ends with: the apprentice's return against the expert's, the
    held-out log-likelihood, whether the posterior converged, the seconds and the files (the
    rest is in ``metrics.json``)."""
    lines = [f"apprentice return {metrics['mean_return']:.1f} +- {metrics['std_return']:.1f} "
             f"over {metrics['episodes']} episodes; the expert's on the training trajectories "
             f"{metrics['expert_train_return']:.1f}"]
    low, high = metrics["test_log_likelihood_ci"]
    lines.append(f"held-out log-likelihood {metrics['test_log_likelihood']:.4f} a pair (90% "
                 f"interval {low:.4f} to {high:.4f})")
    if "converged" in metrics:
        verdict = "converged" if metrics["converged"] else "NOT CONVERGED"
        lines.append(f"posterior {verdict}: max R-hat {metrics['max_rhat_reward']:.3f}, min "
                     f"ESS {metrics['min_ess_reward']:,.0f} on "
                     f"{metrics.get('convergence_points', 'the rewards')}, "
                     f"{metrics['num_draws']} draws a chain")
    lines.append(f"fit {metrics['fit_time_s']:.0f} s, in all {metrics['wall_time_s']:.0f} s")
    files = ["metrics.json"] + (["posterior.nc"] if "converged" in metrics else [])
    lines.append(f"wrote {', '.join(os.path.join(out_dir, name) for name in files)}")
    return lines


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """One line at once for a ``HOST:PORT`` nobody listens on (Ray itself retries for minutes)."""
    import socket

    if address == "auto" or ":" not in address:
        return
    host, _, port = address.removeprefix("ray://").rpartition(":")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            pass
    except (OSError, ValueError) as error:
        raise InputError(f"cannot connect to the Ray cluster at {address}: "
                         f"{type(error).__name__}") from None


def run_job_in_worker(config: JobConfig) -> dict:
    """:func:`run_job` in a fresh worker process: 64-bit floats on first, as the CLI does."""
    from valuewalk.core.precision import enable_x64

    enable_x64()
    return run_job(config)


def job_directory(out_dir: str, method: str, trajectories: int, split: int) -> str:
    return os.path.join(out_dir, f"{method}_n{trajectories}_split{split}")


def sweep(base: JobConfig, methods: list[str], trajectories: list[int], splits: int,
          ray_address: str | None = None, max_workers: int = 1) -> list[dict]:
    """Run every job not yet finished, then collect ``results.csv`` and the figures.

    Jobs run in ``max_workers`` local processes (default one: NUTS already uses both cores of
    the machines this was written on), or as Ray tasks on the cluster at ``ray_address``.
    """
    from valuewalk.data.transitions import load_transitions, paper_splits

    _, split_episodes = paper_splits(load_transitions(base.demos_path, base.env_id),
                                     base.held_out)
    if splits > len(split_episodes):
        raise InputError(f"splits must be at most {len(split_episodes)}, got {splits}",
                         field="splits")
    shortest = min(len(episodes) for episodes in split_episodes[:splits])
    if max(trajectories) > shortest:
        raise InputError(f"trajectories up to {max(trajectories)}, but the shortest split has "
                         f"only {shortest}", field="trajectories")
    jobs = []  # split-major, so that a sweep stopped early leaves whole splits
    for split in range(splits):
        for count in trajectories:
            for method in methods:
                directory = job_directory(base.out_dir, method, count, split)
                if not os.path.exists(os.path.join(directory, "metrics.json")):
                    jobs.append(dataclasses.replace(base, method=method, trajectories=count,
                                                    split=split, out_dir=directory))
    print(f"{len(jobs)} job(s) to run, "
          f"{len(methods) * len(trajectories) * splits - len(jobs)} already finished")
    if ray_address is not None and jobs:
        try:
            import ray
        except ImportError:
            raise InputError("ray_address needs Ray: pip install -e \".[ray]\" from a checkout "
                             "of valuewalk") from None
        _check_reachable(ray_address)
        try:
            ray.init(address=ray_address, logging_level="ERROR", log_to_driver=False)
        except (ConnectionError, RuntimeError, ValueError) as error:
            raise InputError(f"cannot connect to the Ray cluster at {ray_address}: "
                             f"{str(error).splitlines()[0]}") from None
        try:
            remote = ray.remote(run_job_in_worker)
            ray.get([remote.remote(job) for job in jobs])
        finally:
            ray.shutdown()
    elif max_workers > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers) as pool:
            list(pool.map(run_job_in_worker, jobs))
    else:
        for job in jobs:
            print(f"running {job.out_dir}", flush=True)
            run_job(job)
    return collect(base.out_dir)


def collect(out_dir: str) -> list[dict]:
    """Read every ``metrics.json`` under ``out_dir`` into ``results.csv``; draw the figures."""
    import pandas as pd

    from valuewalk.continuous.plots import control_figures

    rows = []
    for name in sorted(os.listdir(out_dir)):
        path = os.path.join(out_dir, name, "metrics.json")
        if os.path.exists(path):
            with open(path) as handle:
                rows.append(json.load(handle))
    if not rows:
        raise InputError(f"no finished job under {out_dir}")
    table = pd.DataFrame(rows)
    for column in ("test_log_likelihood_ci", "predictive_entropy_ci"):
        table[f"{column}_low"] = [v[0] for v in table[column]]
        table[f"{column}_high"] = [v[1] for v in table[column]]
    table = table.drop(columns=["test_log_likelihood_ci", "predictive_entropy_ci"])
    path = os.path.join(out_dir, "results.csv")
    with replacing(path) as temporary:  # two sweeps into one directory: no torn file
        table.to_csv(temporary, index=False)
    random_returns = {env_id: random_policy_return(env_id) for env_id in table["env_id"].unique()}
    control_figures(table, out_dir, random_returns)
    return rows


def random_policy_return(env_id: str, episodes: int = 100, seed: int = 0) -> float:
    """Mean return of uniformly random actions (the figures' lower reference line)."""
    from valuewalk.continuous.apprentice import evaluate_policy
    from valuewalk.continuous.environments import make_env

    rng = np.random.default_rng(seed)
    env = make_env(env_id)
    space = env.action_space
    env.close()
    if hasattr(space, "n"):
        policy = lambda obs: rng.integers(space.n, size=len(obs))  # noqa: E731
    else:
        policy = lambda obs: rng.uniform(space.low, space.high, (len(obs), len(space.low)))  # noqa: E731
    return float(evaluate_policy(env_id, policy, episodes, seed, progress=False).mean())

"""The driver and the NUTS kernel: a Gaussian check, the per-draw correction, the dense mass
matrix, checkpoints, resume and the lock."""

import dataclasses
import multiprocessing
import os
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from valuewalk.core import resume
from valuewalk.core.checkpoints import held_lock
from valuewalk.core.driver import ChainConfig, convergence_of, run_chains
from valuewalk.core.errors import InputError, ValueWalkWarning
from valuewalk.core.kernels import KERNELS, Kernel, Tuning, build_kernel
from valuewalk.core.kernels.nuts import NUTSConfig
from valuewalk.core.schedule import Schedule

SCALES = jnp.array([1.0, 3.0, 0.3])


def gaussian(x):
    return -0.5 * jnp.sum((x / SCALES) ** 2)


def config(**kwargs):
    base = dict(num_chains=2, num_warmup=200, num_samples=300, seed=0, progress=False,
                chunk_size=100)
    base.update(kwargs)
    return ChainConfig(**base)


def nuts(logdensity_fn=gaussian, **kwargs):
    return build_kernel("nuts", logdensity_fn, NUTSConfig(**kwargs))


def test_gaussian_moments_within_monte_carlo_error():
    run = run_chains(nuts(), np.zeros((2, 3)), config(num_samples=1500))
    draws = run.draws["position"].reshape(-1, 3)
    # sd / sqrt(n) with a generous ESS discount of 2 for NUTS autocorrelation
    mcse = np.asarray(SCALES) / np.sqrt(draws.shape[0] / 2)
    assert np.all(np.abs(draws.mean(0)) < 4 * mcse)
    assert np.all(np.abs(draws.std(0) / np.asarray(SCALES) - 1) < 0.1)
    assert run.draws["diverging"].sum() == 0
    assert set(run.draws) == {"position", "diverging", "tree_depth", "n_steps", "acceptance_rate",
                              "energy", "lp", "correction_accepted", "step_size",
                              "truncated_drift", "boundaries"}
    assert not run.draws["boundaries"].any()  # a smooth kernel crosses no cell boundary


def test_dense_mass_matrix_adapts_to_a_correlated_gaussian():
    """A correlated Gaussian: the dense inverse mass matrix approaches the covariance."""
    covariance = np.array([[1.0, 0.9], [0.9, 1.0]])
    precision = jnp.asarray(np.linalg.inv(covariance))
    run = run_chains(nuts(lambda x: -0.5 * x @ precision @ x, dense_mass=True),
                     np.zeros((2, 2)), config(num_warmup=500, num_samples=1000))
    assert run.parameters.inverse_mass_matrix.shape == (2, 2, 2)
    np.testing.assert_allclose(run.parameters.inverse_mass_matrix[0], covariance, atol=0.35)
    draws = run.draws["position"].reshape(-1, 2)
    assert abs(np.corrcoef(draws.T)[0, 1] - 0.9) < 0.05


def test_metropolis_correction_targets_guide_times_correction():
    """NUTS on N(0, 1) corrected by a tilt exp(x) must sample N(1, 1)."""
    kernel = build_kernel("nuts", lambda x: -0.5 * jnp.sum((x - 1) ** 2), NUTSConfig(),
                          guide_logdensity_fn=lambda x: -0.5 * jnp.sum(x**2),
                          log_correction_fn=lambda x: jnp.sum(x))
    run = run_chains(kernel, np.zeros((2, 1)), config(num_samples=3000))
    draws = run.draws["position"].ravel()
    assert abs(draws.mean() - 1.0) < 0.12
    assert abs(draws.std() - 1.0) < 0.1
    assert 0.2 < run.draws["correction_accepted"].mean() < 0.95


def test_negative_control_a_wrong_correction_misses_the_target():
    """The same per-draw correction code with the tilt's sign flipped (exp(-x): N(-1, 1)) must
    fail the mean-1 check above, while its moves are still accepted and rejected by it."""
    kernel = build_kernel("nuts", lambda x: -0.5 * jnp.sum((x - 1) ** 2), NUTSConfig(),
                          guide_logdensity_fn=lambda x: -0.5 * jnp.sum(x**2),
                          log_correction_fn=lambda x: -jnp.sum(x))
    run = run_chains(kernel, np.zeros((2, 1)), config(num_samples=3000))
    assert abs(run.draws["position"].mean() - 1.0) > 1.5
    assert 0.2 < run.draws["correction_accepted"].mean() < 0.95


def test_the_warmup_runs_the_sampling_step_and_tunes_as_the_fused_iterations(monkeypatch):
    """NUTS's tuning comes in two parts, so the warmup runs the draws' own compiled step
    between ``parameters`` and ``adapt``; its tuned parameters and draws are those of the
    fused ``Tuning.step`` iterations (the same keys; equal to rounding, as the programs
    differ). Negative control: the fused path runs where the parts are removed."""
    from valuewalk.core import warmup

    kernel = nuts()
    assert kernel.tuning(10).adapt is not None
    fused_bodies = []
    fused_body = warmup._tuning_chunk_body

    def counted(*args):
        fused_bodies.append(1)
        return fused_body(*args)

    monkeypatch.setattr(warmup, "_tuning_chunk_body", counted)
    chains = config(num_warmup=30, num_samples=20, chunk_size=20)
    two_parts = run_chains(kernel, np.zeros((2, 3)), chains)
    assert not fused_bodies
    fused = run_chains(kernel._replace(tuning=lambda n: kernel.tuning(n)._replace(
        parameters=None, adapt=None)), np.zeros((2, 3)), chains)
    assert fused_bodies  # the negative control took the other path
    np.testing.assert_allclose(two_parts.parameters.step_size, fused.parameters.step_size,
                               rtol=1e-9)
    np.testing.assert_allclose(two_parts.draws["position"], fused.draws["position"],
                               rtol=1e-6, atol=1e-9)


def test_draws_do_not_depend_on_the_chunk_size():
    first = run_chains(nuts(), np.zeros((2, 3)), config(num_warmup=0, num_samples=30,
                                                        chunk_size=7))
    second = run_chains(nuts(), np.zeros((2, 3)), config(num_warmup=0, num_samples=30,
                                                         chunk_size=30))
    np.testing.assert_array_equal(first.draws["position"], second.draws["position"])


def _interrupt_after_two_warmup_checkpoints(monkeypatch, checkpoint, chain_config):
    """Run NUTS on the Gaussian into ``checkpoint`` and raise KeyboardInterrupt right after its
    second warmup checkpoint; returns ``warmup_done`` of each checkpoint written. The chunks
    are the configured ones whatever the machine's speed (a slow first chunk would otherwise
    cut the second to its ``chunk_seconds`` of work)."""
    saves = []
    save = resume.save_checkpoint

    def save_then_stop(path, key, **arrays):
        save(path, key, **arrays)
        saves.append(int(arrays["warmup_done"]))
        if len(saves) == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(resume, "save_checkpoint", save_then_stop)
    with pytest.raises(KeyboardInterrupt):
        run_chains(nuts(), np.zeros((2, 3)), chain_config, checkpoint_path=checkpoint,
                   schedule=Schedule(chunk_seconds=1e9))
    monkeypatch.setattr(resume, "save_checkpoint", save)
    return saves


def test_an_interrupted_warmup_resumes_to_the_same_draws(tmp_path, monkeypatch, caplog):
    """Killed after its second checkpointed warmup chunk (the first, of 10 iterations, measures
    the rate; the second has 100), a run resumes the window adaptation from there and ends with
    the draws of a run that was not interrupted, and says where it resumed."""
    import logging

    straight = run_chains(nuts(), np.zeros((2, 3)), config(num_samples=50))
    checkpoint = tmp_path / "ckpt.npz"
    saves = _interrupt_after_two_warmup_checkpoints(monkeypatch, checkpoint, config(num_samples=50))
    assert saves == [10, 110]
    with np.load(checkpoint) as data:
        assert str(data["phase"]) == "warmup" and int(data["warmup_done"]) == 110
    with caplog.at_level(logging.INFO, logger="valuewalk"):
        resumed = run_chains(nuts(), np.zeros((2, 3)), config(num_samples=50),
                             checkpoint_path=checkpoint)
    assert "resuming from the checkpoint" in caplog.text
    assert "warmup iteration 110 of 200" in caplog.text
    np.testing.assert_array_equal(resumed.parameters.step_size, straight.parameters.step_size)
    for name in ("position", "tree_depth", "lp"):
        np.testing.assert_array_equal(resumed.draws[name], straight.draws[name])
    # the interrupted invocation's warmup seconds are counted, and said to be earlier ones
    with np.load(checkpoint) as data:
        assert int(data["warmup_done"]) == 200  # the sampling-phase checkpoint keeps it
    assert straight.resumed_seconds == 0 and straight.warmup_done == 200
    assert 0 < resumed.resumed_seconds < resumed.warmup_seconds
    assert resumed.warmup_done == 200


def test_resume_gives_the_same_draws(tmp_path, caplog):
    import logging

    straight = run_chains(nuts(), np.zeros((2, 3)), config(num_samples=250))
    checkpoint = tmp_path / "not" / "yet" / "ckpt.npz"  # its folders are made
    first = run_chains(nuts(), np.zeros((2, 3)), config(num_samples=100),
                       checkpoint_path=checkpoint)
    assert checkpoint.exists()
    assert "resuming" not in caplog.text
    with caplog.at_level(logging.INFO, logger="valuewalk"):
        resumed = run_chains(nuts(), np.zeros((2, 3)), config(num_samples=250),
                             checkpoint_path=checkpoint)
    assert f"resuming from the checkpoint {checkpoint}: 100 draws a chain" in caplog.text
    np.testing.assert_array_equal(first.draws["position"], straight.draws["position"][:, :100])
    for name in ("position", "tree_depth", "lp"):
        np.testing.assert_array_equal(resumed.draws[name], straight.draws[name])
    # resumed in its sampling phase: all of the first invocation's seconds were earlier ones
    assert resumed.resumed_seconds == pytest.approx(first.warmup_seconds
                                                    + first.sampling_seconds)
    assert resumed.warmup_done == first.warmup_done == 200


def _spend_checkpointed_seconds(checkpoint, field, seconds):
    """Rewrite ``checkpoint`` as if the invocations before had spent ``seconds`` more in
    ``field`` (``warmup_seconds`` or ``sampling_seconds``)."""
    with np.load(checkpoint) as data:
        arrays = {name: data[name] for name in data.files}
    key = str(arrays.pop("checkpoint_key"))
    arrays[field] = np.asarray(float(arrays[field]) + seconds)
    resume.save_checkpoint(checkpoint, key, **arrays)


def test_a_resumed_run_has_what_its_checkpoint_leaves_of_the_budget(tmp_path):
    """The budget is the run's over its invocations. Resumed from a checkpoint that has spent an
    hour, a run with a 30-second budget and a target it cannot reach draws nothing more (the
    budget counted afresh would draw for 30 s); with 3 s of the budget left (96 draws' time),
    the same resume draws on for about that, and stops."""
    checkpoint = tmp_path / "ckpt.npz"
    clock = StepClock()
    first = run_chains(slow_kernel(clock), np.zeros((2, 3)),
                       config(num_warmup=50, num_samples=20), checkpoint_path=checkpoint,
                       schedule=on(clock))
    assert first.warmup_seconds + first.sampling_seconds == 70 / 32
    spent = checkpoint.with_name("spent.npz")
    spent.write_bytes(checkpoint.read_bytes())
    _spend_checkpointed_seconds(spent, "sampling_seconds", 3600.0)
    unreachable = config(num_warmup=50, num_samples=20, target_ess=1e9, max_minutes=0.5)
    resumed = run_chains(slow_kernel(clock), np.zeros((2, 3)), unreachable,
                         checkpoint_path=spent, schedule=on(clock))
    np.testing.assert_array_equal(resumed.draws["position"], first.draws["position"])
    assert resumed.resumed_seconds > 3600
    assert not resumed.convergence.converged
    left = config(num_warmup=50, num_samples=20, target_ess=1e9,
                  max_minutes=(70 / 32 + 3) / 60)
    start = clock.now
    more = run_chains(slow_kernel(clock), np.zeros((2, 3)), left, checkpoint_path=checkpoint,
                      schedule=on(clock))
    drawn = more.draws["position"].shape[1] - 20
    assert 95 <= drawn <= 97, drawn
    assert abs(clock.now - start - drawn / 32) < 1e-12
    np.testing.assert_array_equal(more.draws["position"][:, :20], first.draws["position"])


def test_a_resumed_warmup_past_its_budget_stops_where_it_was(tmp_path, monkeypatch):
    """Interrupted in its warmup after 110 iterations, with the checkpoint saying the budget is
    spent: the resumed warmup stops there (with the warning) and keeps its tuning."""
    checkpoint = tmp_path / "ckpt.npz"
    assert _interrupt_after_two_warmup_checkpoints(monkeypatch, checkpoint,
                                                   config(num_samples=10)) == [10, 110]
    _spend_checkpointed_seconds(checkpoint, "warmup_seconds", 3600.0)
    with pytest.warns(ValueWalkWarning, match="after 110 of 200"):
        resumed = run_chains(nuts(), np.zeros((2, 3)), config(num_samples=10, max_minutes=1),
                             checkpoint_path=checkpoint)
    assert resumed.warmup_done == 110
    assert resumed.draws["position"].shape[1] == 10  # one chunk of draws at least


def test_an_unreadable_checkpoint_is_set_aside_and_the_run_starts_afresh(tmp_path):
    """A checkpoint cut to half its bytes (a full disk), a file of another kind, or an archive
    without the checkpoint's arrays: one warning each, the file kept as ``.corrupt``, and the
    draws of a fresh run."""
    chains = config(num_warmup=50, num_samples=40)
    fresh = run_chains(nuts(), np.zeros((2, 3)), chains)
    checkpoint = tmp_path / "ckpt.npz"
    run_chains(nuts(), np.zeros((2, 3)), chains, checkpoint_path=checkpoint)
    written = checkpoint.read_bytes()
    for damage in ("truncated", "not an npz", "no key"):
        if damage == "truncated":
            checkpoint.write_bytes(written[:len(written) // 2])
        elif damage == "not an npz":
            checkpoint.write_text("position,lp\n1,2\n")
        else:
            np.savez(checkpoint, draws=np.zeros(3))
        damaged = checkpoint.read_bytes()
        with pytest.warns(ValueWalkWarning, match="cannot be read .*set aside as .*corrupt"
                          ) as seen:
            rerun = run_chains(nuts(), np.zeros((2, 3)), chains, checkpoint_path=checkpoint)
        assert len([w for w in seen if issubclass(w.category, ValueWalkWarning)]) == 1, damage
        assert (tmp_path / "ckpt.npz.corrupt").read_bytes() == damaged
        for name in ("position", "lp"):
            np.testing.assert_array_equal(rerun.draws[name], fresh.draws[name])
        assert checkpoint.exists()  # the rerun's own checkpoint


def test_checkpoints_are_written_atomically(tmp_path, monkeypatch):
    """A write that fails halfway leaves the previous checkpoint whole and no partial file."""
    checkpoint = tmp_path / "ckpt.npz"
    resume.save_checkpoint(checkpoint, "key", x=np.arange(3))
    before = checkpoint.read_bytes()

    def fail(handle, **arrays):
        handle.write(b"PK half an archive")
        raise OSError("No space left on device")

    monkeypatch.setattr(np, "savez", fail)
    with pytest.raises(OSError, match="No space"):
        resume.save_checkpoint(checkpoint, "key", x=np.arange(5))
    assert checkpoint.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt.npz"]


@pytest.mark.parametrize("change", [
    dict(chains=dict(seed=5)),
    dict(chains=dict(num_warmup=5)),
    dict(nuts=dict(dense_mass=True)),
    dict(nuts=dict(target_acceptance_rate=0.9)),
    dict(nuts=dict(max_tree_depth=5)),
    dict(fingerprint="alpha=3"),
])
def test_checkpoint_of_other_settings_is_refused(tmp_path, change):
    checkpoint = tmp_path / "ckpt.npz"
    run_chains(nuts(), np.zeros((2, 3)), config(num_warmup=0, num_samples=2),
               checkpoint_path=checkpoint, fingerprint="alpha=1")
    with pytest.raises(InputError, match="other settings"):
        run_chains(nuts(**change.get("nuts", {})), np.zeros((2, 3)),
                   config(**{"num_warmup": 0, "num_samples": 2, **change.get("chains", {})}),
                   checkpoint_path=checkpoint, fingerprint=change.get("fingerprint", "alpha=1"))


def _hold(path, ready, release):
    with held_lock(path):
        ready.set()
        release.wait(30)


def test_second_run_on_a_held_checkpoint_is_refused_and_the_first_keeps_going(tmp_path):
    checkpoint = tmp_path / "ckpt.npz"
    context = multiprocessing.get_context("spawn")
    ready, release = context.Event(), context.Event()
    holder = context.Process(target=_hold, args=(str(checkpoint), ready, release))
    holder.start()
    try:
        assert ready.wait(60)
        with pytest.raises(InputError, match="another run"):
            run_chains(nuts(), np.zeros((2, 3)), config(num_warmup=0, num_samples=2),
                       checkpoint_path=checkpoint)
        assert os.path.exists(f"{checkpoint}.lock")  # the holder's lock is left alone
    finally:
        release.set()
        holder.join(30)
    assert not os.path.exists(f"{checkpoint}.lock")
    run_chains(nuts(), np.zeros((2, 3)), config(num_warmup=0, num_samples=2),
               checkpoint_path=checkpoint)


def test_a_lock_left_by_a_killed_run_is_taken_over(tmp_path):
    checkpoint = tmp_path / "ckpt.npz"
    context = multiprocessing.get_context("spawn")
    dead = context.Process(target=time.sleep, args=(0,))
    dead.start()
    dead.join()
    with open(f"{checkpoint}.lock", "w") as handle:
        handle.write(str(dead.pid))
    run_chains(nuts(), np.zeros((2, 3)), config(num_warmup=0, num_samples=2),
               checkpoint_path=checkpoint)
    assert not os.path.exists(f"{checkpoint}.lock")


def test_drawing_to_a_target_ess_stops_there_with_the_draws_of_a_fixed_run():
    rule = config(num_warmup=100, num_samples=50, chunk_size=50, target_ess=1500)
    run = run_chains(nuts(), np.zeros((2, 3)), rule)
    drawn = run.draws["position"].shape[1]
    assert run.convergence.converged and run.convergence.min_ess >= 1500
    assert drawn > 50 and drawn % 50 == 0
    fixed = run_chains(nuts(), np.zeros((2, 3)), config(num_warmup=100, num_samples=drawn))
    np.testing.assert_array_equal(run.draws["position"], fixed.draws["position"])
    # It stopped at the first chunk that meets the rule.
    assert not convergence_of(run.draws["position"][:, :drawn - 50], rule).converged


def test_chains_in_different_modes_are_reported_as_not_converged():
    """Two modes 20 sd apart; each chain starts in its own and cannot cross. At the time budget
    the run stops, and the rule says: not converged (R-hat far above 1)."""

    def two_modes(x):
        return jnp.logaddexp(-0.5 * jnp.sum((x - 10) ** 2), -0.5 * jnp.sum((x + 10) ** 2))

    start = np.array([[10.0, 10.0], [-10.0, -10.0]])
    run = run_chains(nuts(two_modes), start, config(num_warmup=100, num_samples=100,
                                                    target_ess=200, max_minutes=0.05))
    assert not run.convergence.converged and run.convergence.max_rhat > 1.5
    assert run.convergence.min_ess > 0


@pytest.mark.parametrize("name", sorted(KERNELS))
def test_each_registered_kernel_builds_from_its_config_and_draws(name):
    """A registry entry is a config class of that name: built from an instance of that class,
    the kernel carries the entry's name and settings, and the driver runs it."""
    settings = KERNELS[name]()
    assert settings.name == name
    kernel = build_kernel(name, gaussian, settings)
    assert kernel.name == name
    assert kernel.settings.items() >= dataclasses.asdict(settings).items()
    run = run_chains(kernel, np.zeros((2, 3)), config(num_warmup=20, num_samples=20))
    positions = run.draws["position"]
    assert positions.shape == (2, 20, 3) and np.all(np.isfinite(positions))
    assert np.ptp(positions, axis=1).min() > 0  # every chain moved in every coordinate


def test_unknown_kernel_names_are_refused():
    with pytest.raises(InputError, match="unknown sampler"):
        build_kernel("no-such-sampler", gaussian)


def test_chain_config_rejects_bad_values():
    with pytest.raises(InputError, match="chains must be at least 1"):
        ChainConfig(num_chains=0)
    with pytest.raises(InputError, match="warmup"):
        dataclasses.replace(ChainConfig(), num_warmup=-1)


class SlowInfo(NamedTuple):
    lp: jax.Array


class StepClock:
    """A clock that stands still except at a kernel step, which advances it by the step's
    seconds (a host callback, run once for the vmapped chains): a budget test reads this
    instead of wall time, so it neither sleeps nor bounds the seconds it took, and its chunk
    sizes are exact (1/32 s a draw, exact in binary)."""

    def __init__(self):
        self.now = 0.0

    def __call__(self) -> float:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += seconds


def slow_kernel(clock: StepClock, seconds_per_step: float = 1 / 32):
    """A random walk without a tuning warmup (PolicyWalk's shape) whose every step takes
    ``seconds_per_step`` on ``clock``."""

    def slow_step(rng_key, state, parameters):
        jax.debug.callback(lambda: clock.advance(seconds_per_step))
        return state + jax.random.normal(rng_key, state.shape), SlowInfo(gaussian(state))

    return Kernel(name="slow", settings={}, init=lambda position, rng_key=None: position,
                  step=slow_step, position=lambda state: state, warmup=None,
                  default_parameters=lambda position: jnp.zeros(()))


def slow_tuning_kernel(clock: StepClock, seconds_per_step: float = 1 / 32):
    """``slow_kernel`` with a tuning warmup whose parameter counts its iterations."""
    walk = slow_kernel(clock, seconds_per_step)

    def step(rng_key, state, index):
        position, count = state
        return walk.step(rng_key, position, None)[0], count + 1

    return walk._replace(name="slow-tuning", tuning=lambda num_steps: Tuning(
        init=lambda position: (position, jnp.zeros((), jnp.int32)), step=step,
        final=lambda state: (state[0], state[1].astype(float))))


def on(clock: StepClock, **settings) -> Schedule:
    return Schedule(clock=clock, **settings)


@pytest.mark.parametrize("tuned", [False, True], ids=["burn-in", "tuning"])
def test_budget_ends_a_long_warmup_between_chunks(tuned):
    """A budget of 1/16 s and warmup chunks of 10 iterations (10/32 s): the budget stops the
    warmup (a burn-in, or a tuning warmup) after its first chunk, with a warning, instead of
    after all 1,000 iterations; the draws still come (one chunk); a tuning warmup keeps what
    it has tuned."""
    clock = StepClock()
    kernel = slow_tuning_kernel(clock) if tuned else slow_kernel(clock)
    with pytest.warns(ValueWalkWarning, match="warmup after 10 of 1000"):
        run = run_chains(kernel, np.zeros((2, 3)),
                         config(num_warmup=1000, num_samples=10, chunk_size=10,
                                max_minutes=1 / 960), schedule=on(clock))
    assert run.draws["position"].shape == (2, 10, 3)
    assert run.warmup_done == 10
    assert clock.now == 20 / 32  # 10 warmup iterations and 10 draws, nothing more
    assert run.warmup_seconds == 10 / 32 and run.sampling_seconds == 10 / 32
    if tuned:  # the parameters final() gives after the 10 iterations run
        np.testing.assert_array_equal(run.parameters, [10.0, 10.0])


def test_slow_draws_come_in_chunks_of_about_chunk_seconds(tmp_path, monkeypatch):
    """Without a budget too: once the rate is known, a chunk is cut to ``chunk_seconds`` of
    work (here 20/32 s: 20 draws), so checkpoints keep coming on a slow target; the draws are
    those of a run in whole chunks."""
    saves = []
    save = resume.save_checkpoint

    def counting_save(path, key, **arrays):
        saves.append(int(arrays["num_done"]))
        save(path, key, **arrays)

    monkeypatch.setattr(resume, "save_checkpoint", counting_save)
    clock = StepClock()
    run = run_chains(slow_kernel(clock), np.zeros((2, 3)), config(num_warmup=0, num_samples=100),
                     checkpoint_path=tmp_path / "ckpt.npz",
                     schedule=on(clock, chunk_seconds=20 / 32))
    # a probe of a tenth of a chunk, then 20 draws a chunk, and the last save at the end
    assert saves == [10, 30, 50, 70, 90, 100, 100], saves
    whole = run_chains(slow_kernel(clock), np.zeros((2, 3)),
                       config(num_warmup=0, num_samples=100), schedule=on(clock,
                                                                          chunk_seconds=1e9))
    np.testing.assert_array_equal(run.draws["position"], whole.draws["position"])


def test_budget_cuts_a_chunk_to_the_draws_that_fit():
    """100-draw chunks (100/32 s each) under a budget of 240 draws' time (7.5 s): the probe
    (10 draws) measures the rate, two whole chunks follow, and the last is cut to the 30 draws
    that fit, so the run ends at its budget rather than up to a whole chunk past it."""
    clock = StepClock()
    run = run_chains(slow_kernel(clock), np.zeros((2, 3)),
                     config(num_warmup=0, num_samples=100_000, chunk_size=100,
                            max_minutes=7.5 / 60), schedule=on(clock))
    assert run.draws["position"].shape[1] == 240
    assert clock.now == 7.5


def test_budget_measures_the_rate_on_a_short_first_chunk():
    """A budget shorter than the first chunk's time: the first chunk is a tenth of a chunk
    (100 of 1,000 draws), so the run stops after it instead of after a whole chunk."""
    clock = StepClock()
    run = run_chains(slow_kernel(clock), np.zeros((2, 3)),
                     config(num_warmup=0, num_samples=1000, chunk_size=1000,
                            max_minutes=1.5 / 60), schedule=on(clock))
    assert run.draws["position"].shape[1] == 100
    assert clock.now == 100 / 32


def test_the_schedule_does_not_change_the_draws():
    """The same run timed by the wall clock and by a step clock, in chunks cut differently by
    their budgets, gives the same draws."""
    clock = StepClock()
    timed = run_chains(slow_kernel(clock), np.zeros((2, 3)),
                       config(num_warmup=30, num_samples=60, chunk_size=25),
                       schedule=on(clock, chunk_seconds=7 / 32))
    wall = run_chains(slow_kernel(StepClock()), np.zeros((2, 3)),
                      config(num_warmup=30, num_samples=60, chunk_size=25))
    np.testing.assert_array_equal(timed.draws["position"], wall.draws["position"])


def test_a_new_option_at_its_default_keeps_checkpoint_keys():
    """A dataclass counts in a checkpoint key by its fields that differ from their defaults:
    adding an option (at its default) keeps old checkpoints resumable; setting it changes the
    key."""
    import dataclasses

    from valuewalk.core.checkpoints import digest

    @dataclasses.dataclass(frozen=True)
    class Before:
        alpha: float = 1.0

    @dataclasses.dataclass(frozen=True)
    class After:
        alpha: float = 1.0
        sharpness: float | None = None

    Before.__name__ = After.__name__ = "Config"
    assert digest(Before(alpha=2.0)) == digest(After(alpha=2.0))
    assert digest(After(alpha=2.0, sharpness=5.0)) != digest(After(alpha=2.0))
    assert digest(After(alpha=3.0)) != digest(After(alpha=2.0))

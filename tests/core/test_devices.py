"""Chains split over several CPU devices (valuewalk.core.devices and the driver): the same draws
as on one device, and the device-count flag."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

from valuewalk.core import devices

# Run in a fresh process: the device count is fixed when JAX's backend starts.
SCRIPT = textwrap.dedent("""
    import json
    import sys
    import jax
    import jax.numpy as jnp
    import numpy as np
    import valuewalk as vw
    from valuewalk.core import devices, driver
    from valuewalk.core.driver import run_chains
    from valuewalk.core.kernels import build_kernel

    vw.enable_x64()
    assert jax.local_device_count() == 2

    def logdensity(x):  # a correlated Gaussian with a non-Gaussian tail
        return -0.5 * jnp.sum(x**2) - 0.1 * jnp.sum(x[:-1] * x[1:]) - 0.05 * jnp.sum(x**4)

    initial = np.random.default_rng(0).normal(size=(4, 3))
    config = vw.ChainConfig(num_chains=4, num_warmup=30, num_samples=30, seed=3,
                            progress=False)
    chain_map = sys.argv[1]
    kernel = build_kernel("nuts", logdensity)._replace(chain_map=chain_map)
    split = run_chains(kernel, initial, config)
    driver.chain_devices = lambda *args: jax.local_devices()[:1]
    single = run_chains(kernel, initial, config)
    driver.chain_devices = devices.chain_devices
    found = {chain_map: dict(
        devices=[split.num_devices, single.num_devices],
        gap=float(np.max(np.abs(split.draws["position"] - single.draws["position"]))),
        moved=float(np.std(split.draws["position"])))}
    # a checkpointed run extended on two devices resumes where it stopped (the sequential
    # chain map's run only: make test-slow)
    if chain_map == "sequential":
        import dataclasses, os, tempfile
        with tempfile.TemporaryDirectory() as folder:
            path = os.path.join(folder, "run.ckpt.npz")
            short = run_chains(kernel, initial, dataclasses.replace(config, num_samples=15),
                               checkpoint_path=path)
            longer = run_chains(kernel, initial, config, checkpoint_path=path)
        found["resumed"] = dict(
            devices=[short.num_devices, longer.num_devices],
            gap=float(np.max(np.abs(longer.draws["position"][:, :15]
                                    - short.draws["position"]))),
            moved=float(np.std(longer.draws["position"])),
            draws=int(longer.draws["position"].shape[1]))
    print(json.dumps(found))
""")


# make test-slow: the sequential chain map and the resumed run on two devices (the vmapped chain
# map, the default, stays in make test; the resume on one device: test_driver.py)
@pytest.mark.parametrize("chain_map", ["vmap", pytest.param("sequential", marks=pytest.mark.slow)])
def test_chains_split_over_two_devices_give_the_draws_of_one(chain_map):
    others = [flag for flag in os.environ.get("XLA_FLAGS", "").split()
              if not flag.startswith(devices.DEVICE_COUNT_FLAG)]  # the suite's (conftest)
    environment = {**os.environ, "XLA_FLAGS": " ".join([f"{devices.DEVICE_COUNT_FLAG}=2",
                                                         *others]),
                   "JAX_PLATFORMS": "cpu", devices.SPLIT_VMAPPED_VARIABLE: "1"}
    done = subprocess.run([sys.executable, "-c", SCRIPT, chain_map], capture_output=True,
                          text=True,
                          env=environment, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    found = json.loads(done.stdout.strip().splitlines()[-1])
    if chain_map == "sequential":
        resumed = found.pop("resumed")
        assert resumed["devices"] == [2, 2] and resumed["draws"] == 30
        assert resumed["gap"] == 0.0  # the first 15 draws come from the checkpoint
    for chain_map, result in found.items():
        assert result["devices"] == [2, 1], chain_map
        assert result["moved"] > 0.3, chain_map  # the chains did move
    # The programs compile for 2 chains a device instead of 4, so their last bits may differ
    # (they do on the gridworld targets), and HMC magnifies rounding over a run; over 60
    # iterations it stays far below the draws' spread.
    for chain_map, result in found.items():
        assert result["gap"] < 1e-6, chain_map


def test_the_device_count_flag_is_set_once_and_a_users_own_wins(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_enable_fast_math=false")
    assert devices.set_host_device_count(2)
    assert os.environ["XLA_FLAGS"] == (
        f"--xla_cpu_enable_fast_math=false {devices.DEVICE_COUNT_FLAG}=2")
    monkeypatch.setenv("XLA_FLAGS", f"{devices.DEVICE_COUNT_FLAG}=3")
    assert not devices.set_host_device_count(2)
    assert os.environ["XLA_FLAGS"] == f"{devices.DEVICE_COUNT_FLAG}=3"
    monkeypatch.delenv("XLA_FLAGS")
    assert devices.set_host_device_count(1)
    assert os.environ["XLA_FLAGS"] == f"{devices.DEVICE_COUNT_FLAG}=1"
    with pytest.raises(ValueError, match="at least 1"):
        devices.set_host_device_count(0)


@pytest.mark.parametrize("num_chains, expected", [(4, 2), (3, 1), (6, 2), (1, 1)])
def test_chains_go_to_as_many_devices_as_divide_them(monkeypatch, num_chains, expected):
    import jax

    monkeypatch.setattr(jax, "local_devices", lambda: ["cpu:0", "cpu:1"])
    monkeypatch.delenv(devices.SPLIT_VMAPPED_VARIABLE, raising=False)
    assert devices.chain_devices(num_chains) == ["cpu:0", "cpu:1"][:expected]
    # vmapped chains stay on one device unless asked (by the caller or the variable)
    assert devices.chain_devices(num_chains, "vmap") == ["cpu:0"]
    assert devices.chain_devices(num_chains, "vmap", split_vmapped=True) == \
        ["cpu:0", "cpu:1"][:expected]
    monkeypatch.setenv(devices.SPLIT_VMAPPED_VARIABLE, "1")
    assert devices.chain_devices(num_chains, "vmap") == ["cpu:0", "cpu:1"][:expected]
    monkeypatch.setenv(devices.SPLIT_VMAPPED_VARIABLE, "0")
    assert devices.chain_devices(num_chains, "vmap", split_vmapped=True) == ["cpu:0"]
    assert devices.chain_devices(num_chains) == ["cpu:0", "cpu:1"][:expected]  # sequential

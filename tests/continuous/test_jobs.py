"""Sweeps: a real local Ray head on 127.0.0.1 runs a two-job sweep through ``--ray-address``."""

import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile

import pytest

from valuewalk.cli import main


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture
def ray_head(monkeypatch):
    """Start a Ray head on 127.0.0.1 (its own temp dir and a fresh auth token, which this
    process uses too), yield its address, stop it."""
    ray_cli = os.path.join(os.path.dirname(sys.executable), "ray")
    port = _free_port()
    temp_dir = tempfile.mkdtemp(prefix="vwray")  # short: Ray's socket paths are length-limited
    for name, value in (("RAY_AUTH_MODE", "token"), ("RAY_AUTH_TOKEN", secrets.token_hex(32)),
                        ("RAY_USAGE_STATS_ENABLED", "0")):
        monkeypatch.setenv(name, value)
    env = dict(os.environ)
    started = subprocess.run(
        [ray_cli, "start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}",
         "--num-cpus=2", "--include-dashboard=false", "--disable-usage-stats",
         f"--temp-dir={temp_dir}"], capture_output=True, text=True, env=env, timeout=180)
    assert started.returncode == 0, started.stderr[-2000:]
    try:
        yield f"127.0.0.1:{port}"
    finally:
        subprocess.run([ray_cli, "stop", "--force"], capture_output=True, env=env, timeout=120)
        shutil.rmtree(temp_dir, ignore_errors=True)


def test_sweep_on_a_local_ray_cluster_runs_both_jobs_and_a_rerun_skips_them(
        tmp_path, capsys, cartpole_file, ray_head):
    arguments = ["control", "sweep", "--methods", "bc", "--trajectories", "1", "--splits", "2",
                 "--demos", str(cartpole_file), "--out", str(tmp_path), "--env", "CartPole-v1",
                 "--episodes", "2", "--training-steps", "50", "--no-progress",
                 "--ray-address", ray_head]
    assert main(arguments) == 0, capsys.readouterr().err
    assert "2 job(s) to run, 0 already finished" in capsys.readouterr().out
    for split in (0, 1):
        metrics = json.loads((tmp_path / f"bc_n1_split{split}" / "metrics.json").read_text())
        assert metrics["split"] == split and metrics["method"] == "bc"
    assert (tmp_path / "results.csv").exists()
    assert main(arguments) == 0
    assert "0 job(s) to run, 2 already finished" in capsys.readouterr().out


def test_an_unreachable_ray_address_is_one_line(tmp_path, capsys, cartpole_file):
    code = main(["control", "sweep", "--methods", "bc", "--trajectories", "1", "--splits", "1",
                 "--demos", str(cartpole_file), "--out", str(tmp_path), "--env", "CartPole-v1",
                 "--episodes", "2", "--training-steps", "50", "--no-progress",
                 "--ray-address", f"127.0.0.1:{_free_port()}"])
    err = capsys.readouterr().err
    assert code == 2 and "cannot connect to the Ray cluster" in err, err

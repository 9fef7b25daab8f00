import json
import shutil
import sys
from pathlib import Path

import pytest

from tests.conftest import run_python

pytestmark = pytest.mark.timeout(120)


@pytest.mark.parametrize("module, words", [
    ("actors.demo", ["--num-envs", "--size", "--mode", "--obs", "--layout", "--seconds"]),
    ("actors", ["--num-envs", "--chunk-steps", "--actor-id", "--connect", "--rerun", "EIGENHRL_"]),
    ("learner", ["--batch-steps", "--max-lag", "--total-updates", "--connect", "--rerun", "EIGENHRL_"]),
    ("learner.local", ["--algo", "--options", "--mi-weight", "--num-envs", "--actors"]),
    ("plumbing.router", ["--listen", "--connect", "--run-id", "--allow-remote"]),
    ("plumbing.probe", ["name", "--timeout", "--wait"]),
    ("spectral_worker", ["--method", "--max-states", "--eval-every", "--connect", "--rerun", "EIGENHRL_"]),
    ("spectral_worker.cluster", ["--iterations", "--neighbors", "--methods"]),
    ("spectral_worker.heatmaps", ["--size", "--iterations", "--out"]),
])
@pytest.mark.slow
def test_help(module, words):
    out = run_python("-m", module, "--help")
    assert out.returncode == 0
    assert all(w in out.stdout for w in words)
    if module == "learner":  # its envs are its actors': the in-process trainer's env flags are not its own
        assert "--num-envs" not in out.stdout and "--actors" not in out.stdout


@pytest.mark.parametrize("script", ["eigenhrl-actor", "eigenhrl-demo", "eigenhrl-learner", "eigenhrl-local",
                                    "eigenhrl-router", "eigenhrl-probe", "eigenhrl-spectral"])
def test_console_scripts_are_installed(script):
    path = shutil.which(script) or str(Path(sys.executable).parent / script)
    assert Path(path).exists(), f"{script} not installed next to {sys.executable}"


@pytest.mark.slow
def test_demo_steps_the_batched_env_and_reports():
    out = run_python("-m", "actors.demo", "--num-envs", "256", "--seconds", "1", "--json", "--seed", "1")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    summary = json.loads(lines[-1])
    assert summary["env_steps"] > 0 and summary["env_steps"] % 256 == 0
    assert summary["episodes"] > 0 and 0 < summary["success_rate"] <= 1
    assert summary["mean_episode_length"] >= summary["mean_optimal_steps"]
    assert "four-room demo" in lines[0]


@pytest.mark.slow
def test_demo_bad_config_says_what_is_wrong():
    out = run_python("-m", "actors.demo", "--size", "9", "--seconds", "0.1")
    assert out.returncode == 2 and "even integer" in out.stderr

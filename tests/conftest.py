import subprocess
import sys
from pathlib import Path

import pytest

from plumbing.runtime import free_port

ROOT = Path(__file__).resolve().parents[1]


def flat_parameters(model):
    """Every parameter of a torch module, detached, in one vector: for comparing two trainings bit for bit."""
    import torch  # here, so that the tests that need no torch do not load it through conftest

    return torch.cat([p.detach().flatten() for p in model.parameters()])


def run_python(*args: str, timeout: float = 60, env=None) -> subprocess.CompletedProcess:
    """Run ``python *args`` from the repository root with a hard timeout."""
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env=env)


@pytest.fixture
def port() -> int:
    return free_port()

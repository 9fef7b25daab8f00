import subprocess
import sys
from pathlib import Path

import pytest

from plumbing.runtime import free_port

ROOT = Path(__file__).resolve().parents[1]


def run_python(*args: str, timeout: float = 60, env=None) -> subprocess.CompletedProcess:
    """Run ``python *args`` from the repository root with a hard timeout."""
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env=env)


@pytest.fixture
def port() -> int:
    return free_port()

"""plumbing.runtime.lower_priority: a process that yields its core, also across autogroup sessions."""

import json
import os
import subprocess
import sys

import pytest

from plumbing.runtime import lower_priority

CHILD = """
import json, os, sys
from pathlib import Path
from plumbing.runtime import lower_priority
group = Path("/proc/self/autogroup")
before = group.read_text() if group.exists() else None
got = lower_priority(int(sys.argv[1]))
print(json.dumps({"own": os.getpriority(os.PRIO_PROCESS, 0), "got": got, "before": before,
                  "after": group.read_text() if group.exists() else None}))
"""


def _child(nice: int, new_session: bool) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(nice)], capture_output=True, text=True, timeout=60,
                         start_new_session=new_session, check=True)
    return json.loads(out.stdout)


def _group_nice(text: str) -> int:
    return int(text.split("nice")[-1])


def test_a_session_leader_lowers_its_own_niceness_and_its_group():
    base = os.getpriority(os.PRIO_PROCESS, 0)
    r = _child(7, new_session=True)
    assert r["own"] == min(base + 7, 19)
    if r["after"] is None:
        pytest.skip("no /proc/self/autogroup on this kernel: only the process' own niceness applies")
    assert _group_nice(r["after"]) == min(base + 7, 19) == r["got"]


def test_a_process_sharing_its_session_leaves_the_group_alone():
    base = os.getpriority(os.PRIO_PROCESS, 0)
    r = _child(5, new_session=False)
    assert r["own"] == min(base + 5, 19) == r["got"]
    assert r["after"] == r["before"]  # the others in the session keep their share


def test_nice_zero_changes_nothing_and_negative_is_refused():
    assert lower_priority(0) == os.getpriority(os.PRIO_PROCESS, 0)
    with pytest.raises(ValueError, match="nice must be >= 0"):
        lower_priority(-1)

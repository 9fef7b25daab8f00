"""What the kernel says about a running service's processes: resident memory, open descriptors, threads.

bench/soak.py samples the processes the bundled runner started with these, and fits each series with a
least-squares line to tell growth (a leak) from noise. Linux only (``/proc``).
"""

from __future__ import annotations

import os
from pathlib import Path

PROC = Path("/proc")


def sample(pid: int) -> dict | None:
    """``rss_kb``, ``fds`` and ``threads`` of ``pid`` now; None if it is gone (or not ours to read)."""
    try:
        status = (PROC / str(pid) / "status").read_text()
        fds = len(os.listdir(PROC / str(pid) / "fd"))
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
    return {"rss_kb": int(fields["VmRSS"].split()[0]), "fds": fds, "threads": int(fields["Threads"])}


def group_members(pgid: int) -> list[int]:
    """The pids of process group ``pgid`` (the runner starts every process as a group leader)."""
    out = []
    for entry in PROC.iterdir():
        if entry.name.isdigit():
            try:
                if os.getpgid(int(entry.name)) == pgid:
                    out.append(int(entry.name))
            except ProcessLookupError:
                continue
    return sorted(out)


def slope(xs: list[float], ys: list[float]) -> float:
    """The least-squares slope of ``ys`` over ``xs`` (nan for fewer than two distinct xs)."""
    n = len(xs)
    if n < 2:
        return float("nan")
    mx, my = sum(xs) / n, sum(ys) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    if sxx == 0:
        return float("nan")
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx

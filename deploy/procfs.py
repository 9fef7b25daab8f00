"""What the kernel says about a running service's processes: resident memory, open descriptors, threads.

bench/soak.py samples the processes the bundled runner started with these, and fits each series with a
least-squares line to tell growth (a leak) from noise. Linux only (``/proc``).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

PROC = Path("/proc")


def sample(pid: int) -> dict | None:
    """``rss_kb``, ``fds``, ``threads`` and ``fd_kinds`` (:func:`fd_kinds`) of ``pid`` now; None if it is gone
    (or not ours to read)."""
    try:
        status = (PROC / str(pid) / "status").read_text()
        kinds = fd_kinds(pid)
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
    return {"rss_kb": int(fields["VmRSS"].split()[0]), "fds": sum(kinds.values()), "threads": int(fields["Threads"]),
            "fd_kinds": kinds}


def fd_kinds(pid: int) -> dict[str, int]:
    """What ``pid``'s open descriptors point at, counted: a file's path, or its kind for a socket, pipe or anon
    inode (``socket``, ``pipe``, ``anon_inode:[eventfd]``: their inode numbers say nothing across samples), so
    that two samples' difference names what a process opened between them."""
    out: dict[str, int] = {}
    folder = PROC / str(pid) / "fd"
    for fd in os.listdir(folder):
        try:
            target = os.readlink(folder / fd)
        except FileNotFoundError:  # closed while we looked
            continue
        kind = re.sub(r"^(socket|pipe):\[\d+\]$", r"\1", target)
        out[kind] = out.get(kind, 0) + 1
    return out


def opened(before: dict[str, int], after: dict[str, int]) -> dict[str, int]:
    """The descriptors' kinds (:func:`fd_kinds`) in ``after`` more often than in ``before`` (negative: fewer)."""
    return {k: after.get(k, 0) - before.get(k, 0) for k in sorted({*before, *after})
            if after.get(k, 0) != before.get(k, 0)}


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

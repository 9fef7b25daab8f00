"""Two hosts on one machine: network namespaces joined by a veth pair (tests/test_multihost.py, bench/multihost.py).

:class:`TwoHosts` makes namespaces ``<tag>-l`` (the learner host, address
``.1``) and ``<tag>-a`` (the actor host, ``.2``) on a /24 of their own, each
with its loopback up, and one veth pair between them. ``run`` starts a
command inside one; ``link(False)`` takes the pair down (both ends lose
carrier, as an unplugged cable) and ``link(True)`` brings it back;
``delay(rtt_ms)`` adds a round trip of ``rtt_ms`` with ``tc`` (a netem
delay of half of it each way). Leaving the context kills what still runs in either namespace and
deletes both (the veth pair goes with them), whatever happened inside.

It needs root, ``ip`` with network namespaces and veth links, and for
``delay`` the netem qdisc; :func:`missing` names what this machine lacks.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
import zlib


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30, check=check)


def missing() -> str | None:
    """What network namespaces need that this machine lacks, in words; None if nothing."""
    if os.geteuid() != 0:
        return f"root (network namespaces and veth links need it; this runs as uid {os.geteuid()})"
    if shutil.which("ip") is None:
        return "the ip command (iproute2)"
    probe = f"ehrl-probe-{os.getpid()}"
    made = _ip("netns", "add", probe, check=False)
    if made.returncode != 0:
        return f"ip netns (ip netns add failed: {made.stderr.strip()})"
    try:
        veth = _ip("-n", probe, "link", "add", "p0", "type", "veth", "peer", "name", "p1", check=False)
        if veth.returncode != 0:
            return f"veth links (ip link add ... type veth failed: {veth.stderr.strip()})"
    finally:
        _ip("netns", "del", probe, check=False)
    return None


def netem_missing() -> str | None:
    """What ``delay`` needs that this machine lacks (tc, the netem qdisc); None if nothing."""
    if shutil.which("tc") is None:
        return "the tc command (iproute2)"
    probe = f"ehrl-probe-{os.getpid()}"
    _ip("netns", "add", probe)
    try:
        _ip("-n", probe, "link", "add", "p0", "type", "veth", "peer", "name", "p1")
        out = subprocess.run(["tc", "-n", probe, "qdisc", "add", "dev", "p0", "root", "netem", "delay", "1ms"],
                             capture_output=True, text=True, timeout=30)
        return None if out.returncode == 0 else f"the netem qdisc (tc failed: {out.stderr.strip()})"
    finally:
        _ip("netns", "del", probe, check=False)


class TwoHosts:
    """A learner host and an actor host in two namespaces (module doc); a context manager."""

    def __init__(self, tag: str | None = None):
        tag = tag or f"ehrl{os.getpid()}"
        self.learner, self.actor = f"{tag}-l", f"{tag}-a"
        subnet = 10 + zlib.crc32(tag.encode()) % 200  # apart from another pair's (a parallel run's)
        self.learner_address, self.actor_address = f"10.{subnet}.77.1", f"10.{subnet}.77.2"
        self._ends = {self.learner: "veth-l", self.actor: "veth-a"}
        self.made: list[str] = []

    def __enter__(self) -> TwoHosts:
        try:
            for ns in (self.learner, self.actor):
                _ip("netns", "add", ns)
                self.made.append(ns)
                _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", self.learner, "link", "add", "veth-l", "type", "veth", "peer", "name", "veth-a",
                "netns", self.actor)
            for ns, address in ((self.learner, self.learner_address), (self.actor, self.actor_address)):
                _ip("-n", ns, "addr", "add", f"{address}/24", "dev", self._ends[ns])
                _ip("-n", ns, "link", "set", self._ends[ns], "up")
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def command(self, ns: str, argv: list[str]) -> list[str]:
        """``argv`` run inside namespace ``ns``."""
        return ["ip", "netns", "exec", ns, *argv]

    def link(self, up: bool) -> None:
        for ns, end in self._ends.items():
            _ip("-n", ns, "link", "set", end, "up" if up else "down")

    def delay(self, rtt_ms: float) -> None:
        """``rtt_ms`` more round trip between the hosts: a netem delay of half of it each way (0: none)."""
        for ns, end in self._ends.items():
            subprocess.run(["tc", "-n", ns, "qdisc", "del", "dev", end, "root"], capture_output=True, timeout=30)
            if rtt_ms > 0:
                subprocess.run(["tc", "-n", ns, "qdisc", "add", "dev", end, "root", "netem", "delay",
                                f"{rtt_ms / 2}ms"], capture_output=True, text=True, timeout=30, check=True)

    def pids(self, ns: str) -> list[int]:
        out = _ip("netns", "pids", ns, check=False)
        return [int(p) for p in out.stdout.split()]

    def close(self, grace: float = 5.0) -> None:
        """SIGTERM, then SIGKILL, to whatever runs in the namespaces; then delete them."""
        for sig in (signal.SIGTERM, signal.SIGKILL):
            pids = [p for ns in self.made for p in self.pids(ns)]
            for pid in pids:
                try:
                    os.kill(pid, sig)
                except ProcessLookupError:
                    pass
            end = time.monotonic() + grace
            while pids and time.monotonic() < end and any(self.pids(ns) for ns in self.made):
                time.sleep(0.1)
        for ns in self.made:
            _ip("netns", "del", ns, check=False)
        self.made = []

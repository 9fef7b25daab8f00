"""What every process main loop needs: structured log lines, a stop signal, its flags and threads."""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Any, TextIO
from collections.abc import Callable

from protocol.session import add_session_arguments


class EventLog:
    """Structured log lines on stdout: one JSON object per line.

    Every line has ``ts`` (unix seconds), ``proc`` (the process name) and
    ``event``; the other keys depend on the event. :meth:`tee` hands each
    record and its line to more sinks too (the telemetry's text log).
    """

    def __init__(self, proc: str, stream: TextIO | None = None):
        self.proc = proc
        self._stream = stream or sys.stdout
        self._lock = threading.Lock()
        self._tees: list[Callable[[dict, str], None]] = []

    def __call__(self, event: str, **fields: Any) -> None:
        record = {"ts": round(time.time(), 3), "proc": self.proc, "event": event, **fields}
        line = json.dumps(record, default=str, separators=(",", ":"))
        with self._lock:
            self._stream.write(line + "\n")
            self._stream.flush()
            tees = list(self._tees)
        for tee in tees:  # outside the lock: a sink may take its own
            tee(record, line)

    def tee(self, sink: Callable[[dict, str], None]) -> None:
        """Also hand every later event to ``sink(record, line)``, which must not raise."""
        with self._lock:
            self._tees.append(sink)

    def untee(self, sink: Callable[[dict, str], None]) -> None:
        with self._lock:
            if sink in self._tees:
                self._tees.remove(sink)


def read_events(path, event: str | None = None) -> list[dict]:
    """The structured lines of an EventLog file (of one ``event``, if given); other lines are skipped."""
    out = []
    path = Path(path)
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                record = json.loads(line)
            except ValueError:
                continue
            if isinstance(record, dict) and (event is None or record.get("event") == event):
                out.append(record)
    return out


class StopSignal:
    """Set by SIGTERM or SIGINT; main loops wait on it instead of sleeping."""

    def __init__(self, signals=(signal.SIGTERM, signal.SIGINT)):
        self._event = threading.Event()
        self.received: str | None = None
        for sig in signals:
            signal.signal(sig, self._handle)

    def _handle(self, signum, _frame) -> None:
        self.received = signal.Signals(signum).name
        self._event.set()

    def set(self) -> None:
        self._event.set()

    def is_set(self) -> bool:
        return self._event.is_set()

    def wait(self, timeout: float | None = None) -> bool:
        return self._event.wait(timeout)


def format_duration(seconds: float) -> str:
    """``4m05s``, or ``1h02m`` from an hour on: for progress lines and ETAs."""
    s = max(0, int(round(seconds)))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def host_cores() -> int:
    """The cores this process may run on (its affinity mask, not the machine's count)."""
    return len(os.sched_getaffinity(0))


def fit_threads(requested: int, busy_elsewhere: int = 0, cores: int | None = None) -> int:
    """Torch threads for a process: ``requested`` if it is >= 1, else (0: auto) the cores left after
    the ``busy_elsewhere`` threads that other processes on this host keep busy, and at least one.

    A multi-threaded torch team that shares its cores with a busy thread spends its time in
    libgomp's spin-waits, so the auto choice never lets the host's busy threads exceed its cores.
    """
    if requested < 0 or busy_elsewhere < 0:
        raise ValueError(f"threads must be >= 0 (0: auto) and host busy threads >= 0; "
                         f"got {requested} and {busy_elsewhere}")
    if requested:
        return requested
    return max(1, (host_cores() if cores is None else cores) - busy_elsewhere)


def lower_priority(nice: int) -> int:
    """Add ``nice`` to this process' niceness, so that it yields its core to the processes beside it; returns
    the niceness of its scheduling group where it could set it, else its own.

    Linux's autogroup scheduling (``/proc/sys/kernel/sched_autogroup_enabled``, on by default on many
    distributions) shares the CPU fairly between sessions, and niceness only orders the threads inside
    one. A process started in a session of its own, as the bundled runner starts each process, then
    competes with the learner as an equal whatever its niceness; so a session leader lowers its
    session's group too. A process that shares its session leaves the group alone: that would lower the
    others in it.
    """
    if nice < 0:
        raise ValueError(f"nice must be >= 0 (a process may only lower its priority); got {nice}")
    if not nice:
        return os.getpriority(os.PRIO_PROCESS, 0)
    own = os.nice(nice)
    group = Path("/proc/self/autogroup")
    if os.getsid(0) != os.getpid() or not group.exists():
        return own
    try:
        group.write_text(str(min(own, 19)))
        return int(group.read_text().split("nice")[-1])
    except (OSError, ValueError):
        return own


def incarnation() -> int:
    """A fresh 63-bit id for this start of a process."""
    return int.from_bytes(os.urandom(8), "little") >> 1


def add_process_arguments(parser: argparse.ArgumentParser, *, scope: str, default_mode: str = "client") -> None:
    """What every eigenhrl process takes beside its own flags: telemetry sink, run folder,
    Zenoh session; then every flag defaults to its environment variable, EIGENHRL_<FLAG> for those
    every process shares and EIGENHRL_<SCOPE>_<FLAG> for the process' own (plumbing.flags)."""
    from .flags import env_defaults

    g = parser.add_argument_group("run")
    g.add_argument("--rerun", default="save",
                   help="telemetry: save (runs/<run-id>/<process>.rrd) | off | connect=<url> | save+connect=<url> "
                        "(both: python -m deploy up --view); connect alone goes to rerun+http://127.0.0.1:9876/proxy")
    g.add_argument("--run-dir", type=Path, default=None, help="default runs/<run-id>")
    add_session_arguments(parser, default_mode=default_mode)
    env_defaults(parser, scope)


def free_port() -> int:
    """A loopback TCP port that nothing listens on now, for a router started by a test or a benchmark."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_service(make: Callable[[], Any]) -> int:
    """A service's whole life as an exit code: 2 for a bad config, 1 for a crash, 0 after a clean stop.

    ``make`` builds the service (raising ValueError that names a bad setting);
    the service has ``open``, ``run``, ``close`` and a ``log`` EventLog, and
    is closed however ``run`` ends.
    """
    try:
        service = make()
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        service.open()
        service.run()
    except Exception as exc:
        service.log("error", error=f"{type(exc).__name__}: {exc}")
        return 1
    finally:
        service.close()
    return 0

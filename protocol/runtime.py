"""What every process main loop needs: structured log lines and a stop signal."""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, TextIO


class EventLog:
    """Structured log lines on stdout: one JSON object per line.

    Every line has ``ts`` (unix seconds), ``proc`` (the process name) and
    ``event``; the other keys depend on the event.
    """

    def __init__(self, proc: str, stream: TextIO | None = None):
        self.proc = proc
        self._stream = stream or sys.stdout
        self._lock = threading.Lock()

    def __call__(self, event: str, **fields: Any) -> None:
        line = json.dumps({"ts": round(time.time(), 3), "proc": self.proc, "event": event, **fields},
                          default=str, separators=(",", ":"))
        with self._lock:
            self._stream.write(line + "\n")
            self._stream.flush()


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


def incarnation() -> int:
    """A fresh 63-bit id for this start of a process."""
    return int.from_bytes(os.urandom(8), "little") >> 1


def env_defaults(parser, prefix: str = "EIGENHRL_", env=None) -> None:
    """Let every ``--some-flag`` default to the environment variable ``EIGENHRL_SOME_FLAG``.

    Flags still win. Values are parsed by the flag's own type, so a bad value
    fails the same way a bad flag does.
    """
    env = os.environ if env is None else env
    for action in parser._actions:  # argparse has no public iterator over actions
        if not action.option_strings or action.dest in ("help",):
            continue
        name = prefix + action.dest.upper()
        if name not in env:
            continue
        raw = env[name]
        if action.nargs == 0:  # store_true / store_false
            action.default = raw.strip().lower() in ("1", "true", "yes", "on")
        elif action.nargs in ("+", "*"):
            action.default = [action.type(v) if action.type else v for v in raw.split()]
        else:
            try:
                action.default = action.type(raw) if action.type else raw
            except (TypeError, ValueError) as exc:
                parser.error(f"environment {name}={raw!r}: {exc}")
            if action.choices is not None and action.default not in action.choices:
                parser.error(f"environment {name}={raw!r}: must be one of {', '.join(map(str, action.choices))}")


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

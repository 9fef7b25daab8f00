"""The embedded Zenoh router: ``python -m protocol.router``.

Runs a Zenoh session in router mode (loopback by default), so a run needs no
separate zenohd binary. Actors, learner and spectral worker connect to it as
clients. It answers the health query ``eigenhrl/<run>/health/router`` with a
Heartbeat, which is what readiness probes ask, and stops cleanly on SIGTERM or
SIGINT.
"""

from __future__ import annotations

import argparse
import sys

from .keys import Keys
from .responder import health_responder
from .runtime import EventLog, StopSignal, incarnation
from .session import ConfigError, add_session_arguments, run_id_from, settings_from


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m protocol.router",
        description="Embedded Zenoh router for an eigenhrl run (listens on loopback by default).",
    )
    add_session_arguments(p, default_mode="router")
    return p


def serve(settings, keys: Keys, stop: StopSignal, log: EventLog) -> None:
    session = settings.open()
    health = health_responder(session, keys, "router", "router", incarnation())
    log("ready", zid=str(session.zid()), listen=list(settings.listen), run_id=keys.run_id)
    try:
        stop.wait()
    finally:
        health.close()
        session.close()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    log = EventLog("router")
    try:
        settings = settings_from(args, default_mode="router")
        if settings.mode != "router":
            raise ConfigError(f"the router must run in router mode, got --zenoh-mode {settings.mode}")
        keys = Keys(run_id_from(args))
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    stop = StopSignal()
    try:
        serve(settings, keys, stop, log)
    except Exception as exc:  # zenoh raises its own error type, e.g. when the port is taken
        log("error", error=f"{type(exc).__name__}: {exc}")
        return 1
    log("stopped", signal=stop.received)
    return 0


if __name__ == "__main__":
    sys.exit(main())

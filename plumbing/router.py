"""The embedded Zenoh router: ``python -m plumbing.router``.

Runs a Zenoh session in router mode (loopback by default), so a run needs no
separate zenohd binary. Actors, learner and spectral worker connect to it as
clients. It answers the health query ``eigenhrl/<run>/health/router`` with a
Heartbeat, which is what readiness probes ask, logs the number of connected
sessions (stdout and Rerun, ``router/sessions_connected``), and stops cleanly
on SIGTERM or SIGINT.
"""

from __future__ import annotations

import argparse
import sys

from protocol.keys import Keys
from protocol.session import ConfigError, run_id_from, settings_from

from .responder import health_responder
from .runtime import EventLog, StopSignal, add_process_arguments, incarnation
from .telemetry import Telemetry


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m plumbing.router",
        description="Embedded Zenoh router for an eigenhrl run (listens on loopback by default).",
    )
    p.add_argument("--metrics-every", type=float, default=2.0, help="seconds between session counts")
    add_process_arguments(p, scope="router", default_mode="router")
    return p


def connected_sessions(session) -> int:
    """Client and peer sessions attached to this router, from its admin space."""
    key = f"@/{session.zid()}/session/transport/unicast/*"
    return sum(1 for reply in session.get(key, timeout=1.0) if getattr(reply, "ok", None) is not None)


def serve(settings, keys: Keys, stop: StopSignal, log: EventLog, args) -> None:
    session = settings.open()
    health = health_responder(session, keys, "router", "router", incarnation())
    tele = Telemetry(keys.run_id, "router", "router", args.rerun, args.run_dir, events=log)
    log("ready", zid=str(session.zid()), listen=list(settings.listen), run_id=keys.run_id)
    last = -1
    try:
        while not stop.wait(args.metrics_every):
            count = connected_sessions(session)
            tele.scalars({"sessions_connected": count})
            if count != last:
                log("sessions", connected=count)
                last = count
    finally:
        health.close()
        session.close()
        tele.close()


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
        serve(settings, keys, stop, log, args)
    except Exception as exc:  # zenoh raises its own error type, e.g. when the port is taken
        log("error", error=f"{type(exc).__name__}: {exc}")
        return 1
    log("stopped", signal=stop.received)
    return 0


if __name__ == "__main__":
    sys.exit(main())

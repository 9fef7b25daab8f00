"""The embedded Zenoh router: ``python -m plumbing.router``.

Runs a Zenoh session in router mode (loopback by default), so a run needs no
separate zenohd binary. Actors, learner and spectral worker connect to it as
clients. It answers the health query ``eigenhrl/<run>/health/router`` with a
Heartbeat, which is what readiness probes ask, logs the number of connected
sessions (stdout and Rerun, ``router/sessions_connected``), and stops cleanly
on SIGTERM or SIGINT.

It also checks what arrives on ``metrics/*`` and ``heartbeat/*``, the topics
no other process consumes, as the consumers of the others do
(plumbing/intake.py): every frame is counted (``metrics.received``), and a
refused one by reason (``metrics.dropped_malformed``,
``metrics.malformed.<error>``, ``metrics.dropped_wrong_source``); an
``input`` event gives the counts when they change, and ``stopped`` the last.

Across hosts, one router is the run's hub (``--hub ENDPOINT``: the learner
host's, deploy/learner-host.yaml): it listens on ENDPOINT too, beside its
loopback endpoint, under the hub's fixed Zenoh id
(``protocol.access.hub_zid``). Every other host's router joins it
(``--join ENDPOINT``, deploy/actor-host.yaml) and relays between the hub and
its own host's processes; Zenoh retries the link while it is down. Either
flag allows that one remote endpoint and needs ``--credentials``: the TLS
rule of protocol/session.py still applies, so it is ``tls/`` unless
``--allow-plaintext-remote`` is given.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from collections import Counter

from protocol.access import hub_zid
from protocol.keys import Keys
from protocol.messages import Heartbeat, Metrics
from protocol.session import ConfigError, ZenohSettings, run_id_from, settings_from

from .intake import Intake, Tally
from .responder import health_responder
from .runtime import EventLog, StopSignal, add_process_arguments, incarnation
from .telemetry import Telemetry


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m plumbing.router",
        description="Embedded Zenoh router for an eigenhrl run (listens on loopback by default).",
    )
    p.add_argument("--metrics-every", type=float, default=2.0, help="seconds between session counts")
    mesh = p.add_mutually_exclusive_group()
    mesh.add_argument("--hub", default=None, metavar="ENDPOINT",
                      help="be the run's hub: also listen on ENDPOINT (tls/<address>:<port>) for other hosts' "
                           "routers (env EIGENHRL_ROUTER_HUB; deploy/learner-host.yaml passes EIGENHRL_HUB_ENDPOINT)")
    mesh.add_argument("--join", default=None, metavar="ENDPOINT",
                      help="join the run's hub at ENDPOINT and relay between it and this host's processes "
                           "(env EIGENHRL_ROUTER_JOIN; deploy/actor-host.yaml passes EIGENHRL_HUB_ENDPOINT)")
    add_process_arguments(p, scope="router", default_mode="router")
    return p


def in_mesh(settings: ZenohSettings, hub: str | None, join: str | None) -> ZenohSettings:
    """The settings of a hub or a joining router (module doc); unchanged for a router of one host."""
    if hub is None and join is None:
        return settings
    flag, endpoint = ("--hub", hub) if hub is not None else ("--join", join)
    if not endpoint.strip():
        raise ConfigError(f"{flag}: empty endpoint; set EIGENHRL_HUB_ENDPOINT to the learner host's "
                          "tls/<address>:<port>")
    if not settings.credentials:
        raise ConfigError(f"{flag}: a router that other hosts reach must authenticate them; give --credentials "
                          "(EIGENHRL_ZENOH_CREDENTIALS), as the deploy files for hosts do")
    if hub is not None:
        return dataclasses.replace(settings, listen=(*settings.listen, hub), allow_remote=True,
                                   extra={**settings.extra, "id": hub_zid(settings.run_id)})
    return dataclasses.replace(settings, connect=(*settings.connect, join), allow_remote=True)


def connected_sessions(session) -> int:
    """Client and peer sessions attached to this router, from its admin space."""
    key = f"@/{session.zid()}/session/transport/unicast/*"
    return sum(1 for reply in session.get(key, timeout=1.0) if getattr(reply, "ok", None) is not None)


WATCHED = {"metrics": Metrics, "heartbeat": Heartbeat}  # topics without another consumer


def watch(session, keys: Keys) -> tuple[list, list[Tally]]:
    """Subscribers that check and count every frame on the WATCHED topics (module doc)."""
    subs, tallies = [], []
    for topic, kind in WATCHED.items():
        intake = Intake(kind, 1, Tally(topic + "."))

        def check(sample, intake=intake) -> None:
            intake.check(Keys.last_chunk(str(sample.key_expr)), sample.payload.to_bytes())
        subs.append(session.declare_subscriber(keys.all(topic), check))
        tallies.append(intake.tally)
    return subs, tallies


def serve(settings, keys: Keys, stop: StopSignal, log: EventLog, args) -> Counter:
    """Route until stopped; returns the counts of the watched topics."""
    session = settings.open()
    health = health_responder(session, keys, "router", "router", incarnation())
    subs, tallies = watch(session, keys)
    tele = Telemetry(keys.run_id, "router", "router", args.rerun, args.run_dir, events=log)
    log("ready", zid=str(session.zid()), listen=list(settings.listen), run_id=keys.run_id)
    last, counts, logged = -1, Counter(), Counter()
    try:
        while not stop.wait(args.metrics_every):
            count = connected_sessions(session)
            tele.scalars({"sessions_connected": count})
            if count != last:
                log("sessions", connected=count)
                last = count
            for tally in tallies:
                tally.drain(counts, log, "bad_input")
            if counts != logged:
                log("input", **counts)
                logged = Counter(counts)
    finally:
        health.close()
        for sub in subs:
            sub.undeclare()
        for tally in tallies:
            tally.drain(counts)
        session.close()
        tele.close()
    return counts


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    log = EventLog("router")
    try:
        settings = settings_from(args, default_mode="router")
        if settings.mode != "router":
            raise ConfigError(f"the router must run in router mode, got --zenoh-mode {settings.mode}")
        settings = in_mesh(settings, args.hub, args.join)
        keys = Keys(run_id_from(args))
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    stop = StopSignal()
    try:
        counts = serve(settings, keys, stop, log, args)
    except Exception as exc:  # zenoh raises its own error type, e.g. when the port is taken
        log("error", error=f"{type(exc).__name__}: {exc}")
        return 1
    log("stopped", signal=stop.received, **counts)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``python -m plumbing.probe NAME``: is process NAME of a run serving? (exit 0 if so)

Queries ``eigenhrl/<run>/health/NAME`` through the router and expects a
Heartbeat back; readiness probes of the deploy files call this.

``--wait S`` keeps asking for up to S seconds, so that a deploy file can
probe rarely (each probe is a Python start, and probing two processes every
2 s slowed the learner's updates on 2 cores: docs/results.md, "The
distributed service") and still see a process become ready as soon as it is.
"""

from __future__ import annotations

import argparse
import sys
import time

from protocol.codec import decode
from protocol.errors import ProtocolError
from protocol.keys import Keys
from protocol.messages import Heartbeat
from protocol.session import add_session_arguments, run_id_from, settings_from


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m plumbing.probe", description=__doc__.split("\n\n")[0])
    p.add_argument("name", help="process to probe, e.g. router or learner")
    p.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for the answer")
    p.add_argument("--wait", type=float, default=0.0,
                   help="keep asking for this many seconds before giving up (default: ask once)")
    add_session_arguments(p)
    args = p.parse_args(argv)
    end = time.monotonic() + args.wait
    try:
        keys = Keys(run_id_from(args))
        key = keys.health(args.name)
        settings = settings_from(args)
    except Exception as exc:
        print(f"probe: {exc}", file=sys.stderr)
        return 2
    while True:  # the router may not be listening yet
        try:
            session = settings.open()
            break
        except Exception as exc:
            if time.monotonic() >= end:
                print(f"probe: {exc}", file=sys.stderr)
                return 2
            time.sleep(0.5)
    try:
        while True:
            if _answered(session, key, args.timeout):
                print(f"{args.name} is serving")
                return 0
            if time.monotonic() >= end:
                break
            time.sleep(min(0.5, max(0.0, end - time.monotonic())))
        print(f"probe: no answer from {args.name} on {key}", file=sys.stderr)
        return 1
    finally:
        session.close()


def _answered(session, key: str, timeout: float) -> bool:
    for reply in session.get(key, timeout=timeout):
        try:
            decode(reply.ok.payload.to_bytes(), expect=Heartbeat)
            return True
        except (ProtocolError, AttributeError):
            continue
    return False


if __name__ == "__main__":
    sys.exit(main())

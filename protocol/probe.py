"""``python -m protocol.probe NAME``: is process NAME of a run serving? (exit 0 if so)

Queries ``eigenhrl/<run>/health/NAME`` through the router and expects a
Heartbeat back; readiness probes of the deploy files call this.
"""

from __future__ import annotations

import argparse
import sys

from .codec import decode
from .errors import ProtocolError
from .keys import Keys
from .messages import Heartbeat
from .session import add_session_arguments, run_id_from, settings_from


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m protocol.probe", description=__doc__.split("\n\n")[0])
    p.add_argument("name", help="process to probe, e.g. router or learner")
    p.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for the answer")
    add_session_arguments(p)
    args = p.parse_args(argv)
    try:
        keys = Keys(run_id_from(args))
        key = keys.health(args.name)
        session = settings_from(args).open()
    except Exception as exc:
        print(f"probe: {exc}", file=sys.stderr)
        return 2
    try:
        for reply in session.get(key, timeout=args.timeout):
            try:
                decode(reply.ok.payload.to_bytes(), expect=Heartbeat)
                print(f"{args.name} is serving")
                return 0
            except (ProtocolError, AttributeError):
                continue
        print(f"probe: no answer from {args.name} on {key}", file=sys.stderr)
        return 1
    finally:
        session.close()


if __name__ == "__main__":
    sys.exit(main())

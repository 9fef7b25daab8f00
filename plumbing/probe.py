"""``python -m plumbing.probe NAME``: is process NAME of a run serving? (exit 0 if so)

Queries ``eigenhrl/<run>/health/NAME`` through the router and expects a
Heartbeat back; readiness probes of the deploy files call this.

``--wait S`` keeps asking for up to S seconds, so that a deploy file can
probe rarely (each probe is a Python start, and probing two processes every
2 s slowed the learner's updates on 2 cores: docs/results.md, "The
distributed service") and still see a process become ready as soon as it is.

``--fuzz TOPIC --count N`` makes it a hostile client instead: it declares
nothing of an eigenhrl process (no liveliness token, no health) and puts N
malformed frames on ``eigenhrl/<run>/TOPIC/NAME`` (``weights/NAME`` for
``weights``: NAME ``policy`` or ``spectral``): random bytes, truncated and
bit-flipped frames of a valid message of the topic's type sent under NAME,
frames whose header length overruns the frame, frames of another schema
version and valid frames of another message type, in turn. Each frame is
checked to be refused by ``protocol.decode`` before it goes, so every one is
malformed. It puts with congestion control BLOCK, so that every frame
reaches the consumers (the worst case for them: none is dropped on the way),
and prints one JSON line with the count of each kind.
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
import time
from collections import Counter

import numpy as np

from protocol.codec import decode, encode
from protocol.errors import ProtocolError
from protocol.keys import Keys
from protocol.messages import Heartbeat, Message, Metrics, ModelSpec, StateEdges, TrajectoryChunk, Weights
from protocol.session import add_session_arguments, run_id_from, settings_from

TOPICS = ("traj", "edges", "weights", "metrics", "heartbeat")
KINDS = ("random", "truncated", "bitflip", "overlong_header", "schema_version", "wrong_type")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m plumbing.probe", description=__doc__.split("\n\n")[0])
    p.add_argument("name", help="process to probe, e.g. router or learner")
    p.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for the answer")
    p.add_argument("--wait", type=float, default=0.0,
                   help="keep asking for this many seconds before giving up (default: ask once)")
    p.add_argument("--fuzz", choices=TOPICS, default=None,
                   help="instead of probing, put --count malformed frames on TOPIC/NAME (module doc)")
    p.add_argument("--count", type=int, default=1000, help="--fuzz: frames to send")
    p.add_argument("--seed", type=int, default=0, help="--fuzz: seed of the frames")
    add_session_arguments(p)
    args = p.parse_args(argv)
    if args.fuzz:
        return fuzz(args)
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


def template(topic: str, name: str) -> Message:
    """A small valid message of the type ``topic`` carries, sent under ``name``."""
    rng = np.random.default_rng(0)
    t, b, z = 4, 2, np.zeros((4, 2), np.float32)
    if topic == "traj":
        return TrajectoryChunk(
            actor_id=name, incarnation=1, seq=0, policy_version=0, obs=rng.integers(0, 8, (t, b, 4)),
            actions=rng.integers(0, 4, (t, b)), options=np.zeros((t, b), np.int64), decisions=np.ones((t, b), bool),
            rewards=z, terminated=np.zeros((t, b), bool), truncated=np.zeros((t, b), bool), logp_action=z,
            logp_option=z, bootstrap_obs=rng.integers(0, 8, (b, 4)), bootstrap_option=np.zeros(b, np.int64),
            bootstrap_decision=np.ones(b, bool))
    if topic == "edges":
        h = rng.integers(0, 2**63, 3, dtype=np.uint64)
        return StateEdges(actor_id=name, seq=0, hash_s=h, hash_next=h[::-1].copy(), obs=rng.integers(0, 8, (3, 2)),
                          next_obs=rng.integers(0, 8, (3, 2)))
    if topic == "weights":
        return Weights(version=0, model=ModelSpec(arch="fuzz", params={"size": 8}),
                       tensors={"w": rng.standard_normal((4, 4)).astype(np.float32)})
    if topic == "metrics":
        return Metrics(source=name, step=0, wall_time=0.0, values={"loss": 1.0})
    return Heartbeat(source=name, role="actor", incarnation=1, seq=0, wall_time=0.0)


def _malformed(kind: str, valid: bytes, other: bytes, rng: np.random.Generator) -> bytes:
    if kind == "random":
        return rng.bytes(int(rng.integers(1, 1024)))
    if kind == "truncated":
        return valid[: int(rng.integers(0, len(valid)))]
    if kind == "bitflip":
        frame = bytearray(valid)
        for bit in rng.integers(0, 8 * len(frame), int(rng.integers(1, 9))):
            frame[bit // 8] ^= 1 << (bit % 8)
        return bytes(frame)
    if kind == "overlong_header":  # the u32 after the magic claims more than the frame holds
        return valid[:4] + struct.pack("<I", int(rng.integers(len(valid), 2**32))) + valid[8:]
    if kind == "schema_version":
        return valid.replace(b"\xa1v\x01", b"\xa1v" + bytes([int(rng.integers(2, 128))]), 1)
    return other  # wrong_type: a valid message of another type


def malformed_frames(topic: str, name: str, count: int, seed: int = 0):
    """``count`` (kind, frame) pairs, each refused by ``decode`` for ``topic``'s message type."""
    rng = np.random.default_rng(seed)
    message = template(topic, name)
    valid = encode(message)
    other = encode(template("heartbeat" if topic != "heartbeat" else "metrics", name))
    made = 0
    while made < count:
        kind = KINDS[made % len(KINDS)]
        for _ in range(100):  # a bit flip can leave a valid frame: then flip again
            frame = _malformed(kind, valid, other, rng)
            try:
                decode(frame, expect=type(message))
            except ProtocolError:
                break
        else:
            kind, frame = "random", b"\x00"
        made += 1
        yield kind, frame


def fuzz(args) -> int:
    """Put --count malformed frames on --fuzz's topic under NAME; one JSON line says what went."""
    import zenoh

    keys = Keys(run_id_from(args))
    key = getattr(keys, args.fuzz)(args.name)  # keys.traj(name), ..., keys.weights(name)
    session = settings_from(args).open()
    kinds: Counter = Counter()
    t0 = time.monotonic()
    try:
        pub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                        reliability=zenoh.Reliability.RELIABLE)
        for kind, frame in malformed_frames(args.fuzz, args.name, args.count, args.seed):
            pub.put(frame)
            kinds[kind] += 1
        pub.undeclare()
    finally:
        session.close()
    print(json.dumps({"event": "fuzzed", "key": key, "sent": sum(kinds.values()), "kinds": dict(kinds),
                      "seconds": round(time.monotonic() - t0, 3)}), flush=True)
    return 0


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

"""Trajectory-chunk throughput and weight-broadcast latency through the router.

Two client sessions talk through an embedded router (a separate process) on
loopback, BLOCK congestion control, reliable. Chunks: the actors' default
(32 envs × 64 steps, onehot n=16): ours is encode → put → decode on arrival;
the limit is a raw put of the same bytes, received as bytes. Weights: the
default TRHPO network; latency runs from just before encoding on the learner's
side to the moment the receiving side has decoded and loaded them into its
model (one process, two sessions, one clock).

    python -m bench.transport [--chunks 300] [--broadcasts 200] [--rounds 3]
"""

from __future__ import annotations

import argparse
import queue
import subprocess
import sys
import threading
import time

import numpy as np
import zenoh

from actors.fourrooms import FourRoomsVectorEnv
from actors.rollout import HierarchicalActor
from bench.report import target, write
from nets.policy import build_model
from plumbing.runtime import free_port
from protocol import decode, encode
from protocol.models import load_weights, policy_spec, to_weights
from protocol.session import ZenohSettings

QOS = {"congestion_control": zenoh.CongestionControl.BLOCK, "reliability": zenoh.Reliability.RELIABLE}


def make_chunk():
    env = FourRoomsVectorEnv(num_envs=32, size=16, obs="onehot")
    model = build_model(policy_spec("onehot", (2, 16, 16), 16, 4))
    actor = HierarchicalActor(env, model, 8, 0)
    return actor.collect(64).to_chunk("bench", 1, 0, 0)


def stream(pub_session, sub_session, key: str, frames: list[bytes], decode_each: bool) -> float:
    """Seconds from the first put to the last arrival of ``frames``."""
    got: queue.Queue = queue.Queue()
    done = threading.Event()
    count = {"n": 0}

    def consume():
        while count["n"] < len(frames):
            payload = got.get()
            if decode_each:
                decode(payload)
            count["n"] += 1
        done.set()
    sub = sub_session.declare_subscriber(key, lambda s: got.put(s.payload.to_bytes()))
    pub = pub_session.declare_publisher(key, **QOS)
    time.sleep(0.5)  # let the subscription reach the router
    threading.Thread(target=consume, daemon=True).start()
    start = time.perf_counter()
    for f in frames:
        pub.put(f)
    if not done.wait(120):
        raise RuntimeError(f"only {count['n']} of {len(frames)} frames arrived")
    elapsed = time.perf_counter() - start
    sub.undeclare()
    pub.undeclare()
    return elapsed


def chunk_throughput(a, b, n: int, rounds: int) -> dict:
    """Alternating raw and ours ``rounds`` times (this machine drifts); the round with the median ratio."""
    chunk = make_chunk()
    runs = [_chunk_round(a, b, chunk, n, r) for r in range(rounds)]
    median = dict(sorted(runs, key=lambda r: r["ours_over_raw"])[len(runs) // 2])
    median.update({f"round{i + 1}_ours_over_raw": r["ours_over_raw"] for i, r in enumerate(runs)})  # in run order
    return median


def _chunk_round(a, b, chunk, n: int, r: int) -> dict:
    frame = encode(chunk)
    raw_s = stream(a, b, f"bench/raw{r}", [frame] * n, decode_each=False)
    # ours: encode every chunk on the sending side, decode every one on arrival
    got: queue.Queue = queue.Queue()
    sub = b.declare_subscriber(f"bench/ours{r}", lambda s: got.put(s.payload.to_bytes()))
    pub = a.declare_publisher(f"bench/ours{r}", **QOS)
    time.sleep(0.5)
    start = time.perf_counter()

    def consume():
        for _ in range(n):
            decode(got.get())
    t = threading.Thread(target=consume)
    t.start()
    for _ in range(n):
        pub.put(encode(chunk))
    t.join(120)
    ours_s = time.perf_counter() - start
    sub.undeclare()
    pub.undeclare()
    mb = len(frame) * n / 1e6
    return {"chunk_bytes": len(frame), "raw_MBps": mb / raw_s, "ours_MBps": mb / ours_s,
            "raw_chunks_per_s": n / raw_s, "ours_chunks_per_s": n / ours_s, "ours_over_raw": raw_s / ours_s}


def broadcast_latency(a, b, n: int) -> dict:
    spec = policy_spec("onehot", (2, 16, 16), 16, 4)
    learner_model, actor_model = build_model(spec), build_model(spec)
    got: queue.Queue = queue.Queue()
    latencies = []
    sub = b.declare_subscriber("bench/weights", lambda s: got.put(s.payload.to_bytes()))
    pub = a.declare_publisher("bench/weights", **QOS)
    time.sleep(0.5)
    size = 0
    for version in range(n):
        t0 = time.perf_counter()
        frame = encode(to_weights(learner_model, spec, version))
        size = len(frame)
        pub.put(frame)
        load_weights(actor_model, decode(got.get(timeout=10)))
        latencies.append(time.perf_counter() - t0)
        time.sleep(0.01)
    sub.undeclare()
    pub.undeclare()
    ms = np.array(latencies) * 1e3
    return {"weights_bytes": size, "latency_median_ms": float(np.median(ms)),
            "latency_p99_ms": float(np.percentile(ms, 99))}


def main() -> None:
    p = argparse.ArgumentParser(prog="python -m bench.transport", description=__doc__.split("\n\n")[0])
    p.add_argument("--chunks", type=int, default=300)
    p.add_argument("--broadcasts", type=int, default=200)
    p.add_argument("--rounds", type=int, default=3, help="alternating raw/ours chunk rounds; the median is reported")
    args = p.parse_args()
    port = free_port()
    router = subprocess.Popen([sys.executable, "-m", "plumbing.router", "--listen", f"tcp/127.0.0.1:{port}"],
                              stdout=subprocess.PIPE, text=True)
    try:
        router.stdout.readline()
        settings = ZenohSettings(connect=(f"tcp/127.0.0.1:{port}",))
        a, b = settings.open(), settings.open()
        try:
            tp = chunk_throughput(a, b, args.chunks, args.rounds)
            lat = broadcast_latency(a, b, args.broadcasts)
        finally:
            a.close()
            b.close()
    finally:
        router.terminate()
        router.wait(10)
    figures = {**tp, **lat}
    rows = [["raw put/subscribe (limit)", tp["raw_MBps"], tp["raw_chunks_per_s"], ""],
            ["chunks: encode+put+decode", tp["ours_MBps"], tp["ours_chunks_per_s"],
             f"{tp['ours_over_raw']:.2f} of raw"],
            ["weights: publish -> applied", "", "", f"median {lat['latency_median_ms']:.2f} ms, "
             f"p99 {lat['latency_p99_ms']:.2f} ms ({lat['weights_bytes']:,} bytes)"]]
    print(f"chunk frame {tp['chunk_bytes']:,} bytes, {args.chunks} chunks; {args.broadcasts} weight broadcasts; "
          f"chunk round with the median ratio of {args.rounds}: "
          + ", ".join(f"{tp[f'round{i + 1}_ours_over_raw']:.2f}" for i in range(args.rounds)))
    write("transport", figures, [target("ours_over_raw", ">=", 0.5), target("latency_p99_ms", "<", 50)], rows,
          ["path", "MB/s", "chunks/s", "note"])


if __name__ == "__main__":
    main()

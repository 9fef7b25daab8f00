"""Encode+decode throughput of a trajectory chunk, against a plain array copy.

The chunk is 64 envs × 128 steps with `rgb` observations for n=16 (about 6.6
MB). The limit is `arr.tobytes()` of the same arrays: one copy of every byte,
which is what any serialisation must at least do once.

    python -m bench.codec_throughput [--rounds 7] [--iters 20]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from bench.report import target, write
from protocol import TrajectoryChunk, decode, encode
from protocol.schema import to_map


def make_chunk(t=128, b=64, n=16) -> TrajectoryChunk:
    rng = np.random.default_rng(0)
    term = rng.random((t, b)) < 0.01
    return TrajectoryChunk(
        actor_id="bench", incarnation=1, seq=0, policy_version=0,
        obs=rng.integers(0, 256, size=(t, b, n, n, 3), dtype=np.uint8),
        actions=rng.integers(0, 4, size=(t, b)), options=rng.integers(0, 4, size=(t, b)),
        decisions=rng.random((t, b)) < 0.1, rewards=term.astype(np.float32), terminated=term,
        truncated=np.zeros((t, b), bool), logp_action=np.full((t, b), -1.386, np.float32),
        logp_option=np.zeros((t, b), np.float32), bootstrap_obs=rng.integers(0, 256, (b, n, n, 3), dtype=np.uint8),
        bootstrap_option=np.zeros(b, np.int64), bootstrap_decision=np.zeros(b, bool),
    )


def best_rate(fn, nbytes: int, rounds: int, iters: int) -> tuple[float, float]:
    """(median, best) MB/s over ``rounds`` rounds of ``iters`` calls."""
    fn()
    rates = []
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(iters):
            fn()
        rates.append(nbytes * iters / (time.perf_counter() - start) / 1e6)
    return statistics.median(rates), max(rates)


def main() -> None:
    p = argparse.ArgumentParser(prog="python -m bench.codec_throughput", description=__doc__.split("\n\n")[0])
    p.add_argument("--rounds", type=int, default=7)
    p.add_argument("--iters", type=int, default=20)
    args = p.parse_args()
    chunk = make_chunk()
    arrays = [v for v in to_map(chunk).values() if isinstance(v, np.ndarray)]
    payload = sum(a.nbytes for a in arrays)
    frame = encode(chunk)
    run = lambda fn: best_rate(fn, payload, args.rounds, args.iters)
    copy = run(lambda: [a.tobytes() for a in arrays])
    both = run(lambda: decode(encode(chunk)))
    enc = run(lambda: encode(chunk))
    dec = run(lambda: decode(frame))
    figures = {
        "payload_bytes": payload, "frame_bytes": len(frame),
        "copy_MBps": copy[0], "encode_decode_MBps": both[0], "encode_MBps": enc[0], "decode_MBps": dec[0],
        "encode_decode_vs_copy": both[0] / copy[0],
    }
    rows = [[name, med, best] for name, (med, best) in
            [("tobytes copy (limit)", copy), ("encode+decode", both), ("encode", enc), ("decode", dec)]]
    print(f"chunk: 64 envs x 128 steps, rgb n=16: {payload:,} payload bytes, {len(frame):,} frame bytes")
    write("codec_throughput", figures, [target("encode_decode_vs_copy", ">=", 0.5)], rows,
          ["operation", "median MB/s", "best MB/s"])


if __name__ == "__main__":
    main()

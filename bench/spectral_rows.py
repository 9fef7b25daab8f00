"""Seconds per thesis iteration with each distinct state and edge once (``--distinct``) against every row.

On a room much smaller than a batch most of a uniform batch repeats; the distinct batch runs the network
once per distinct state and edge, weighted by its count (``SpectralConfig.distinct``,
``spectral_worker.baselines.distinct``). Three settings that the project runs:

- ``classic``: the classic room at d=50, onehot read flat, batch 2,048 (``bench.spectral_accuracy``);
- ``n16``: the main job's spectral worker, n=16 onehot agent planes, its default batch of 1,024;
- ``n36``: the learned eigenoptions' frames, n=36 onehot agent planes, batch 4,096 (``bench.eigenoptions``).

Both trainers start from the same seed and alternate iteration by iteration, so that a change in the
machine's load hits both alike; the first iterations are a warm-up and not counted.

    python -m bench.spectral_rows [--iterations 20] [--rooms classic,n16,n36]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import torch

from actors.fourrooms import make_layout
from bench.report import target, write
from bench.spectral_accuracy import ROOM_SETTINGS
from spectral_worker.train import ExactSampler, SpectralConfig, SpectralTrainer

# name: (layout, size, k, batch, extra SpectralConfig settings, agent-only observations)
SETTINGS = {
    "classic": ("classic", None, 50, 2048,
                {k: v for k, v in ROOM_SETTINGS["classic"].items() if k != "distinct"}, False),
    "n16": ("thesis", 16, 8, 1024, {}, True),
    "n36": ("thesis", 36, 8, 4096, {}, True),
}
WARMUP = 3
# The classic room draws 2,048 rows from 104 states, so the distinct batch should be several times faster
# there; on the two thesis rooms it must at least not be slower (the row sort costs something).
TARGETS = {"classic": 3.0, "n16": 1.0, "n36": 1.0}


def measure(name: str, iterations: int) -> dict:
    layout, size, k, batch, extra, agent_only = SETTINGS[name]
    room = make_layout(layout, size)
    sampler = ExactSampler(room, "onehot", agent_only=agent_only)
    trainers = {distinct: SpectralTrainer("onehot", sampler.obs.shape[1:], room.size,
                                          SpectralConfig(k=k, seed=0, state_batch=batch, edge_batch=batch,
                                                         distinct=distinct, **extra))
                for distinct in (False, True)}
    seconds = {False: [], True: []}
    for i in range(WARMUP + iterations):
        for distinct, trainer in trainers.items():
            t0 = time.perf_counter()
            trainer.step(sampler)
            if i >= WARMUP:
                seconds[distinct].append(time.perf_counter() - t0)
    once, every = statistics.median(seconds[True]), statistics.median(seconds[False])
    return {"states": len(sampler.obs), "batch": batch, "every_row_s": every, "distinct_s": once,
            "speedup": every / once}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.spectral_rows", description=__doc__.split("\n\n")[0])
    p.add_argument("--rooms", default=",".join(SETTINGS), help="comma list of " + ", ".join(SETTINGS))
    p.add_argument("--iterations", type=int, default=20, help="timed iterations per trainer, after the warm-up")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    args = p.parse_args(argv)
    rooms = [r for r in args.rooms.split(",") if r]
    unknown = [r for r in rooms if r not in SETTINGS]
    if unknown or not rooms:
        p.error(f"--rooms: unknown {', '.join(unknown) or '(none given)'}; choose from {', '.join(SETTINGS)}")
    if args.iterations < 1:
        p.error(f"--iterations must be at least 1, got {args.iterations}")
    torch.set_num_threads(args.threads)
    figures, rows, targets = {}, [], []
    for name in rooms:
        print(f"{name}: {args.iterations} iterations each, after {WARMUP} of warm-up ...", file=sys.stderr, flush=True)
        r = measure(name, args.iterations)
        figures.update({f"{name}_{key}": value for key, value in r.items()})
        rows.append([name, r["states"], r["batch"], r["every_row_s"], r["distinct_s"], r["speedup"]])
        targets.append(target(f"{name}_speedup", ">=", TARGETS[name]))
    write("spectral_rows", figures, targets, rows,
          ["room", "states", "batch", "every row s/it", "distinct s/it", "speedup"])
    return 0


if __name__ == "__main__":
    sys.exit(main())

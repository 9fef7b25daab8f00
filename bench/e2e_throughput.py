"""Env-steps/s consumed by the learner: distributed service vs the in-process trainer.

Same config for both (n=16 stochastic, onehot, TRHPO k=4, 4096-step batches):
the in-process trainer (one process, 64 envs, 2 torch threads) against router
+ learner + 2 actors (64 envs × 32-step chunks each, one chunk per version)
launched from deploy/process-compose.yaml by the bundled runner, on this
machine, in one run: ``--rounds`` alternating pairs of runs, compared by their
medians, since this machine drifts. The first update of each run is a
warm-up and not counted.
The distributed time is split into acting and publishing (actors), waiting,
decoding and updating (learner). The deploy file's spectral worker is left
out (``deploy up router learner actor``): it learns from the edges, which
the in-process trainer does not. The learner broadcasts each new policy
before it fits the values, so the actors' collection overlaps that fit.

    python -m bench.e2e_throughput [--updates 30] [--rounds 3]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.report import target, write
from learner.config import TrainConfig
from learner.trainer import Trainer
from plumbing.runtime import free_port

ROOT = Path(__file__).resolve().parents[1]
CONFIG = dict(size=16, mode="stochastic", obs="onehot", algo="trhpo", options=4, batch_steps=4096)


def in_process(updates: int) -> dict:
    trainer = Trainer(TrainConfig(num_envs=64, threads=2, seed=0, **CONFIG))
    trainer.train_update()
    t0 = time.perf_counter()
    for _ in range(updates):
        trainer.train_update()
    wall = time.perf_counter() - t0
    return {"steps_per_s": updates * CONFIG["batch_steps"] / wall, "wall_s": wall,
            "acting_s": trainer.timers.acting, "updating_s": trainer.timers.updating}


def _events(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.startswith("{")]


def distributed(updates: int) -> dict:
    port = free_port()
    env = {**os.environ, "EIGENHRL_RUN_ID": "e2e", "EIGENHRL_ZENOH_CONNECT": f"tcp/127.0.0.1:{port}",
           "EIGENHRL_ZENOH_LISTEN": f"tcp/127.0.0.1:{port}", "EIGENHRL_SIZE": "16", "EIGENHRL_MODE": "stochastic",
           "EIGENHRL_OBS": "onehot", "EIGENHRL_LEARNER_ALGO": "trhpo", "EIGENHRL_LEARNER_BATCH_STEPS": "4096",
           "EIGENHRL_LEARNER_TOTAL_UPDATES": str(updates + 1), "EIGENHRL_LEARNER_EVAL_EVERY": "1000000",
           "EIGENHRL_ACTOR_NUM_ENVS": "64", "EIGENHRL_ACTOR_CHUNK_STEPS": "32", "EIGENHRL_RERUN": "off",
           "EIGENHRL_LEARNER_EVAL_EPISODES": "16"}
    with tempfile.TemporaryDirectory() as tmp:
        # the trajectory path only: the spectral worker would take CPU the in-process trainer does not pay for
        subprocess.run([sys.executable, "-m", "deploy", "up", "-f", str(ROOT / "deploy" / "process-compose.yaml"),
                        "router", "learner", "actor"],
                       cwd=tmp, env=env, check=True, timeout=1800, stdout=subprocess.DEVNULL)
        logs = Path(tmp) / "runs" / "e2e" / "logs"
        learner = _events(logs / "learner.log")
        actors = [_events(logs / f"actor-{i}.log") for i in range(2)]
    ups = [e for e in learner if e["event"] == "update"]
    wall = ups[-1]["ts"] - ups[0]["ts"]
    stopped = [e for e in learner if e["event"] == "stopped"][-1]
    a_stop = [[e for e in a if e["event"] == "stopped"][-1] for a in actors]
    return {"steps_per_s": (ups[-1]["env_steps"] - ups[0]["env_steps"]) / wall, "wall_s": wall,
            "learner_updating_s": stopped["updating_s"], "learner_waiting_s": stopped["waiting_s"],
            "learner_decode_s": stopped["decode_s"],
            "actors_acting_s": sum(a["acting_s"] for a in a_stop),
            "actors_publish_s": sum(a["publish_s"] for a in a_stop),
            "actors_waiting_s": sum(a["waiting_s"] for a in a_stop),
            "chunks_received": stopped["received"], "chunks_trained": stopped.get("trained", 0),
            "chunks_stale": stopped.get("dropped_stale", 0)}


def _median_run(runs: list[dict]) -> dict:
    """The run with the median throughput (its time split comes with it)."""
    return sorted(runs, key=lambda r: r["steps_per_s"])[len(runs) // 2]


def main() -> None:
    p = argparse.ArgumentParser(prog="python -m bench.e2e_throughput", description=__doc__.split("\n\n")[0])
    p.add_argument("--updates", type=int, default=30)
    p.add_argument("--rounds", type=int, default=3, help="alternating in-process / distributed runs")
    args = p.parse_args()
    locals_, dists = [], []
    for r in range(args.rounds):  # alternate, since this machine drifts; compare medians
        locals_.append(in_process(args.updates))
        dists.append(distributed(args.updates))
        print(f"round {r + 1}: in-process {locals_[-1]['steps_per_s']:,.0f}, "
              f"distributed {dists[-1]['steps_per_s']:,.0f} env-steps/s", flush=True)
    local = _median_run(locals_)
    dist = _median_run(dists)
    figures = {**{f"inprocess_{k}": v for k, v in local.items()}, **{f"distributed_{k}": v for k, v in dist.items()},
               "distributed_over_inprocess": dist["steps_per_s"] / local["steps_per_s"],
               **{f"round{i + 1}_ratio": d["steps_per_s"] / lo["steps_per_s"]
                  for i, (lo, d) in enumerate(zip(locals_, dists))}}
    rows = [["in-process", local["steps_per_s"], local["wall_s"], f"acting {local['acting_s']:.1f}s, "
             f"updating {local['updating_s']:.1f}s"],
            ["distributed", dist["steps_per_s"], dist["wall_s"],
             f"actors acting {dist['actors_acting_s']:.1f}s publish {dist['actors_publish_s']:.1f}s "
             f"wait {dist['actors_waiting_s']:.1f}s; learner update {dist['learner_updating_s']:.1f}s "
             f"wait {dist['learner_waiting_s']:.1f}s decode {dist['learner_decode_s']:.2f}s"]]
    print(f"{args.updates} updates of 4096 steps, n=16 stochastic onehot TRHPO k=4; median of {args.rounds} rounds")
    write("e2e_throughput", figures, [target("distributed_over_inprocess", ">=", 0.9)], rows,
          ["setup", "env-steps/s consumed", "wall s", "time split"])


if __name__ == "__main__":
    main()

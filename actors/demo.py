"""Step the batched four-room env with random actions and report throughput.

This is the embedded default job until training lands: it shows the
environment working and how fast it runs on this machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from .fourrooms import LAYOUTS, MODES, OBS_KINDS, FourRoomsVectorEnv


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m actors.demo",
        description="Four-room demo: step B batched environments with a uniform random policy "
        "and print env-steps/s and episode statistics.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--size", type=int, default=None,
                   help="grid side incl. walls (even >= 8; default 16, 13 for classic)")
    p.add_argument("--mode", choices=MODES, default="stochastic")
    p.add_argument("--obs", choices=OBS_KINDS, default="coords")
    p.add_argument("--layout", choices=LAYOUTS, default="thesis")
    p.add_argument("--num-goals", type=int, default=1)
    p.add_argument("--max-steps", type=int, default=None, help="episode step limit (default 10 x free cells)")
    p.add_argument("--num-envs", type=int, default=1024, help="batch size B")
    p.add_argument("--seconds", type=float, default=5.0, help="how long to run")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    return p


def run(args: argparse.Namespace) -> dict:
    env = FourRoomsVectorEnv(
        num_envs=args.num_envs, size=args.size, mode=args.mode, obs=args.obs, layout=args.layout,
        num_goals=args.num_goals, max_steps=args.max_steps,
    )
    rng = np.random.default_rng(args.seed)
    env.reset(seed=args.seed)
    room = env.room
    print(f"four-room demo: {room.name} ({room.num_free} free cells), mode={args.mode}, obs={args.obs}, "
          f"B={args.num_envs}, {args.seconds:.0f}s", flush=True)
    steps = episodes = successes = 0
    lengths = optimal = 0
    start = last = time.perf_counter()
    while (now := time.perf_counter()) - start < args.seconds:
        _, _, _, _, info = env.step(rng.integers(0, 4, size=args.num_envs))
        steps += args.num_envs
        if "episode" in info:
            done, ep = info["_episode"], info["episode"]
            episodes += int(done.sum())
            successes += int(ep["r"][done].sum())
            lengths += int(ep["l"][done].sum())
            optimal += int(ep["optimal_steps"][done].sum())
        if now - last >= 1.0:
            last = now
            print(f"  {now - start:5.1f}s  {steps / (now - start):12,.0f} env-steps/s  episodes {episodes:,}",
                  flush=True)
    elapsed = time.perf_counter() - start
    summary = {
        "env_steps": steps,
        "seconds": round(elapsed, 3),
        "env_steps_per_s": round(steps / elapsed),
        "episodes": episodes,
        "success_rate": round(successes / episodes, 4) if episodes else None,
        "mean_episode_length": round(lengths / episodes, 1) if episodes else None,
        "mean_optimal_steps": round(optimal / episodes, 1) if episodes else None,
    }
    return summary


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        summary = run(args)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary))
    else:
        print("summary: " + ", ".join(f"{k}={v}" for k, v in summary.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Steps per second of the batched four-room env against gymnasium's SyncVectorEnv.

Random actions, one core (the process pins itself), for B in {1, 64, 1024,
4096} and `coords` and `rgb` observations, beside SyncVectorEnv over the single
env at the same B and, as the limit, a bare numpy loop of the same move /
wall / goal / coords-observation logic without resets or infos.

    python -m bench.env_throughput [--seconds 1.0] [--size 16]
"""

from __future__ import annotations

import argparse
import time
from functools import partial

import gymnasium as gym
import numpy as np

from actors.fourrooms import FourRoomsEnv, FourRoomsVectorEnv
from bench.report import pin_to_one_core, target, write

BATCHES = (1, 64, 1024, 4096)


def rate(step, batch: int, seconds: float, actions: np.ndarray) -> float:
    """env-steps/s of ``step(actions[i])`` run for about ``seconds``."""
    for i in range(3):
        step(actions[i % len(actions)])
    n, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        for _ in range(8):
            step(actions[n % len(actions)])
            n += 1
    return n * batch / elapsed


def numpy_limit(size: int, batch: int, seconds: float, actions: np.ndarray) -> float:
    env = FourRoomsVectorEnv(num_envs=batch, size=size)
    env.reset(seed=0)
    free, moves = ~env.room.walls.ravel(), env._moves
    agent, goal = env.agent, env.goals[:, 0]
    rc = np.stack(np.divmod(np.arange(size * size), size), axis=1)

    def step(a):
        new = agent + moves[a]
        np.copyto(agent, new, where=free[new])
        return np.concatenate([rc[agent], rc[goal]], axis=1), agent == goal
    return rate(step, batch, seconds, actions)


def main() -> None:
    p = argparse.ArgumentParser(prog="python -m bench.env_throughput", description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=1.0, help="measuring time per configuration")
    p.add_argument("--size", type=int, default=16)
    args = p.parse_args()
    cpu = pin_to_one_core()
    print(f"pinned to cpu {cpu}; n={args.size}; {args.seconds}s per configuration")
    rng = np.random.default_rng(0)
    figures, rows = {}, []
    for obs in ("coords", "rgb"):
        for b in BATCHES:
            actions = rng.integers(0, 4, size=(64, b))
            vec = FourRoomsVectorEnv(num_envs=b, size=args.size, obs=obs)
            vec.reset(seed=0)
            batched = rate(vec.step, b, args.seconds, actions)
            sync = gym.vector.SyncVectorEnv([partial(FourRoomsEnv, size=args.size, obs=obs)] * b)
            sync.reset(seed=0)
            synced = rate(sync.step, b, args.seconds, actions)
            sync.close()
            figures[f"batched_{obs}_B{b}"] = batched
            figures[f"sync_{obs}_B{b}"] = synced
            figures[f"ratio_{obs}_B{b}"] = batched / synced
            rows.append([obs, b, batched, synced, batched / synced])
    limit = numpy_limit(args.size, 4096, args.seconds, rng.integers(0, 4, size=(64, 4096)))
    figures["numpy_loop_coords_B4096"] = limit
    figures["batched_vs_numpy_loop_coords_B4096"] = figures["batched_coords_B4096"] / limit
    rows.append(["numpy loop (limit)", 4096, limit, "", ""])
    write("env_throughput", figures, [
        target("batched_coords_B4096", ">=", 10_000_000),
        target("ratio_coords_B4096", ">=", 50),
    ], rows, ["obs", "B", "batched steps/s", "SyncVectorEnv steps/s", "ratio"])


if __name__ == "__main__":
    main()

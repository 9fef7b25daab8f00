"""Torch threads of the in-process trainer: 1 against 2, alone and beside one busy process.

The default trainer (n=16 stochastic onehot, TRHPO k=4, 64 envs, 4,096-step
batches) runs a few updates at each setting in this one process; the busy
neighbour is a spawned single-threaded process that burns CPU meanwhile, as
another job on a shared laptop would. libgomp spin-waits at its barriers, so
a 2-thread team that shares its cores with a busy thread can collapse; the
table shows by how much. The defaults follow the setting whose worst case is
best: ``TrainConfig.threads`` for the in-process trainer, and
``plumbing.runtime.fit_threads`` for a service's ``--threads 0``.

    python -m bench.threads [--updates 6]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import time

from bench.report import target, write
from learner.config import TrainConfig
from learner.trainer import Trainer


def burn(stop) -> None:
    """A busy single-threaded neighbour (the load this benchmark is about)."""
    x = 0
    while not stop.is_set():
        for _ in range(100_000):
            x += 1


def steps_per_s(trainer: Trainer, threads: int, updates: int) -> float:
    import torch

    torch.set_num_threads(threads)
    trainer.train_update()  # warm-up at this thread count
    walls = []
    for _ in range(updates):
        t0 = time.perf_counter()
        trainer.train_update()
        walls.append(time.perf_counter() - t0)
    return trainer.cfg.batch_steps / statistics.median(walls)


def main() -> None:
    p = argparse.ArgumentParser(prog="python -m bench.threads", description=__doc__.split("\n\n")[0])
    p.add_argument("--updates", type=int, default=6)
    args = p.parse_args()
    trainer = Trainer(TrainConfig(threads=1, seed=0))
    figures = {}
    for neighbour in ("alone", "busy"):
        ctx = mp.get_context("spawn")
        stop = ctx.Event()
        proc = ctx.Process(target=burn, args=(stop,), daemon=True) if neighbour == "busy" else None
        if proc:
            proc.start()
            time.sleep(1.0)
        try:
            for threads in (1, 2):
                figures[f"{neighbour}_{threads}t_steps_per_s"] = steps_per_s(trainer, threads, args.updates)
        finally:
            if proc:
                stop.set()
                proc.join(10)
    for t in (1, 2):
        figures[f"busy_over_alone_{t}t"] = figures[f"busy_{t}t_steps_per_s"] / figures[f"alone_{t}t_steps_per_s"]
    figures["alone_2t_over_1t"] = figures["alone_2t_steps_per_s"] / figures["alone_1t_steps_per_s"]
    figures["busy_1t_over_2t"] = figures["busy_1t_steps_per_s"] / figures["busy_2t_steps_per_s"]
    rows = [[f"{t} thread(s)", figures[f"alone_{t}t_steps_per_s"], figures[f"busy_{t}t_steps_per_s"],
             figures[f"busy_over_alone_{t}t"]] for t in (1, 2)]
    print(f"n=16 stochastic onehot, TRHPO k=4, {TrainConfig().batch_steps:,}-step batches, median of "
          f"{args.updates} updates; busy = one single-threaded CPU burner beside it")
    # the chosen default of 1 thread must not lose much alone and must not collapse beside a busy process
    write("threads", figures, [target("busy_over_alone_1t", ">=", 0.7), target("busy_1t_over_2t", ">=", 1.0)],
          rows, ["setting", "alone env-steps/s", "busy env-steps/s", "busy / alone"])


if __name__ == "__main__":
    main()

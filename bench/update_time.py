"""Seconds per update and env-steps/s of learning: TRPO vs TRHPO (k=4), one run.

Both use the same encoder and a 16k-step batch on n=16 stochastic; each
trains for a few updates (the first, a warm-up, is not counted), the two
alternating update by update.

    python -m bench.update_time [--obs onehot] [--encoder mlp|cnn|keypoints] [--updates 6] [--threads 1]
"""

from __future__ import annotations

import argparse
import statistics
import time

from bench.report import target, write
from learner.config import TrainConfig
from learner.trainer import Trainer
from protocol.models import default_encoder


def measure(args) -> dict[str, dict]:
    """Both trainers warmed up, then their updates alternated, so that a change in the machine's load
    hits TRPO and TRHPO alike."""
    trainers = {algo: Trainer(TrainConfig(algo=algo, obs=args.obs, encoder=args.encoder, options=4,
                                          batch_steps=16384, num_envs=64, threads=args.threads, seed=0))
                for algo in ("trpo", "trhpo")}
    for trainer in trainers.values():
        trainer.train_update()
    samples = {algo: {"update_s": [], "acting_s": [], "wall_s": []} for algo in trainers}
    for _ in range(args.updates):
        for algo, trainer in trainers.items():
            t0 = time.perf_counter()
            stats = trainer.train_update()
            samples[algo]["wall_s"].append(time.perf_counter() - t0)
            samples[algo]["update_s"].append(stats["update_s"])
            samples[algo]["acting_s"].append(stats["acting_s"])
    median = statistics.median
    return {algo: {"update_s": median(s["update_s"]), "acting_s": median(s["acting_s"]),
                   "steps_per_s": 16384 / median(s["wall_s"])} for algo, s in samples.items()}


def main() -> None:
    p = argparse.ArgumentParser(prog="python -m bench.update_time", description=__doc__.split("\n\n")[0])
    p.add_argument("--obs", default="onehot", choices=["coords", "onehot", "rgb"])
    p.add_argument("--encoder", default=None, choices=["mlp", "cnn", "keypoints"],
                   help="default: the policy's (mlp for coords, keypoints for onehot and rgb)")
    p.add_argument("--updates", type=int, default=6)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    res = measure(args)
    figures = {f"{algo}_{k}": v for algo, r in res.items() for k, v in r.items()}
    figures["trhpo_over_trpo_update_s"] = res["trhpo"]["update_s"] / res["trpo"]["update_s"]
    rows = [[algo, r["update_s"], r["acting_s"], r["steps_per_s"]] for algo, r in res.items()]
    encoder = args.encoder or default_encoder(args.obs)
    print(f"16,384-step batch, n=16 stochastic, obs={args.obs}, encoder={encoder}, {args.threads} torch thread(s)")
    default = args.obs == "onehot" and encoder == default_encoder("onehot")
    name = "update_time" if default else f"update_time_{args.obs}_{encoder}"
    write(name, figures, [target("trhpo_over_trpo_update_s", "<=", 2.0)], rows,
          ["algo", "update s", "acting s", "env-steps/s of learning"])


if __name__ == "__main__":
    main()

"""Seconds per n=36 update: the keypoints' coordinate-pair path against the direct path, in one run.

Two trainers with bench.eigenoptions' exact method and batch (n=36
stochastic onehot, 1,024 envs, 64k-step batches, k=4 task options and 4
eigenoptions, φ of the agent's and the goal's cell as inputs), the same seed.
One computes the keypoints' positions once per coordinate pair and gathers
them (nets/keypoints.py), the other over every step's profiles. They are the
same function: the bench reports the largest difference of their untrained
log-probabilities on 8,192 fresh states. After a warm-up update each, their
updates alternate, so a change in the machine's load hits both alike; the
figures are medians.

    OMP_NUM_THREADS=1 python -m bench.keypoint_pairs [--updates 4] [--size 36]
"""

from __future__ import annotations

import argparse
import statistics

import torch

from actors.fourrooms import FourRoomsVectorEnv
from bench.report import target, write
from learner.config import TrainConfig
from learner.trainer import Trainer

PATHS = ("pairs", "direct")


def trainers(size: int) -> dict[str, Trainer]:
    cfg = TrainConfig(size=size, mode="stochastic", obs="onehot", num_envs=1024, batch_steps=65536,
                      entropy_weight=0.01, eigenoptions="exact", eigenfunctions=2, eigen_uses="both", threads=1,
                      seed=0)
    out = {path: Trainer(cfg) for path in PATHS}
    out["direct"].model.keypoint_pairs = False
    return out


def logp_difference(models: dict[str, Trainer]) -> float:
    """The largest |Δ log π| of the gate and the options between the two paths, on 8,192 fresh states."""
    obs, _ = FourRoomsVectorEnv(num_envs=8192, **models["pairs"].learner.env_options).reset(seed=1)
    x = models["pairs"].model.preprocess(obs)
    with torch.no_grad():
        out = [(t.model.gate_logp(x), t.model.option_logp(x)) for t in models.values()]
    return max((a - b).abs().max().item() for a, b in zip(*out))


def main() -> None:
    p = argparse.ArgumentParser(prog="python -m bench.keypoint_pairs", description=__doc__.split("\n\n")[0])
    p.add_argument("--updates", type=int, default=4, help="timed updates per path, after one warm-up")
    p.add_argument("--size", type=int, default=36)
    args = p.parse_args()
    torch.set_num_threads(1)
    models = trainers(args.size)
    difference = logp_difference(models)
    for t in models.values():
        t.train_update()
    samples = {path: {"update_s": [], "acting_s": []} for path in PATHS}
    for i in range(args.updates):
        for path, t in models.items():
            stats = t.train_update()
            for k in samples[path]:
                samples[path][k].append(stats[k])
            print(f"update {i + 1}/{args.updates} {path}: {stats['update_s']:.1f} s updating, "
                  f"{stats['acting_s']:.1f} s acting", flush=True)
    med = {path: {k: statistics.median(v) for k, v in s.items()} for path, s in samples.items()}
    figures = {f"{path}_{k}": v for path, m in med.items() for k, v in m.items()}
    figures["update_speedup"] = med["direct"]["update_s"] / med["pairs"]["update_s"]
    figures["acting_speedup"] = med["direct"]["acting_s"] / med["pairs"]["acting_s"]
    figures["untrained_max_logp_difference"] = difference
    print(f"n={args.size} stochastic onehot, 65,536-step batch, exact eigenoptions and φ inputs, 1 torch thread")
    write("keypoint_pairs", figures,
          [target("update_speedup", ">=", 2.0), target("untrained_max_logp_difference", "<=", 1e-5)],
          [[path, m["update_s"], m["acting_s"]] for path, m in med.items()], ["path", "update s", "acting s"])


if __name__ == "__main__":
    main()

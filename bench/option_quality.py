"""Option quality with exact φ: each eigenoption's ``raises`` and ``optimal`` after training, per setting.

The issue's measure (learner/eigenoptions.py ``raising_shares``): the share of an eigenoption's cells, over 4
fixed goals, where its greedy step lands on a cell of higher signed φ; target ≥ 0.9 for every eigenoption,
with exact φ. Two rooms:

- ``n8``: n=8 stochastic coords, 2 task options and the 2 eigenoptions of φ_2 (m=1), 150 updates of 1,024
  steps: the slow tests' fixture, run longer;
- ``n16``: the main job's room (n=16 stochastic onehot, keypoints), 4 task options and the 4 eigenoptions of
  m=2, 2,998,272 env steps (732 updates), as ``learner.local`` runs it by default.

Settings (``SETTINGS``), each one run per room and seed from the same seed:

- ``before``: the eigenoptions as they were trained up to stop 41, entropy weight 0.01, reading the whole
  observation, their keypoints statistics running (``--eigen-calibration running``);
- ``entropy``: entropy weight 0.3, statistics running;
- ``agent``: entropy weight 0.3, and the eigenoptions read the agent's part of the observation alone
  (``--eigen-view agent``), statistics running;
- ``defaults``: the learner's defaults: entropy weight 0.3 (since stop 43), the whole observation, the
  eigenoptions' keypoints statistics held after the first batch (``--eigen-calibration first``), and since stop
  45 one env in 16 set apart for the eigenoptions (``--eigen-explore 0.0625``);
- ``held``: the defaults of stop 42, entropy weight 0.01 with the statistics held (n=8 reads coords, which
  have no keypoints, so there it is ``before``);
- ``agent-first``: ``agent`` with the statistics held;
- ``entropy-first``: ``entropy`` with the statistics held, the gate choosing in every env: the defaults of
  stops 43–44.

Every setting but ``defaults`` pins ``--eigen-explore 0``, so each gives back the rows it gave when measured.

Beside them, each run's untrained policy (its first evaluation) and the task's success and steps/optimal at
the end, so that a gain in option quality that costs the task shows.

    python -m bench.option_quality [--rooms n8,n16] [--seeds 3] [--workers 2]
        [--settings before,entropy,agent,defaults,held,agent-first,entropy-first]
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

from bench.report import target, write

ROOMS = {
    "n8": ({"size": 8, "mode": "stochastic", "obs": "coords", "num_envs": 32, "batch_steps": 1024,
            "eval_episodes": 32, "options": 2, "eigenfunctions": 1, "max_kl": 0.02}, 150),
    "n16": ({"eigenfunctions": 2}, 732),
}
NO_EXPLORE = {"eigen_explore": 0.0}  # the gate chose in every env, as in every setting measured before stop 45
SETTINGS = {
    "before": {"eigen_entropy_weight": 0.01, "eigen_view": "full", "eigen_calibration": "running", **NO_EXPLORE},
    "entropy": {"eigen_entropy_weight": 0.3, "eigen_view": "full", "eigen_calibration": "running", **NO_EXPLORE},
    "agent": {"eigen_entropy_weight": 0.3, "eigen_view": "agent", "eigen_calibration": "running", **NO_EXPLORE},
    "defaults": {},
    "held": {"eigen_entropy_weight": 0.01, "eigen_calibration": "first", **NO_EXPLORE},
    "agent-first": {"eigen_entropy_weight": 0.3, "eigen_view": "agent", "eigen_calibration": "first", **NO_EXPLORE},
    "entropy-first": {"eigen_entropy_weight": 0.3, "eigen_calibration": "first", **NO_EXPLORE},
}
TARGET = 0.9  # the issue's, for every eigenoption


def run(room: str, setting: str, seed: int, threads: int) -> dict:
    import torch

    from learner.config import TrainConfig
    from learner.trainer import Trainer

    torch.set_num_threads(threads)
    settings, updates = ROOMS[room]
    cfg = TrainConfig(**settings, **SETTINGS[setting], eigenoptions="exact", seed=seed,
                      total_steps=updates * TrainConfig(**settings).batch_steps)
    t = Trainer(cfg)
    before = t.evaluate()
    for _ in range(updates):
        t.train_update()
    after = t.evaluate()
    e = 2 * cfg.eigenfunctions
    print(f"{room} {setting} seed {seed}: raises " + ", ".join(f"{after[f'eigen{j}.raises']:.3f}" for j in range(e)),
          file=sys.stderr, flush=True)
    return {"room": room, "setting": setting, "seed": seed, "env_steps": t.env_steps, "eigenoptions": e,
            "raises": [after[f"eigen{j}.raises"] for j in range(e)],
            "optimal": [after[f"eigen{j}.optimal"] for j in range(e)],
            "raises_untrained": [before[f"eigen{j}.raises"] for j in range(e)],
            "success": after["success_rate"], "ratio": after["ratio_to_optimal"],
            "success_untrained": before["success_rate"], "ratio_untrained": before["ratio_to_optimal"]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.option_quality", description=__doc__.split("\n\n")[0])
    p.add_argument("--rooms", default=",".join(ROOMS), help="comma list of " + ", ".join(ROOMS))
    p.add_argument("--settings", default=",".join(SETTINGS), help="comma list of " + ", ".join(SETTINGS))
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch threads per run")
    p.add_argument("--workers", type=int, default=1, help="runs at once, one process each")
    p.add_argument("--name", default="option_quality", help="results file bench/results/<name>.json")
    args = p.parse_args(argv)
    rooms, settings = args.rooms.split(","), args.settings.split(",")
    for given, known, flag in ((rooms, ROOMS, "--rooms"), (settings, SETTINGS, "--settings")):
        if unknown := [x for x in given if x not in known]:
            p.error(f"{flag}: unknown {', '.join(unknown)}; choose from {', '.join(known)}")
    if args.seeds < 1 or args.workers < 1 or args.threads < 1:
        p.error("--seeds, --workers and --threads must be at least 1")
    jobs = [(r, s, seed, args.threads) for r in rooms for seed in range(args.first_seed, args.first_seed + args.seeds)
            for s in settings]
    print(f"{len(jobs)} runs, {args.workers} at a time ...", file=sys.stderr, flush=True)
    if args.workers == 1:
        results = [run(*job) for job in jobs]
    else:
        with ProcessPoolExecutor(args.workers, mp_context=get_context("spawn")) as pool:
            results = list(pool.map(run, *zip(*jobs)))
    figures, rows, targets = {}, [], []
    for r in results:
        key = f"{r['room']}.{r['setting']}.s{r['seed']}"
        for j, (share, best) in enumerate(zip(r["raises"], r["optimal"])):
            figures[f"{key}.eigen{j}.raises"] = share
            figures[f"{key}.eigen{j}.optimal"] = best
        figures.update({f"{key}.min_raises": min(r["raises"]), f"{key}.success": r["success"],
                        f"{key}.ratio": r["ratio"], f"{key}.untrained_ratio": r["ratio_untrained"],
                        f"{key}.untrained_min_raises": min(r["raises_untrained"])})
        rows.append([r["room"], r["setting"], r["seed"], r["env_steps"],
                     " ".join(f"{v:.3f}" for v in r["raises"]), min(r["raises"]),
                     " ".join(f"{v:.3f}" for v in r["raises_untrained"]),
                     f"{r['success']:.3f} / {r['ratio']:.2f}",
                     f"{r['success_untrained']:.3f} / {r['ratio_untrained']:.2f}"])
    for room in rooms:
        for s in settings:
            mins = [min(r["raises"]) for r in results if (r["room"], r["setting"]) == (room, s)]
            figures[f"{room}.{s}.min_raises"] = min(mins)  # over every eigenoption and seed
            figures[f"{room}.{s}.mean_raises"] = sum(sum(r["raises"]) / len(r["raises"]) for r in results
                                                     if (r["room"], r["setting"]) == (room, s)) / len(mins)
            targets.append(target(f"{room}.{s}.min_raises", ">=", TARGET))
    write(args.name, figures, targets, rows,
          ["room", "setting", "seed", "env steps", "raises per eigenoption", "min", "untrained raises",
           "success / steps-opt", "untrained"])
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Wall time and env steps to the target: the deployed service against the in-process trainer.

For each seed it runs, one after the other (never side by side, so each has
the host to itself):

- the service as the README's main job runs it: ``python -m deploy up`` with
  the bundled runner and ``deploy/process-compose.yaml`` as shipped (router,
  learner, two actors, spectral worker, Rerun recordings), with only the seed
  and run id set;
- ``python -m learner.local`` with the same settings (the TrainConfig
  defaults, the deploy file's stop rule, success >= 0.95 and
  steps/optimal <= 1.2 over two consecutive evaluations, and ``--actors``
  set to the deploy file's actor replicas), alone. Its envs are then split
  and seeded as the service's actors are, and it learns from the same
  batches: when no chunk is lost or stale, both reach the target after the
  same env steps, and the wall ratio is the service's cost.

Wall time is from launch to the learner's ``finished`` event (service) or to
the process' exit (in-process). The learner's median update time inside the
service is compared with the in-process run's, which had nothing else
running. The untrained policy's figures (each curve's update-0 evaluation)
are reported beside the final ones, and so is the spectral worker's
block-aware score when the learner finished.

    python -m bench.service_to_target [--seeds 3] [--timeout 900]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from bench.report import RESULTS, target, write
from deploy.compose import load
from plumbing.runtime import read_events

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy" / "process-compose.yaml"
STOP = {"success": 0.95, "ratio": 1.2}  # the deploy file's stop rule


def run_service(seed: int, run_id: str, timeout: float) -> dict:
    env = {**os.environ, "EIGENHRL_RUN_ID": run_id,
           **{f"EIGENHRL_{process}_SEED": str(seed) for process in ("LEARNER", "ACTOR", "SPECTRAL")}}
    log = RESULTS / "service_to_target" / f"{run_id}.deploy.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    with open(log, "w") as out:
        proc = subprocess.run([sys.executable, "-m", "deploy", "up", "--engine", "builtin", "-f", str(DEPLOY)],
                              cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT, timeout=timeout)
    total = time.time() - t0
    logs = ROOT / "runs" / run_id / "logs"
    finished = read_events(logs / "learner.log", "finished")
    if proc.returncode != 0 or not finished:
        raise RuntimeError(f"service seed {seed} did not finish (exit {proc.returncode}); see {log} and {logs}")
    fin = finished[-1]
    events = [e for e in read_events(logs / "learner.log", "update") if "update_s" in e]
    updates = [e["update_s"] for e in events]
    spectral = [e for e in read_events(logs / "spectral.log", "eval") if e["ts"] <= fin["ts"] + 1e-3]
    return {"wall_s": fin["ts"] - t0, "total_s": total, "env_steps": fin["env_steps"], "reached": fin["target_reached"],
            "final": fin["final"], "untrained": fin["untrained"], "update_s": statistics.median(updates),
            "update_cpu_s": statistics.median(e.get("update_cpu_s", float("nan")) for e in events),
            "spectral_score": spectral[-1]["mean_score"] if spectral else float("nan"),
            "spectral_iterations": spectral[-1]["iteration"] if spectral else 0,
            # chunks acted on a superseded version: their envs moved on, so the batches leave learner.local's
            "dropped_stale": events[-1].get("dropped_stale", 0) if events else 0}


def deployed_actors() -> int:
    """The actor replicas the deploy file starts."""
    return load(DEPLOY, {"EIGENHRL_RUN_ID": "bench"}).processes["actor"].replicas


def run_local(seed: int, out: Path, timeout: float) -> dict:
    cmd = [sys.executable, "-m", "learner.local", "--seed", str(seed), "--out", str(out),
           "--target-success", str(STOP["success"]), "--target-ratio", str(STOP["ratio"]),
           "--actors", str(deployed_actors())]
    t0 = time.time()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    wall = time.time() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"learner.local seed {seed} failed: {proc.stderr[-2000:]}")
    final = json.loads(proc.stdout.strip().splitlines()[-1])
    rows = [json.loads(line) for line in (out / "updates.jsonl").read_text().splitlines()]
    # Learner.update alone, as the service's learner times it (the trainer's update_s adds the advantages)
    updates = [r.get("learner_update_s", r["update_s"]) for r in rows]
    return {"wall_s": wall, "env_steps": final["env_steps"], "reached": final["target_reached"],
            "final": final["final"], "untrained": final["untrained"], "update_s": statistics.median(updates),
            "update_cpu_s": statistics.median(r.get("update_cpu_s", float("nan")) for r in rows)}


def main() -> None:
    p = argparse.ArgumentParser(prog="python -m bench.service_to_target", description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--timeout", type=float, default=900, help="seconds one run may take before it counts as failed")
    args = p.parse_args()
    stamp = time.strftime("%Y%m%d-%H%M%S")
    results = {}
    for seed in range(args.seeds):
        for kind in ("service", "local"):
            print(f"seed {seed}: {kind} ...", flush=True)
            if kind == "service":
                r = run_service(seed, f"bench-stt-{stamp}-s{seed}", args.timeout)
            else:
                r = run_local(seed, RESULTS / "service_to_target" / f"local-{stamp}-s{seed}", args.timeout)
            results[(kind, seed)] = r
            print(f"  {r['wall_s']:.0f} s, {r['env_steps']:,} env steps, reached={r['reached']}, "
                  f"final {r['final']}", flush=True)
    figures, rows = {}, []
    for (kind, seed), r in results.items():
        for k in ("wall_s", "env_steps", "update_s", "update_cpu_s"):
            figures[f"{kind}.s{seed}.{k}"] = r[k]
        figures[f"{kind}.s{seed}.reached"] = float(r["reached"])
        for label in ("untrained", "final"):
            figures[f"{kind}.s{seed}.{label}_success"] = r[label]["success_rate"]
            figures[f"{kind}.s{seed}.{label}_ratio"] = r[label]["ratio_to_optimal"]
        if kind == "service":
            figures[f"service.s{seed}.spectral_score"] = r["spectral_score"]
            figures[f"service.s{seed}.dropped_stale"] = float(r["dropped_stale"])
        rows.append([kind, seed, r["wall_s"], r["env_steps"], r["update_s"], r["untrained"]["success_rate"],
                     r["untrained"]["ratio_to_optimal"], r["final"]["success_rate"], r["final"]["ratio_to_optimal"],
                     r.get("spectral_score", "")])
    mean = lambda kind, k: statistics.mean(r[k] for (kd, _), r in results.items() if kd == kind)
    median_of = lambda key: {kind: statistics.median(r[key] for (kd, _), r in results.items() if kd == kind)
                             for kind in ("service", "local")}
    median_update, median_cpu = median_of("update_s"), median_of("update_cpu_s")
    per_step = {kind: sum(r["wall_s"] for (kd, _), r in results.items() if kd == kind)
                / sum(r["env_steps"] for (kd, _), r in results.items() if kd == kind) for kind in ("service", "local")}
    figures.update({
        "service_mean_wall_s": mean("service", "wall_s"), "local_mean_wall_s": mean("local", "wall_s"),
        "service_mean_env_steps": mean("service", "env_steps"), "local_mean_env_steps": mean("local", "env_steps"),
        "service_over_local_wall": mean("service", "wall_s") / mean("local", "wall_s"),
        "service_over_local_update_s": median_update["service"] / median_update["local"],
        # the update's own CPU time: above 1 the service's update does more work, not just waits for a core
        "service_over_local_update_cpu_s": median_cpu["service"] / median_cpu["local"],
        "service_over_local_wall_per_step": per_step["service"] / per_step["local"],
        "all_reached": float(all(r["reached"] for r in results.values())),
        # seeds where the service learned from learner.local's very batches, to the same target update
        "seeds_with_same_env_steps": float(sum(results["service", s]["env_steps"] == results["local", s]["env_steps"]
                                               for s in range(args.seeds))),
        "service_min_spectral_score": min(r["spectral_score"] for (kd, _), r in results.items() if kd == "service"),
    })
    print(f"n=16 stochastic onehot, TrainConfig defaults; stop: success >= {STOP['success']} and steps/opt <= "
          f"{STOP['ratio']} over two consecutive evaluations; {args.seeds} seeds, runs one at a time")
    write("service_to_target", figures,
          [target("service_over_local_wall", "<=", 1.1), target("service_over_local_update_s", "<=", 1.25),
           target("all_reached", ">=", 1.0), target("service_min_spectral_score", ">=", 0.95)],
          rows, ["run", "seed", "wall s", "env steps", "median update s", "untrained succ", "untrained steps/opt",
                 "final succ", "final steps/opt", "spectral score"])


if __name__ == "__main__":
    main()

"""The fault table: each single fault injected into the running service, and its recovery.

One small service (deploy/faults.py: the shipped deploy file and restart policies under the bundled runner,
the n=8 deterministic room, 2 actors, a checkpoint every 5 updates) trains, and each fault is injected in
turn, after the service has settled from the one before: kill -9 of an actor, of the learner (2 updates past
a checkpoint), of the router and of the spectral worker, and SIGSTOP of the learner for --stop-seconds.
For each: the time from the fault until the process was back (the runner's restart, or SIGCONT), the time
from then until the service recovered (the learner's first update; the actor acting again with the
learner's weights; the spectral worker's first evaluation), the updates lost (the spectral worker's:
iterations) and the chunks lost (sequence numbers the learner never got, ``missing_seq``).

The baseline, from the same run: each process' cold start at the service's own start, from the runner's
``started`` to its ``ready`` line, most of which is importing torch; the restart's recovery is compared
with it. ``--profile secured`` runs the secured deploy file instead (authentication and access control on)
and writes bench/results/faults-secured.json.

    python -m bench.faults [--stop-seconds 30] [--profile default|secured]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from bench.report import target, write
from deploy.faults import CHECKPOINT_EVERY, ROOT, Deployment, crashes, kill_actor, kill_learner, kill_router, \
    kill_spectral, service_doc, stop_learner, versions_rise

PROFILES = {"default": ROOT / "deploy" / "process-compose.yaml",
            "secured": ROOT / "deploy" / "process-compose.secured.yaml"}


def cold_starts(dep: Deployment) -> dict[str, float]:
    """Seconds from the runner's first ``started`` of each process to the process' first ``ready`` line."""
    out = {}
    for process, log in (("learner", "learner"), ("actor-0", "actor-0"), ("spectral", "spectral"),
                         ("router", "router")):
        started = dep.runner_events("started", process)[0]["ts"]
        out[process] = dep.events(log, "ready")[0]["ts"] - started
    return out


def settle(dep: Deployment) -> None:
    """Three updates from now: the service is past the last fault."""
    dep.next_event("learner", "update", time.time(), 120, n=3)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.faults", description=__doc__.split("\n\n")[0])
    p.add_argument("--stop-seconds", type=float, default=30.0, help="how long the learner stays stopped")
    p.add_argument("--profile", choices=sorted(PROFILES), default="default", help="which deploy file")
    args = p.parse_args(argv)
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench-faults-") as folder:
        with Deployment(Path(folder), doc=service_doc(PROFILES[args.profile]), run_id="bench-faults") as dep:
            dep.training(3, timeout=240)
            untrained = dep.events("spectral", "eval")[0]["mean_score"]
            dep.wait("a trained spectral score", lambda: [
                e for e in dep.events("spectral", "eval") if e["mean_score"] > untrained + 0.1], 240)
            rows = []
            for fault in (kill_actor, kill_learner, kill_router, kill_spectral):
                rows.append(fault(dep))
                settle(dep)
            rows.append(stop_learner(dep, args.stop_seconds))
            settle(dep)
            starts = cold_starts(dep)
            rising = versions_rise(dep)
            exit_code = dep.stop()
        unexpected = [e["process"] for e in crashes(dep)
                      if e["process"] not in ("actor-0", "learner", "router", "spectral")]
    actor, learner, router, spectral, stopped = rows
    figures = {"secured": int(args.profile == "secured"), "load_before": load_before,
               "load_after": os.getloadavg()[0], "exit_code": exit_code, "versions_rise": int(rising),
               "unexpected_exits": len(unexpected), "checkpoint_every": CHECKPOINT_EVERY}
    for name, row in zip(("actor", "learner", "router", "spectral", "stop"), rows):
        figures.update({f"{name}.{k}": v for k, v in row.items() if isinstance(v, (int, float)) and k != "at"})
    for process, seconds in starts.items():
        figures[f"cold_start_s.{process}"] = seconds
    figures["learner.recover_over_cold_start"] = learner["recover_s"] / starts["learner"]
    figures["actor.recover_over_cold_start"] = actor["recover_s"] / starts["actor-0"]
    figures["spectral.score_above_untrained"] = spectral["score_after"] - spectral["score_untrained"]
    figures["stop.restarted"] = int(stopped["restarted"])
    targets = [target("learner.recover_s", "<=", 10), target("learner.updates_lost", "<=", CHECKPOINT_EVERY),
               target("router.recover_s", "<=", 10), target("actor.recover_s", "<=", 5),
               target("spectral.score_above_untrained", ">", 0), target("stop.restarted", "<=", 0),
               target("stop.recover_s", "<=", 10), target("versions_rise", ">=", 1),
               target("unexpected_exits", "<=", 0), target("exit_code", "<=", 0)]
    table = [[r["fault"], r["restart_s"], r["recover_s"], r["from_fault_s"], r["updates_lost"], r["chunks_lost"]]
             for r in rows]
    write("faults" if args.profile == "default" else f"faults-{args.profile}", figures, targets, table,
          ["fault", "back after s", "recovered after s", "from fault s", "updates lost", "chunks lost"])
    print(f"after the restart (s): learner ready {learner['ready_s']:.1f}, its first batch complete "
          f"{learner['batch_ready_s']:.1f}, updated {learner['recover_s']:.1f} "
          f"(that update {learner['first_update_s']:.2f}); "
          f"actor ready {actor['ready_s']:.1f}, applied weights {actor['recover_s']:.1f}")
    print(f"cold starts (s): {', '.join(f'{k} {v:.1f}' for k, v in starts.items())}; "
          f"spectral score untrained {spectral['score_untrained']:.3f}, "
          f"before the kill {spectral['score_before']:.3f}, "
          f"resumed {spectral['score_resumed']:.3f}, after {spectral['score_after']:.3f}; "
          f"load average {load_before:.1f} before, {figures['load_after']:.1f} after")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

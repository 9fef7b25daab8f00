"""Hostile input: --frames malformed frames on each of traj, edges, weights, metrics and heartbeat, during training.

The small service of deploy/faults.py trains under the bundled runner while ``python -m plumbing.probe
--fuzz`` (a Zenoh client that is no eigenhrl process: no token, no health) puts malformed frames on each
topic in turn, under a foreign name and under a real process' own key (deploy.faults.FUZZ_NAMES), with
congestion control BLOCK so that every frame reaches the consumers. Then the service is stopped and each
consumer's last counts are read: the learner's (traj), the spectral worker's (edges), both actors' (weights)
and the router's (metrics, heartbeat).

Targets: no process crashes, every frame is counted by reason (the codec's error classes), and no valid
chunk goes missing (``missing_seq``) or is pushed out of a queue. The baseline, from the same run: the
learner's updates per second over a window before the flood, against those while it lasts.

    python -m bench.fuzz [--frames 10000] [--window 20]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from bench.report import target, write
from deploy.faults import TOPICS, Deployment, crashes, fuzz, fuzz_counts


def update_rate(dep: Deployment, start: float, end: float) -> float:
    """The learner's updates per second between two moments."""
    updates = [e for e in dep.events("learner", "update", start) if e["ts"] <= end]
    return len(updates) / (end - start)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.fuzz", description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=10_000, help="malformed frames per topic")
    p.add_argument("--window", type=float, default=20.0, help="seconds of training without the flood, the baseline")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench-fuzz-") as folder:
        with Deployment(Path(folder), run_id="bench-fuzz") as dep:
            dep.training(3, timeout=240)
            quiet = time.time()
            time.sleep(args.window)
            flood = time.time()
            sent = {topic: fuzz(dep, topic, args.frames, seed=i) for i, topic in enumerate(TOPICS)}
            done = time.time()
            dep.next_event("learner", "update", done, 120, n=3)  # training goes on after it
            exit_code = dep.stop()
        counts, crashed = fuzz_counts(dep), crashes(dep)
        rates = (update_rate(dep, quiet, flood), update_rate(dep, flood, done))
    figures = {"crashes": len(crashed), "exit_code": exit_code, "updates_per_s_quiet": rates[0],
               "updates_per_s_flood": rates[1], "flood_over_quiet": rates[1] / rates[0] if rates[0] else None,
               "traj.missing_seq": counts["traj"]["missing_seq"], "traj.queue_full": counts["traj"]["queue_full"],
               "traj.trained": counts["traj"]["trained"], "edges.queue_full": counts["edges"]["queue_full"],
               "edges.accepted": counts["edges"]["accepted"]}
    rows = []
    for topic in TOPICS:
        c, s = counts[topic], sent[topic]
        by_reason = c["by_reason"] if topic != "weights" else next(iter(c["by_actor"].values()))["by_reason"]
        figures.update({f"{topic}.sent": s["sent"], f"{topic}.counted": c["counted"],
                        f"{topic}.counted_pct": 100.0 * c["counted"] / s["sent"],
                        f"{topic}.by_reason_pct": 100.0 * sum(by_reason.values()) / s["sent"],
                        f"{topic}.frames_per_s": s["sent"] / s["seconds"] if s["seconds"] else None})
        figures.update({f"{topic}.reason.{k}": v for k, v in by_reason.items()})
        rows.append([topic, s["sent"], c["counted"], figures[f"{topic}.counted_pct"], figures[f"{topic}.frames_per_s"],
                     ", ".join(f"{k} {v}" for k, v in sorted(by_reason.items()))])
    for actor, c in counts["weights"]["by_actor"].items():
        figures[f"weights.{actor}.counted"] = c["counted"]
    targets = [target("crashes", "<=", 0), target("exit_code", "<=", 0), target("traj.missing_seq", "<=", 0),
               target("traj.queue_full", "<=", 0), target("edges.queue_full", "<=", 0)]
    targets += [target(f"{topic}.by_reason_pct", ">=", 100.0) for topic in TOPICS]
    write("fuzz", figures, targets, rows, ["topic", "sent", "counted", "counted %", "frames/s", "by reason"])
    print(f"learner updates/s: {rates[0]:.2f} before the flood, {rates[1]:.2f} during it "
          f"(ratio {figures['flood_over_quiet'] or float('nan'):.2f}); trained {counts['traj']['trained']} chunks")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

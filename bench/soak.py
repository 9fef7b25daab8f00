"""Soak: the main job's service for an hour, its processes' memory and descriptors sampled, every chunk counted.

The shipped deploy file (deploy/process-compose.yaml, its own settings: the n=16 room, the spectral worker)
under the bundled runner, as ``python -m deploy up`` runs it, in a folder of its own (deploy/faults.py's
Deployment). Its stop rule is kept from ending the run: the learner is given a step and update budget it
cannot spend and a target that must hold over more evaluations than it makes (``EIGENHRL_LEARNER_TOTAL_STEPS``,
``EIGENHRL_LEARNER_TOTAL_UPDATES``, ``EIGENHRL_LEARNER_TARGET_HOLD``; the file itself is not changed). Once the
learner trains, every ``--every`` seconds for ``--minutes`` it reads each process' VmRSS, open descriptors and
threads from /proc (the runner too). After ``--warmup`` minutes of that, a least-squares line through each
series gives its growth, per 10 minutes and per learner update (the samples' update counts, from the
learner's ``update`` events: a loaded host makes fewer updates a minute, so the per-time slope alone reads
smaller there). Each sample also records what every descriptor points at, so that the descriptors that
came or went after the warm-up are named (``fds_opened``). Then the service is stopped and the chunks are
counted: what the actors sent against what the learner received, trained on and dropped, by reason.

Targets: RSS grows at most 1 MB per 10 minutes per process, descriptors do not grow (the median of the last
five samples is not above that of the first five after the warm-up), no process restarted, every chunk sent
received, every chunk received trained on or dropped with a reason, no sequence number missing.

    python -m bench.soak [--minutes 60] [--warmup 5] [--every 30]
"""

from __future__ import annotations

import argparse
import bisect
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

from bench.report import RESULTS, target, write
from deploy.faults import SHIPPED, Deployment, chunk_accounts, crashes
from deploy.procfs import group_members, opened, sample, slope

# never reached in an hour: the learner trains all the time, as it does before the main job's target
ENDLESS = {"EIGENHRL_LEARNER_TOTAL_STEPS": str(10 ** 12), "EIGENHRL_LEARNER_TOTAL_UPDATES": str(10 ** 9),
           "EIGENHRL_LEARNER_TARGET_HOLD": str(10 ** 9)}


def processes(dep: Deployment) -> dict[str, int]:
    """name -> pid of every process of the service now (each one's last start), and the runner's."""
    pids = {e["process"]: e["pid"] for e in dep.runner_events("started")}
    out = {"runner": dep.runner.pid}
    for name, leader in pids.items():
        members = group_members(leader)
        for pid in members:  # the leader is bash, which execs the command: usually one pid
            out[name if pid == leader else f"{name}/{pid}"] = pid
    return out


def take(dep: Deployment, t0: float) -> dict:
    """One sample of every process: minutes since ``t0``, and rss_kb, fds, threads by name."""
    row = {"t_min": (time.monotonic() - t0) / 60, "ts": time.time(), "load": os.getloadavg()[0], "procs": {}}
    for name, pid in processes(dep).items():
        got = sample(pid)
        if got is not None:
            row["procs"][name] = {"pid": pid, **got}
    return row


def stamp_updates(samples: list[dict], updates: list[dict]) -> None:
    """Give each sample ``updates``: the learner's update count by its time (its last ``update`` event before)."""
    times = [e["ts"] for e in updates]
    for s in samples:
        i = bisect.bisect_right(times, s["ts"])
        s["updates"] = updates[i - 1]["updates"] if i else 0


def growth(samples: list[dict], warmup: float) -> dict[str, dict]:
    """Per process, over the samples after ``warmup`` minutes of one pid: RSS slope (MB per 10 min, and KB per
    learner update when the samples carry ``updates``: a slower service on a busy host makes fewer updates a
    minute, which the per-time slope hides), RSS first and last, descriptors' slope (per 10 min), range and
    median growth (last five against first five)."""
    out = {}
    names = sorted({n for s in samples for n in s["procs"]})
    for name in names:
        series = [(s["t_min"], s["procs"][name], s.get("updates")) for s in samples
                  if name in s["procs"] and s["t_min"] >= warmup]
        if len(series) < 2:
            continue
        pids = {p["pid"] for _, p, _ in series}
        series = [row for row in series if row[1]["pid"] == series[-1][1]["pid"]]  # the last incarnation's
        ts = [t for t, _, _ in series]
        rss = [p["rss_kb"] / 1024 for _, p, _ in series]
        fds = [p["fds"] for _, p, _ in series]
        done = [float(u) for _, _, u in series if u is not None]
        per_update = 1024 * slope(done, rss) if len(done) == len(rss) else float("nan")
        head, tail = fds[:5], fds[-5:]
        out[name] = {"samples": len(series), "pids": len(pids), "rss_mb_first": rss[0], "rss_mb_last": rss[-1],
                     "rss_mb_max": max(rss), "rss_mb_per_10min": 10 * slope(ts, rss),
                     "rss_kb_per_update": per_update,
                     "fds_first": fds[0], "fds_last": fds[-1], "fds_min": min(fds), "fds_max": max(fds),
                     "fds_per_10min": 10 * slope(ts, [float(f) for f in fds]),
                     "fd_growth": statistics.median(tail) - statistics.median(head),
                     "threads_last": series[-1][1]["threads"],
                     "fds_opened": opened(series[0][1]["fd_kinds"], series[-1][1]["fd_kinds"])}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.soak", description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=60.0, help="how long to sample, from the learner's first update")
    p.add_argument("--warmup", type=float, default=5.0,
                   help="minutes of samples left out of the fits (a third of --minutes when that is shorter)")
    p.add_argument("--every", type=float, default=30.0, help="seconds between samples")
    p.add_argument("--keep", type=Path, default=None, help="run in this folder and keep it (default: a temp dir)")
    args = p.parse_args(argv)
    if args.minutes <= 0 or args.every <= 0 or args.warmup < 0:
        p.error("--minutes and --every must be > 0, --warmup >= 0")
    warmup = args.warmup if args.warmup < args.minutes else args.minutes / 3
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench-soak-") as tmp:
        folder = args.keep or Path(tmp)
        dep = Deployment(folder, env=ENDLESS, doc=None, run_id=time.strftime("bench-soak-%Y%m%d-%H%M%S"),
                         small=False)
        dep.compose.write_text(SHIPPED.read_text())  # the file as shipped, byte for byte
        with dep:
            first = dep.training(1, timeout=600)
            t0, samples = time.monotonic(), []
            print(f"training from update {first['updates']}; sampling every {args.every:g} s for "
                  f"{args.minutes:g} min (warm-up {warmup:g} min)", flush=True)
            while True:
                samples.append(take(dep, t0))
                row = samples[-1]
                print(f"{row['t_min']:6.1f} min  load {row['load']:.1f}  " + "  ".join(
                    f"{n} {v['rss_kb'] / 1024:.0f}MB/{v['fds']}fd" for n, v in sorted(row["procs"].items())),
                    flush=True)
                if row["t_min"] >= args.minutes or dep.runner.poll() is not None:
                    break  # an early end shows in the figures: minutes, exit code, restarts
                time.sleep(args.every)
            updates = dep.events("learner", "update")
            stamp_updates(samples, updates)
            exit_code = dep.stop()
        (folder / "runner.log").write_text(dep.runner_text())  # kept with --keep, for what went wrong
        chunks = chunk_accounts(dep)
        restarts = dep.runner_events("restarting")
        failed = crashes(dep)
        stopping = next((e["ts"] for e in dep.runner_events("stopped")), float("inf"))
        early = [e["process"] for e in dep.runner_events("exited") if e["ts"] < stopping]
    fits = growth(samples, warmup)
    figures = {"minutes": samples[-1]["t_min"], "warmup_min": warmup, "samples": len(samples),
               "load_before": load_before, "load_mean": statistics.mean(s["load"] for s in samples),
               "load_after": os.getloadavg()[0], "exit_code": exit_code, "restarts": len(restarts),
               "crashes": len(failed), "exited_early": len(early), "updates": updates[-1]["updates"] if updates else 0,
               "env_steps": updates[-1].get("env_steps", 0) if updates else 0,
               **{f"chunks.{k}": v for k, v in chunks.items()}}
    targets = [target("restarts", "<=", 0), target("exited_early", "<=", 0), target("exit_code", "<=", 0),
               target("chunks.not_received", "<=", 0),
               target("chunks.unaccounted", "<=", 0), target("chunks.missing_seq", "<=", 0)]
    for name, fit in fits.items():
        figures.update({f"{k}.{name}": v for k, v in fit.items() if k != "fds_opened"})
        figures.update({f"fds_opened.{name}.{kind}": n for kind, n in fit["fds_opened"].items()})
        targets += [target(f"rss_mb_per_10min.{name}", "<=", 1.0), target(f"fd_growth.{name}", "<=", 0)]
    table = [[n, f["samples"], f["rss_mb_first"], f["rss_mb_last"], f["rss_mb_per_10min"],
              f["rss_kb_per_update"], f["fds_min"],
              f["fds_max"], f["fd_growth"], f["fds_per_10min"], f["threads_last"]] for n, f in fits.items()]
    write("soak", figures, targets, table, ["process", "samples", "RSS MB first", "RSS MB last", "MB/10 min",
                                             "KB/update",
                                             "fds min", "fds max", "fd growth", "fds/10 min", "threads"])
    (RESULTS / "soak-samples.json").write_text(json.dumps(samples) + "\n")  # the raw series, for a plot
    for name, fit in fits.items():
        if fit["fds_opened"]:  # what the descriptors that came or went after the warm-up point at
            changes = ", ".join(f"{k} {n:+d}" for k, n in fit["fds_opened"].items())
            print(f"{name}: descriptors opened (+) or closed (-) after the warm-up: {changes}")
    if early:
        print(f"exited before the stop: {', '.join(early)} (a restart, or a signal from outside the service)")
    print(f"chunks: {', '.join(f'{k} {v}' for k, v in chunks.items())}; {figures['updates']} updates; "
          f"load average {load_before:.1f} before, {figures['load_mean']:.1f} mean, {figures['load_after']:.1f} after")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""``python -m deploy up|check [-f FILE] [PROCESS ...]``: run or check a process-compose file.

Named processes start with their dependencies and nothing else, as with
``process-compose up PROCESS ...``; without names, every enabled process.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from plumbing.runtime import EventLog, StopSignal, read_events

from .compose import ComposeError, load
from .runner import Runner

DEFAULT_FILE = Path(__file__).resolve().parent / "process-compose.yaml"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy", description=__doc__.split("\n\n")[0].strip("`"))
    p.add_argument("command", choices=["up", "check"], help="up: run the file; check: validate it and exit")
    p.add_argument("processes", nargs="*", metavar="PROCESS",
                   help="start only these (and what they depend on); default: every enabled process")
    p.add_argument("-f", "--file", type=Path, default=DEFAULT_FILE, help="process-compose file")
    p.add_argument("--run-id", default=None, help="sets EIGENHRL_RUN_ID (default: run-<date>-<time>)")
    p.add_argument("--engine", choices=["auto", "builtin", "process-compose"], default="auto",
                   help="auto: process-compose when it is on the PATH, else this runner")
    p.add_argument("--follow", action="append", default=[], metavar="PROCESS",
                   help="also show this process' log on stdout, summarised (repeatable)")
    args = p.parse_intermixed_args(argv)  # names may follow -f FILE
    env = dict(os.environ)
    env["EIGENHRL_RUN_ID"] = args.run_id or env.get("EIGENHRL_RUN_ID") or time.strftime("run-%Y%m%d-%H%M%S")
    try:
        project = load(args.file, env)
    except ComposeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        order = project.order(tuple(args.processes))
    except ComposeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.command == "check":
        print(f"{args.file}: ok ({', '.join(order)})")
        return 0
    external = shutil.which("process-compose")
    if args.engine == "process-compose" and not external:
        print("error: --engine process-compose: process-compose is not on the PATH", file=sys.stderr)
        return 2
    if args.engine != "builtin" and external:
        print(f"running {args.file} with {external}", flush=True)
        return subprocess.call([external, "-f", str(args.file), "up", *args.processes], env=env)
    runner = Runner(project, EventLog("deploy"), StopSignal(), env, tuple(args.follow), tuple(args.processes))
    t0 = time.monotonic()
    code = runner.run()
    print(f"wall time {time.monotonic() - t0:.0f} s from start to shutdown")
    run_dir = Path("runs") / env["EIGENHRL_RUN_ID"]
    spectral = (read_events(run_dir / "logs" / "spectral.log", "eval") or [None])[-1]
    if spectral:
        print(f"spectral worker: iteration {spectral.get('iteration')}, {spectral.get('states')} states, "
              f"block-aware mean_score {spectral.get('mean_score')}")
    if run_dir.exists():
        rrds = sorted(str(p) for p in run_dir.glob("*.rrd"))
        print(f"run {env['EIGENHRL_RUN_ID']}: logs in {run_dir / 'logs'}, checkpoints in {run_dir / 'learner'}")
        if rrds:
            print(f"open the Rerun recording with: rerun {' '.join(rrds)}")
    return code


if __name__ == "__main__":
    sys.exit(main())

"""``python -m deploy up|check|view [-f FILE] [PROCESS ...]``: run or check a process-compose file, or view a run.

Named processes start with their dependencies and nothing else, as with
``process-compose up PROCESS ...``; without names, every enabled process.
``up --view`` also starts the ``viewer`` process and streams every process
to it; ``view runs/<run-id>`` opens a run's Rerun recordings (deploy/viewer.py).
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
from .viewer import VIEWER, grpc_url, open_window_when_up, ports, view, web_url, window_mode

DEFAULT_FILE = Path(__file__).resolve().parent / "process-compose.yaml"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy", description=__doc__.split("\n\n")[0].strip("`"))
    p.add_argument("command", choices=["up", "check", "view"],
                   help="up: run the file; check: validate it and exit; view RUN_DIR: open a run's recordings")
    p.add_argument("processes", nargs="*", metavar="PROCESS",
                   help="start only these (and what they depend on); default: every enabled process "
                        "(view: the run folder, runs/<run-id>)")
    p.add_argument("-f", "--file", type=Path, default=DEFAULT_FILE, help="process-compose file")
    p.add_argument("--run-id", default=None, help="sets EIGENHRL_RUN_ID (default: run-<date>-<time>)")
    p.add_argument("--engine", choices=["auto", "builtin", "process-compose"], default="auto",
                   help="auto: process-compose when it is on the PATH, else this runner")
    p.add_argument("--follow", action="append", default=[], metavar="PROCESS",
                   help="also show this process' log on stdout, summarised (repeatable)")
    p.add_argument("--view", action="store_true",
                   help="up: also start the viewer process and stream every process to it (each still saves its .rrd)")
    p.add_argument("--window", choices=["auto", "native", "web"], default="auto",
                   help="up --view: native opens a viewer window on it, web prints the web viewer's address; "
                        "auto: native when there is a display")
    p.add_argument("--web", action="store_true", help="view: in the browser (the web viewer) instead of a window")
    p.add_argument("--dry-run", action="store_true", help="view: print the viewer's command line, start nothing")
    args = p.parse_intermixed_args(argv)  # names may follow -f FILE
    if args.command == "view":
        return _view(args)
    env = dict(os.environ)
    env["EIGENHRL_RUN_ID"] = args.run_id or env.get("EIGENHRL_RUN_ID") or time.strftime("run-%Y%m%d-%H%M%S")
    try:
        project = load(args.file, env)
    except ComposeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    names = tuple(args.processes)
    if args.view:
        if VIEWER not in project.processes:
            print(f"error: --view: {args.file} has no {VIEWER!r} process", file=sys.stderr)
            return 2
        # the viewer first, so that it listens before the others connect (they buffer until it does)
        names = (VIEWER, *(names or [n for n, proc in project.processes.items() if not proc.disabled]))
    try:
        order = project.order(names)
    except ComposeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.command == "check":
        print(f"{args.file}: ok ({', '.join(order)})")
        return 0
    if args.view:
        _watch(args.window, project.processes[VIEWER].command, env)
    external = shutil.which("process-compose")
    if args.engine == "process-compose" and not external:
        print("error: --engine process-compose: process-compose is not on the PATH", file=sys.stderr)
        return 2
    if args.engine != "builtin" and external:
        print(f"running {args.file} with {external}", flush=True)
        return subprocess.call([external, "-f", str(args.file), "up", *names], env=env)
    runner = Runner(project, EventLog("deploy"), StopSignal(), env, tuple(args.follow), names)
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
            print(f"open the Rerun recordings with: python -m deploy view {run_dir} (or: rerun {' '.join(rrds)})")
    return code


def _watch(mode: str, viewer_command: str, env: dict) -> None:
    """Point every process at the viewer process, and open a window on it or say where to look."""
    grpc_port, web_port = ports(viewer_command)
    env["EIGENHRL_RERUN"] = f"save+connect={grpc_url(grpc_port)}"
    if window_mode(mode, env) == "native":
        open_window_when_up(grpc_port, Path("runs") / env["EIGENHRL_RUN_ID"] / "logs" / "viewer-window.log")
        print(f"viewer: a window opens on {grpc_url(grpc_port)} once the viewer process listens", flush=True)
    else:
        print(f"viewer: open {web_url(web_port, grpc_url(grpc_port))}", flush=True)


def _view(args) -> int:
    if len(args.processes) != 1:
        print("error: view takes one run folder, e.g. python -m deploy view runs/<run-id>", file=sys.stderr)
        return 2
    try:
        project = load(args.file, {**os.environ, "EIGENHRL_RUN_ID": "view"})
        command = project.processes[VIEWER].command if VIEWER in project.processes else ""
    except ComposeError:
        command = ""  # Rerun's default ports
    return view(Path(args.processes[0]), args.web, *ports(command), dry_run=args.dry_run)


if __name__ == "__main__":
    sys.exit(main())

"""Watching a run in Rerun: ``python -m deploy up --view`` and ``python -m deploy view RUN_DIR``.

``up --view`` starts the deploy file's ``viewer`` process (a gRPC proxy and
the web viewer, on loopback, no display needed) and sets
``EIGENHRL_RERUN=save+connect=<its URL>`` for every process, so each
streams to it and still saves its ``.rrd``. With a display (``--window
native``, or ``auto`` when ``DISPLAY``/``WAYLAND_DISPLAY`` is set) it also
opens a native viewer window on the proxy; that window is not part of the
project, so it stays open, with the whole run, after the run ends.
Otherwise (``web``) it prints the web viewer's address; over SSH forward
both ports.

``view RUN_DIR`` opens a finished run's recordings together (every
incarnation of every process; the learner's carries the layout), natively or
with ``--web`` in the browser.
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
import urllib.parse
from pathlib import Path

VIEWER = "viewer"  # the deploy file's process


def rerun_executable() -> str:
    """The ``rerun`` of this installation (the venv's), else the one on the PATH."""
    here = Path(sys.executable).parent / "rerun"
    found = str(here) if here.exists() else shutil.which("rerun")
    if found is None:
        raise FileNotFoundError("no `rerun` executable: install rerun-sdk (pip install -e .)")
    return found


def ports(command: str) -> tuple[int, int]:
    """(gRPC port, web viewer port) of the viewer process' command line (Rerun's defaults if not given)."""
    grpc = re.search(r"--port[ =](\d+)", command)
    web = re.search(r"--web-viewer-port[ =](\d+)", command)
    return int(grpc.group(1)) if grpc else 9876, int(web.group(1)) if web else 9090


def grpc_url(port: int) -> str:
    return f"rerun+http://127.0.0.1:{port}/proxy"


def web_url(web_port: int, source: str | None) -> str:
    """The web viewer's address, showing ``source`` (a gRPC URL) if given."""
    base = f"http://127.0.0.1:{web_port}/"
    return base + ("?url=" + urllib.parse.quote(source, safe="") if source else "")


def has_display(env: dict) -> bool:
    return sys.platform == "darwin" or bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def window_mode(mode: str, env: dict) -> str:
    """``auto`` → ``native`` with a display, else ``web``."""
    return ("native" if has_display(env) else "web") if mode == "auto" else mode


def wait_for_port(port: int, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return True
        except OSError:
            time.sleep(0.2)
    return False


def open_window_when_up(port: int, log_path: Path, timeout: float = 60.0) -> threading.Thread:
    """Once the proxy listens, start a native viewer on it in its own session (the runner's shutdown leaves it
    open); its output goes to ``log_path``."""
    def run() -> None:
        if not wait_for_port(port, timeout):
            print(f"viewer: nothing listens on port {port} after {timeout:.0f} s; no window opened", flush=True)
            return
        log_path.parent.mkdir(parents=True, exist_ok=True)
        with open(log_path, "a") as out:
            subprocess.Popen([rerun_executable(), "--connect", grpc_url(port)], stdout=out, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, start_new_session=True)
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def recordings(run_dir: Path) -> list[Path]:
    """A run folder's .rrd files, the learner's (which carries the layout) first."""
    files = sorted(Path(run_dir).glob("*.rrd"))
    return sorted(files, key=lambda p: not p.name.startswith("learner."))


def view_command(run_dir: Path, web: bool, grpc_port: int, web_port: int) -> list[str]:
    """The ``rerun`` command line that opens a run folder's recordings (ValueError if it has none)."""
    files = recordings(run_dir)
    if not files:
        why = "no such folder" if not Path(run_dir).is_dir() else "it holds no .rrd file"
        raise ValueError(f"cannot view {run_dir}: {why} (runs are under runs/<run-id>/)")
    command = [rerun_executable()]
    if web:
        command += ["--serve-web", "--bind", "127.0.0.1", "--port", str(grpc_port), "--web-viewer-port", str(web_port)]
    return command + [str(p) for p in files]


def view(run_dir: Path, web: bool, grpc_port: int, web_port: int, dry_run: bool = False) -> int:
    try:
        command = view_command(run_dir, web, grpc_port, web_port)
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if web:
        print(f"web viewer: {web_url(web_port, grpc_url(grpc_port))} (Ctrl-C stops it)", flush=True)
    if dry_run:
        print(" ".join(command))
        return 0
    if not web and not has_display(os.environ):
        print("no display (DISPLAY is not set): use --web to view the run in a browser", file=sys.stderr)
        return 2
    try:
        return subprocess.call(command)
    except KeyboardInterrupt:
        return 0

"""Starting and stopping eigenhrl processes in tests, always with hard timeouts."""

from __future__ import annotations

import json
import queue
import subprocess
import sys
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


class Proc:
    """A child process whose stdout lines are collected by a reader thread."""

    def __init__(self, *args: str):
        self.args = args
        self.popen = subprocess.Popen([sys.executable, *args], cwd=ROOT, stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True)
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.popen.stdout:
            self.lines.put(line.rstrip("\n"))

    def wait_event(self, event: str, timeout: float) -> dict:
        """The first structured log line with ``event``; fails after ``timeout`` seconds."""
        try:
            while True:
                line = self.lines.get(timeout=timeout)
                self.seen.append(line)
                try:
                    record = json.loads(line)
                except ValueError:
                    continue
                if record.get("event") == event:
                    return record
        except queue.Empty:
            self.kill()
            raise AssertionError(f"{self.args}: no {event!r} within {timeout}s; stdout so far: {self.seen}; "
                                 f"stderr: {self.popen.stderr.read()[-2000:]}") from None

    def stop(self, timeout: float = 10) -> int:
        """SIGTERM, then the exit code; kills and fails if it does not exit in time."""
        self.popen.terminate()
        try:
            return self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(f"{self.args}: did not exit within {timeout}s of SIGTERM") from None

    def kill(self) -> None:
        if self.popen.poll() is None:
            self.popen.kill()
            self.popen.wait(10)

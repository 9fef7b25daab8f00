"""Weight versions that no restart reuses: a durable high-water mark beside a publisher's checkpoint.

A process that publishes versioned weights (the learner on ``weights/policy``,
the spectral worker on ``weights/spectral``) claims each version here before
its frame goes on the wire. Killed, it restarts from its last checkpoint,
which can be older than the last version it published; it then publishes the
resumed weights under a version above every one published before. So:

- receivers see versions only rise, across restarts of the publisher (an
  actor applies a version only if it is newer than the one it holds);
- a version number names one set of weights for the life of the run folder:
  a chunk's policy version says which weights acted, and chunks acted with
  versions lost in a crash are older than the learner's and dropped as stale.

The mark is one decimal number in a file, replaced atomically (fsync, rename).
"""

from __future__ import annotations

from pathlib import Path


class VersionMark:
    """The highest version a publisher ever put on the wire (-1 before the first)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.high = self._read()

    def _read(self) -> int:
        if not self.path.exists():
            return -1
        text = self.path.read_text().strip()
        if not text.isdigit():
            raise ValueError(f"version mark {self.path} holds {text[:40]!r}, not a version; "
                             "it must be the last version published (remove it only with the checkpoint)")
        return int(text)

    def claim(self, version: int) -> None:
        """Record ``version`` before a frame of it is published."""
        from .checkpoint import write_bytes  # torch behind it: only a publisher needs it

        if version > self.high:
            write_bytes(self.path, f"{version}\n".encode())
            self.high = version

    def resume(self, saved: int) -> int:
        """The version to publish resumed weights under: ``saved`` (the checkpoint's), if nothing newer went
        out since it was made, else one above the newest that did."""
        return saved if self.high <= saved else self.high + 1

"""Atomic checkpoints: write to a temporary file in the same folder, then rename."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import torch


def _atomic(path: Path, write: Callable) -> None:
    """``write(file)`` into a temporary file beside ``path``, flushed to disk, then renamed onto it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save(path: Path, state: dict) -> None:
    _atomic(path, lambda f: torch.save(state, f))


def write_bytes(path: Path, data: bytes) -> None:
    """``data`` as the whole of ``path``, atomically (readers see the old file or the new one)."""
    _atomic(path, lambda f: f.write(data))


def load(path: Path) -> dict:
    # our own files only: they hold numpy RNG states, which need full unpickling
    return torch.load(Path(path), weights_only=False)

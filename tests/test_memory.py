"""plumbing/memory.py gives freed heap pages back: the learner's RSS follows what it holds, not what it once held."""

import os

import pytest

from deploy.procfs import sample
from plumbing.memory import release_freed

pytestmark = pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="reads the RSS from /proc")


def rss_mb() -> float:
    return sample(os.getpid())["rss_kb"] / 1024


def test_freed_blocks_pinned_by_live_ones_are_given_back():
    # 64 MB in blocks small enough for the heap (below glibc's mmap threshold), every 64th kept alive: what is
    # between them is free, but the heap cannot shrink past the live ones, so it stays resident until released
    blocks = [bytearray(16 * 1024) for _ in range(4096)]
    kept = blocks[::64]
    del blocks
    held = rss_mb()
    release_freed()
    after = rss_mb()
    assert len(kept) == 64
    assert held - after >= 32, f"RSS {held:.0f} MB before the release, {after:.0f} MB after"

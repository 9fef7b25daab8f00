"""Giving freed heap memory back to the operating system (glibc's ``malloc_trim``).

The learner's evaluations and pictures allocate many short-lived arrays and
tensors (observations of every free cell for each goal, a few MB at a time)
between the long-lived allocations of the telemetry and the transport.
glibc keeps the freed blocks in its heap for reuse, and pieces that later
allocations land in the middle of keep whole pages resident: the process'
RSS grew every evaluation although what it held did not (docs/results.md,
"Soak"). :func:`release_freed` asks glibc to return the free pages; what is
still in use stays, so a real leak still shows in the RSS.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools


@functools.cache
def _trim():
    """glibc's ``malloc_trim``, or None where the C library has none (musl, macOS)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        trim = libc.malloc_trim
    except (OSError, AttributeError):
        return None
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    return trim


def release_freed() -> bool:
    """Return the heap's free pages to the system; True if some were (False also where there is no glibc)."""
    trim = _trim()
    return bool(trim(0)) if trim is not None else False

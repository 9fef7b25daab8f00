"""When a frame left its sender: a Zenoh attachment beside the frame, not a field in it.

The learner puts each weights frame with ``attachment=send_stamp()``, the
unix time just before the put as 8 little-endian bytes (float64). The frame
itself, and so its schema version, is unchanged: a receiver that does not
read attachments decodes it as before, and one that reads them
(``sent_at``) gets None for a frame put without one, as an older learner
sends. bench/multihost.py measures the weight broadcast's latency with it
(the hosts' clocks must agree; in one machine's namespaces they share one).
"""

from __future__ import annotations

import struct
import time

_STAMP = struct.Struct("<d")


def send_stamp(now: float | None = None) -> bytes:
    """The attachment for a frame put now (or at ``now``, unix seconds)."""
    return _STAMP.pack(time.time() if now is None else now)


def sent_at(attachment) -> float | None:
    """The send time in a sample's attachment (zenoh ZBytes or bytes); None if it carries none or something else."""
    if attachment is None:
        return None
    raw = attachment.to_bytes() if hasattr(attachment, "to_bytes") else bytes(attachment)
    if len(raw) != _STAMP.size:
        return None
    (value,) = _STAMP.unpack(raw)
    return value if value == value and value > 0 else None  # NaN or nonsense: none

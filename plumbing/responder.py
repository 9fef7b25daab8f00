"""Queryables answered from a thread of their own (the Zenoh callback only enqueues)."""

from __future__ import annotations

import itertools
import queue
import threading
import time
from typing import Callable

from protocol.codec import encode
from protocol.messages import Heartbeat


class Responder:
    """Serve ``key`` with ``payload()`` (bytes, or None for no answer yet)."""

    def __init__(self, session, key: str, payload: Callable[[], bytes | None]):
        self._key, self._payload = key, payload
        self._queries: queue.Queue = queue.Queue(maxsize=256)
        self._stop = threading.Event()
        self.served = 0
        self._queryable = session.declare_queryable(key, self._enqueue)
        self._thread = threading.Thread(target=self._serve, name=f"responder:{key}", daemon=True)
        self._thread.start()

    def _enqueue(self, query) -> None:
        try:
            self._queries.put_nowait(query)
        except queue.Full:
            pass  # the asker times out and asks again

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                query = self._queries.get(timeout=0.2)
            except queue.Empty:
                continue
            try:
                data = self._payload()
                if data is not None:
                    query.reply(self._key, data)
                    self.served += 1
            finally:
                query.drop()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self._queryable.undeclare()


def health_responder(session, keys, name: str, role: str, incarnation: int) -> Responder:
    counter = itertools.count(1)

    def beat() -> bytes:
        return encode(Heartbeat(source=name, role=role, incarnation=incarnation, seq=next(counter),
                                wall_time=time.time()))
    return Responder(session, keys.health(name), beat)


class LatestFrame:
    """The newest encoded frame, written by the main loop and read by a Responder's thread."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._frame: bytes | None = None

    def set(self, frame: bytes) -> None:
        with self._lock:
            self._frame = frame

    def get(self) -> bytes | None:
        with self._lock:
            return self._frame


def enqueue_payloads(inbox: queue.Queue, counts) -> Callable:
    """A subscriber callback that only enqueues the payload; a full inbox is counted as a drop."""
    def callback(sample) -> None:
        try:
            inbox.put_nowait(sample.payload.to_bytes())
        except queue.Full:
            counts["received"] += 1
            counts["dropped_queue_full"] += 1
    return callback


def close_service(owner, responders=("now", "health"), declared=()) -> None:
    """Close what a service declared, in reverse order of need, skipping what never got declared."""
    for name in responders:
        if hasattr(owner, name):
            getattr(owner, name).close()
    for name in declared:
        if hasattr(owner, name):
            getattr(owner, name).undeclare()
    for name in ("session", "tele"):
        if hasattr(owner, name):
            getattr(owner, name).close()

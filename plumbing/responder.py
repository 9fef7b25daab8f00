"""Queryables answered from a thread of their own, and the hand-offs from Zenoh callbacks to a main loop.

A Zenoh callback runs on Zenoh's own threads, so it only stores or enqueues; the work happens elsewhere.
"""

from __future__ import annotations

import itertools
import queue
import threading
import time
from collections.abc import Callable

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


class Latest:
    """Latest wins: the newest value one thread put, for another thread to read.

    A Zenoh callback only stores here, and the actor's main loop ``take``s the
    newest weights frame once (``event`` wakes it); a service's main loop puts
    each new frame it publishes, and the queryable's thread ``peek``s it for
    every asker.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._value = None
        self.arrived = 0
        self.arrived_at = 0.0
        self.event = threading.Event()

    def put(self, value) -> None:
        with self._lock:
            self._value = value
            self.arrived += 1
            self.arrived_at = time.monotonic()
        self.event.set()

    def peek(self):
        """The newest value (None before the first), left in place."""
        with self._lock:
            return self._value

    def take(self):
        return self.take_timed()[0]

    def take_timed(self):
        """(value, seconds since it arrived), or (None, 0.0); the holder is empty afterwards."""
        with self._lock:
            value, self._value = self._value, None
            self.event.clear()
            return value, (time.monotonic() - self.arrived_at if value is not None else 0.0)


def ask_latest(session, key: str, latest: Latest, timeout: float = 2.0) -> None:
    """Put every ok reply of a query on ``key`` into ``latest`` (an error reply means nothing is served yet)."""
    for reply in session.get(key, timeout=timeout):
        try:
            latest.put(reply.ok.payload.to_bytes())
        except AttributeError:
            pass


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

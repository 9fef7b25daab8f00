"""What arrives from the wire, checked before it takes any room, so that a flood cannot push out valid data.

A subscriber's callback hands each sample to an :class:`Intake` (a stream:
trajectory chunks, state edges) or a :class:`Newest` (versioned weights,
newest wins). Either decodes the frame first (``protocol.decode`` with the
topic's message type, and the sender's name in the message checked against
the last chunk of its key), and only a valid message is kept; a refused
frame is counted by reason and dropped on the spot. Decoding is the one
thing these callbacks do besides storing: it is pure CPU, bounded by the
codec's size limits, and never blocks, publishes or waits on anything but
the holder's own lock (a Zenoh callback must not do more).

An intake's queue is shared by its sources (the senders' names) under one
bound, fairly: when it is full, an arriving message pushes out the oldest
message of the source holding the most (its own, if it holds as many). A
source that floods, even with valid messages, only ever pushes out its own,
and keeps its newest. ``get`` takes the sources in turn.

Counts (``Tally``) are kept under a lock, since callbacks run on Zenoh's
threads; the owner's main loop ``drain``s them into its own counts and logs
the first refusal of each reason, then at most one line per reason every
``log_every`` seconds, so a flood cannot flood the log either.
"""

from __future__ import annotations

import threading
import time
from collections import Counter, OrderedDict, deque
from collections.abc import Callable

from protocol.codec import decode
from protocol.errors import ProtocolError
from protocol.keys import Keys
from protocol.messages import Message

from .responder import Latest


class Tally:
    """Counts by reason from any thread, each with its last example, for one main loop to drain."""

    def __init__(self, prefix: str = "", log_every: float = 10.0):
        self.prefix, self.log_every = prefix, log_every
        self._lock = threading.Lock()
        self._counts: Counter = Counter()
        self._examples: dict[str, str] = {}
        self._logged: dict[str, float] = {}

    def add(self, reason: str, n: int = 1, example: str | None = None) -> None:
        with self._lock:
            self._counts[self.prefix + reason] += n
            if example is not None:
                self._examples[self.prefix + reason] = example

    def refuse(self, exc: ProtocolError) -> None:
        """A frame the codec refused: ``dropped_malformed``, and ``malformed.<error class>`` beside it."""
        with self._lock:
            self._counts[self.prefix + "dropped_malformed"] += 1
            reason = f"{self.prefix}malformed.{type(exc).__name__}"
            self._counts[reason] += 1
            self._examples[reason] = str(exc)[:300]

    def drain(self, counts: Counter, log: Callable | None = None, event: str = "bad_input") -> None:
        """Move the counts into ``counts``; log each reason with an example (first time, then rate-limited)."""
        with self._lock:
            moved, self._counts = self._counts, Counter()
            examples, self._examples = self._examples, {}
        counts.update(moved)
        if log is None:
            return
        now = time.monotonic()
        for reason, example in examples.items():
            if now - self._logged.get(reason, -1e18) >= self.log_every:
                self._logged[reason] = now
                log(event, reason=reason, count=counts[reason], error=example)


def name_of(message: Message) -> str | None:
    """The sender a message names (its ``actor_id`` or ``source``), None for one that names none."""
    return getattr(message, "actor_id", None) or getattr(message, "source", None)


class Intake:
    """Validated messages of one type from many sources, in one fairly shared bounded queue."""

    def __init__(self, kind: type[Message], capacity: int, tally: Tally | None = None):
        if capacity < 1:
            raise ValueError(f"an intake needs room for at least one message, got {capacity}")
        self.kind, self.capacity = kind, capacity
        self.tally = tally or Tally()
        self.decode_s = 0.0
        self._cond = threading.Condition()
        self._queues: OrderedDict[str, deque] = OrderedDict()  # source -> its messages, in turn order
        self._size = 0

    def callback(self, sample) -> None:
        """For ``declare_subscriber``: the sample's source is the last chunk of its key."""
        self.offer(Keys.last_chunk(str(sample.key_expr)), sample.payload.to_bytes())

    def check(self, source: str | None, frame: bytes) -> Message | None:
        """The message in ``frame`` if it is a valid ``kind`` sent under ``source``'s name, else None (counted)."""
        self.tally.add("received")
        t0 = time.perf_counter()
        try:
            message = decode(frame, expect=self.kind)
        except ProtocolError as exc:
            self.tally.refuse(exc)
            return None
        finally:
            self.decode_s += time.perf_counter() - t0
        if source is not None and name_of(message) != source:
            self.tally.add("dropped_wrong_source", example=f"a {self.kind.TYPE} from {name_of(message)!r} "
                                                           f"under the key of {source!r}")
            return None
        return message

    def offer(self, source: str | None, frame: bytes) -> bool:
        """Decode ``frame`` and queue it if valid; ``source`` None: trust the name in the message."""
        message = self.check(source, frame)
        if message is None:
            return False
        source = name_of(message) if source is None else source
        with self._cond:
            mine = self._queues.get(source)
            if self._size >= self.capacity:
                hog = max(self._queues.values(), key=len)
                if mine is not None and len(mine) >= len(hog):
                    hog = mine  # it holds the most itself: its own oldest goes
                hog.popleft()
                self._size -= 1
                self.tally.add("dropped_queue_full", example="the oldest message of the source holding the most")
            if mine is None:
                mine = self._queues[source] = deque()
            mine.append(message)
            self._size += 1
            self._cond.notify()
        return True

    def get(self, timeout: float | None = None) -> Message | None:
        """The next message, taking the sources in turn; None if none arrives within ``timeout`` (0: don't wait)."""
        with self._cond:
            if not self._size and timeout != 0:
                self._cond.wait_for(lambda: self._size > 0, timeout)
            for source, messages in list(self._queues.items()):
                if not messages:
                    del self._queues[source]
                    continue
                message = messages.popleft()
                self._size -= 1
                if messages:
                    self._queues.move_to_end(source)
                else:
                    del self._queues[source]
                return message
            return None

    def __len__(self) -> int:
        with self._cond:
            return self._size


class Newest(Latest):
    """A :class:`~plumbing.responder.Latest` for versioned messages that lets only a valid one in, and only if
    its version is above the one it holds: garbage or an older frame arriving after the newest cannot push
    it out before its reader takes it. It holds ``(message, frame)``."""

    def __init__(self, kind: type[Message], tally: Tally | None = None):
        super().__init__()
        self.intake = Intake(kind, 1, tally)

    @property
    def tally(self) -> Tally:
        return self.intake.tally

    def put(self, frame: bytes, source: str | None = None) -> None:
        message = self.intake.check(source, frame)
        if message is None:
            return
        with self._lock:
            held = self._value
            if held is not None and held[0].version >= message.version:
                self.tally.add("dropped_older")
                return
            self._value = (message, frame)
            self.arrived += 1
            self.arrived_at = time.monotonic()
        self.event.set()

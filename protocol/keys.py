"""Zenoh key expressions of every eigenhrl topic, in one place.

Every key starts with ``eigenhrl/<run>/`` so several runs can share a router
without seeing each other's data::

    eigenhrl/<run>/traj/<actor>          trajectory chunks        (pub/sub)
    eigenhrl/<run>/edges/<actor>         state-graph edges        (pub/sub)
    eigenhrl/<run>/weights/<model>       versioned weights        (pub/sub, the highest version wins)
    eigenhrl/<run>/weights/<model>/now   the current weights      (queryable, for late joiners)
    eigenhrl/<run>/metrics/<source>      scalar metrics           (pub/sub)
    eigenhrl/<run>/heartbeat/<source>    heartbeats               (pub/sub)
    eigenhrl/<run>/alive/<role>/<id>     liveliness tokens
    eigenhrl/<run>/health/<source>       "are you serving?" probe (queryable)

``<model>`` is ``policy`` for the learner's network and ``spectral`` for the
eigenfunction network. The last chunk of a traj, edges, metrics or
heartbeat key is the sender's name, and a consumer refuses a message whose
own ``actor_id`` or ``source`` is another (protocol.messages).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

PREFIX = "eigenhrl"
_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]{1,128}$")


class KeyExprError(ValueError):
    """A name that cannot be one chunk of a key expression."""


def check_chunk(kind: str, value: str) -> str:
    if not isinstance(value, str) or not _CHUNK.match(value):
        raise KeyExprError(
            f"{kind} {value!r} cannot be used in a key expression: use 1-128 of A-Z a-z 0-9 _ . - "
            "(no '/', '*', '$', '?', '#' or spaces)")
    return value


@dataclass(frozen=True)
class Keys:
    """The key expressions of one run."""

    run_id: str

    def __post_init__(self) -> None:
        check_chunk("run id", self.run_id)

    @property
    def root(self) -> str:
        return f"{PREFIX}/{self.run_id}"

    def _key(self, topic: str, *names: str) -> str:
        return "/".join([self.root, topic, *(check_chunk(topic + " name", n) for n in names)])

    def traj(self, actor: str) -> str:
        return self._key("traj", actor)

    def edges(self, actor: str) -> str:
        return self._key("edges", actor)

    def weights(self, model: str = "policy") -> str:
        return self._key("weights", model)

    def weights_now(self, model: str = "policy") -> str:
        return self._key("weights", model) + "/now"

    def metrics(self, source: str) -> str:
        return self._key("metrics", source)

    def heartbeat(self, source: str) -> str:
        return self._key("heartbeat", source)

    def alive(self, role: str, ident: str) -> str:
        return self._key("alive", role, ident)

    def health(self, source: str) -> str:
        return self._key("health", source)

    # wildcards for subscribers ------------------------------------------------
    def all(self, topic: str) -> str:
        """Every key of ``topic`` (e.g. ``all("traj")`` → ``eigenhrl/<run>/traj/*``)."""
        if topic not in ("traj", "edges", "metrics", "heartbeat", "health"):
            raise KeyExprError(f"no wildcard for topic {topic!r}")
        return f"{self.root}/{topic}/*"

    def alive_all(self, role: str | None = None) -> str:
        return f"{self.root}/alive/{check_chunk('role', role)}/*" if role else f"{self.root}/alive/**"

    @staticmethod
    def last_chunk(key: str) -> str:
        """The final chunk of a concrete key, e.g. the actor id of a traj key."""
        return str(key).rsplit("/", 1)[-1]

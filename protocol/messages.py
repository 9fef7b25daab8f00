"""The messages that travel between eigenhrl processes.

Each is a frozen dataclass whose fields declare their wire type; constructing
one checks every field and the consistency between fields, so an invalid
message cannot exist on either side of the wire. ``SCHEMA_VERSION`` is bumped
on any incompatible change; the codec refuses frames of another version.

Shapes use T (steps in a chunk), B (environments of an actor), N (edges) and
O (one observation's shape).

Versions and sequence numbers across restarts:

- ``Weights.version`` names one set of weights for the life of a run: a
  publisher records each version before it sends it, and after a restart it
  publishes its resumed weights under a version above every one it sent
  before, even when its checkpoint is older than the last one sent. A
  receiver therefore takes a version only if it is above the one it holds,
  and versions never go back, whatever process restarts.
- ``TrajectoryChunk.policy_version`` is the version of the weights that
  acted; a learner trains on a chunk only if that is its current version (or
  within its lag), so chunks acted with versions lost in a crash are dropped
  as stale, never trained on under a version number that now names other
  weights.
- ``TrajectoryChunk.seq`` counts from 0 in each ``incarnation`` of an actor
  (new at every start); a receiver counts the sequence numbers it never got
  as missing, per (actor, incarnation).
- A consumer decodes a frame before it keeps it, and checks the sender's
  name in the message (``actor_id``, ``source``) against the last chunk of
  its key; what fails is counted by reason and dropped, never queued.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .errors import ArrayDtypeError, FieldError, InconsistentLengths
from .schema import FLOATS, INTS, Array, Float, Int, Map, Nested, Scalar, Str, check_fields, wire

SCHEMA_VERSION = 1

OBS_DTYPES = ("uint8", "int64", "float32")
ROLES = ("actor", "learner", "spectral", "router", "viewer", "trainer")


class Message:
    """Base of the wire messages: validation on construction."""

    TYPE: ClassVar[str]

    def __post_init__(self) -> None:
        check_fields(self)
        self.check_consistency()

    def check_consistency(self) -> None:
        """Cross-field checks; raise an InconsistentLengths naming the fields."""


def _same(name: str, arr: np.ndarray, shape: tuple, what: str) -> None:
    if arr.shape != shape:
        raise InconsistentLengths(f"{name}: shape {arr.shape} does not match {what} {shape}")


@dataclass(frozen=True, eq=False)
class ModelSpec:
    """What network a set of weights belongs to: an architecture name and its sizes.

    ``params`` holds plain values only (ints, floats, bools, strings, short
    lists), e.g. ``{"obs": "onehot", "obs_shape": [2, 16, 16], "options": 4,
    "hidden": [64, 64]}``, so that a receiver can rebuild the network before
    loading the tensors.
    """

    arch: str = wire(Str(name=True))
    params: dict = wire(Map(Scalar(), max_items=256))

    def __post_init__(self) -> None:
        check_fields(self, prefix="model.")


@dataclass(frozen=True, eq=False)
class TrajectoryChunk(Message):
    """T steps of B environments, as one actor produced them.

    ``obs[t]`` is the observation the actor acted on at step t; after an
    episode ends (terminated or truncated at t) ``obs[t + 1]`` is already the
    next episode's first observation. ``bootstrap_obs`` is the observation
    after the last step, with the option then active and whether that step is
    a gate decision, so the learner can bootstrap values across the chunk end.
    ``logp_option`` is log π_g(o_t | s_t) at decision steps and 0 elsewhere;
    ``logp_action`` is log π(a_t | s_t, o_t): both from the behaviour policy.
    """

    TYPE: ClassVar[str] = "trajectory_chunk"
    actor_id: str = wire(Str(name=True))
    incarnation: int = wire(Int())
    seq: int = wire(Int())
    policy_version: int = wire(Int())
    obs: np.ndarray = wire(Array(OBS_DTYPES, finite=True))  # (T, B, *O)
    actions: np.ndarray = wire(Array(INTS, ndim=2))  # (T, B)
    options: np.ndarray = wire(Array(INTS, ndim=2))  # (T, B)
    decisions: np.ndarray = wire(Array(("bool",), ndim=2))  # (T, B)
    rewards: np.ndarray = wire(Array(FLOATS, ndim=2, finite=True))  # (T, B)
    terminated: np.ndarray = wire(Array(("bool",), ndim=2))  # (T, B)
    truncated: np.ndarray = wire(Array(("bool",), ndim=2))  # (T, B)
    logp_action: np.ndarray = wire(Array(FLOATS, ndim=2, finite=True))  # (T, B)
    logp_option: np.ndarray = wire(Array(FLOATS, ndim=2, finite=True))  # (T, B)
    bootstrap_obs: np.ndarray = wire(Array(OBS_DTYPES, finite=True))  # (B, *O)
    bootstrap_option: np.ndarray = wire(Array(INTS, ndim=1))  # (B,)
    bootstrap_decision: np.ndarray = wire(Array(("bool",), ndim=1))  # (B,)

    def check_consistency(self) -> None:
        if self.obs.ndim < 2:
            raise InconsistentLengths(f"obs: expected (T, B, *obs_shape), got shape {self.obs.shape}")
        tb = self.obs.shape[:2]
        for name in ("actions", "options", "decisions", "rewards", "terminated", "truncated",
                     "logp_action", "logp_option"):
            _same(name, getattr(self, name), tb, "obs' (T, B)")
        _same("bootstrap_obs", self.bootstrap_obs, self.obs.shape[1:], "obs' (B, *obs_shape)")
        if self.bootstrap_obs.dtype != self.obs.dtype:
            raise ArrayDtypeError(f"bootstrap_obs: dtype {self.bootstrap_obs.dtype} differs from obs' {self.obs.dtype}")
        _same("bootstrap_option", self.bootstrap_option, tb[1:], "obs' (B,)")
        _same("bootstrap_decision", self.bootstrap_decision, tb[1:], "obs' (B,)")
        if (self.terminated & self.truncated).any():
            raise FieldError("terminated/truncated: a step cannot be both terminated and truncated")

    @property
    def num_steps(self) -> int:
        return int(self.obs.shape[0] * self.obs.shape[1])


@dataclass(frozen=True, eq=False)
class Weights(Message):
    """A versioned set of named tensors for the network that ``model`` names; the version is never reused in a
    run and rises across the publisher's restarts (module doc)."""

    TYPE: ClassVar[str] = "weights"
    version: int = wire(Int())
    model: ModelSpec = wire(Nested(ModelSpec))
    tensors: dict = wire(Map(Array(FLOATS, finite=True)))


@dataclass(frozen=True, eq=False)
class StateEdges(Message):
    """N observed transitions s → s' of the state graph, states named by hash."""

    TYPE: ClassVar[str] = "state_edges"
    actor_id: str = wire(Str(name=True))
    seq: int = wire(Int())
    hash_s: np.ndarray = wire(Array(("uint64",), ndim=1))  # (N,)
    hash_next: np.ndarray = wire(Array(("uint64",), ndim=1))  # (N,)
    obs: np.ndarray = wire(Array(OBS_DTYPES, finite=True))  # (N, *O) observation or features of s
    next_obs: np.ndarray = wire(Array(OBS_DTYPES, finite=True))  # (N, *O)

    def check_consistency(self) -> None:
        n = self.hash_s.shape
        _same("hash_next", self.hash_next, n, "hash_s'")
        if self.obs.shape[:1] != n:
            raise InconsistentLengths(f"obs: first dim {self.obs.shape[:1]} does not match hash_s' {n}")
        _same("next_obs", self.next_obs, self.obs.shape, "obs'")
        if self.next_obs.dtype != self.obs.dtype:
            raise ArrayDtypeError(f"next_obs: dtype {self.next_obs.dtype} differs from obs' {self.obs.dtype}")


@dataclass(frozen=True, eq=False)
class Metrics(Message):
    """Named scalar figures from one process at one step of its timeline.

    Values may be NaN or infinite: a diverged loss is worth reporting.
    """

    TYPE: ClassVar[str] = "metrics"
    source: str = wire(Str(name=True))
    step: int = wire(Int())
    wall_time: float = wire(Float())
    values: dict = wire(Map(Float(finite=False)))


@dataclass(frozen=True, eq=False)
class Heartbeat(Message):
    """A process saying it is alive, what it is and how far it got."""

    TYPE: ClassVar[str] = "heartbeat"
    source: str = wire(Str(name=True))
    role: str = wire(Str(name=True))
    incarnation: int = wire(Int())
    seq: int = wire(Int())
    wall_time: float = wire(Float())

    def check_consistency(self) -> None:
        if self.role not in ROLES:
            raise FieldError(f"role: {self.role!r} is not one of {', '.join(ROLES)}")


MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.TYPE: cls for cls in (TrajectoryChunk, Weights, StateEdges, Metrics, Heartbeat)
}

"""The contract every eigenhrl process shares: what travels on the wire, and how to reach it.

- :mod:`protocol.messages`: the message dataclasses and their schema version;
- :mod:`protocol.schema`: the field types the messages declare and check;
- :mod:`protocol.codec`: their binary encoding (msgpack header + raw arrays);
- :mod:`protocol.errors`: the ``ProtocolError`` family raised on bad input;
- :mod:`protocol.keys`: the Zenoh key expressions of every topic;
- :mod:`protocol.session`: building a Zenoh session config from flags/env;
- :mod:`protocol.models`: the specs of the networks whose weights travel, and
  weights to and from a torch module (the networks are in :mod:`nets`);
- :mod:`protocol.hashing`: the 64-bit mixing behind the state hashes that
  actors and the spectral worker must agree on.

This package imports no other eigenhrl package: every other one depends on it
(``protocol`` <- ``nets``, ``plumbing`` <- ``actors`` <- ``learner``, and
``spectral_worker``; tests/test_imports.py checks it). Importing ``protocol``
does not import zenoh or torch; only opening a session or loading weights does.
"""

from .codec import decode, encode
from .errors import (
    ArrayDtypeError, ArrayShapeError, FieldError, InconsistentLengths, MalformedMessage, NonFiniteValue,
    PayloadTooLarge, ProtocolError, SchemaVersionError, UnknownMessageType,
)
from .messages import (
    MESSAGE_TYPES, SCHEMA_VERSION, Heartbeat, Message, Metrics, ModelSpec, StateEdges, TrajectoryChunk, Weights,
)

__all__ = [
    "ArrayDtypeError", "ArrayShapeError", "FieldError", "Heartbeat", "InconsistentLengths", "MESSAGE_TYPES",
    "MalformedMessage", "Message", "Metrics", "ModelSpec", "NonFiniteValue", "PayloadTooLarge", "ProtocolError",
    "SCHEMA_VERSION", "SchemaVersionError", "StateEdges", "TrajectoryChunk", "UnknownMessageType", "Weights",
    "decode", "encode",
]

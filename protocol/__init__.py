"""The contract every eigenhrl process shares.

- :mod:`protocol.messages`: the message dataclasses and their schema version;
- :mod:`protocol.codec`: their binary encoding (msgpack header + raw arrays);
- :mod:`protocol.errors`: the ``ProtocolError`` family raised on bad input;
- :mod:`protocol.keys`: the Zenoh key expressions of every topic;
- :mod:`protocol.session`: building a Zenoh session config from flags/env;
- :mod:`protocol.router`: the embedded Zenoh router (``python -m protocol.router``).

Importing ``protocol`` does not import zenoh; only opening a session does.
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

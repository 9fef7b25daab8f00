"""Binary codec of the wire messages: a msgpack header plus raw array bytes.

Frame layout (all integers little-endian)::

    b"EHRL" | u32 header length H | header (msgpack, H bytes) | data section

The header is the msgpack map ``{"v": schema version, "t": message type,
"f": fields}``. Inside ``f`` an array is the msgpack extension type 1 whose
payload is the msgpack list ``[dtype, shape, offset, nbytes]``: dtype is a
numpy type string such as ``"<f4"``, and the array's raw little-endian
C-order bytes lie at ``offset`` in the data section. Arrays are laid out in
header order, each starting at a multiple of 16, with nothing after the last
one. Nothing is ever pickled.

Keeping array bytes out of the msgpack document lets ``encode`` copy each array
exactly once (into the frame) and ``decode`` return arrays that are views of
the received buffer (read-only when the buffer is ``bytes``). Decoding is
strict: any deviation raises a :class:`~protocol.errors.ProtocolError`
subclass naming the field and the problem, and nothing else escapes.
"""

from __future__ import annotations

import struct
from typing import Any

import msgpack
import numpy as np

from .errors import (
    ArrayDtypeError, ArrayShapeError, FieldError, MalformedMessage, PayloadTooLarge, ProtocolError,
    SchemaVersionError, UnknownMessageType,
)
from .messages import MESSAGE_TYPES, SCHEMA_VERSION, Message
from .schema import build, to_map

MAGIC = b"EHRL"
_PREFIX = struct.Struct("<4sI")
_ARRAY_EXT = 1
_ALIGN = 16
MAX_MESSAGE_BYTES = 512 * 1024 * 1024
MAX_HEADER_BYTES = 1024 * 1024
MAX_ARRAYS = 4096

# The only dtypes that may appear on the wire, by their little-endian type string.
WIRE_DTYPES = {
    np.dtype(name).newbyteorder("<").str: np.dtype(name).newbyteorder("<")
    for name in ("bool", "int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64",
                 "float16", "float32", "float64")
}


def encode(message: Message) -> bytes:
    """One frame holding ``message``; raises ProtocolError if it is invalid."""
    if type(message) not in MESSAGE_TYPES.values():
        raise UnknownMessageType(f"cannot encode {type(message).__name__}: not a wire message type")
    message.__post_init__()  # re-check: a frozen message's arrays may have been mutated since
    arrays: list[np.ndarray] = []
    offset = 0

    def pack_array(obj: Any):
        nonlocal offset
        if not isinstance(obj, np.ndarray):
            raise FieldError(f"cannot encode a {type(obj).__name__} value")
        arr = np.ascontiguousarray(obj)
        if arr.dtype.byteorder == ">":
            arr = arr.astype(arr.dtype.newbyteorder("<"))
        dtype = arr.dtype.newbyteorder("<").str
        if dtype not in WIRE_DTYPES:
            raise ArrayDtypeError(f"cannot encode dtype {arr.dtype}")
        offset = -(-offset // _ALIGN) * _ALIGN
        ref = msgpack.packb([dtype, list(arr.shape), offset, arr.nbytes])
        arrays.append((offset, arr))
        offset += arr.nbytes
        return msgpack.ExtType(_ARRAY_EXT, ref)

    header = msgpack.packb({"v": SCHEMA_VERSION, "t": message.TYPE, "f": to_map(message)}, default=pack_array)
    parts = [_PREFIX.pack(MAGIC, len(header)), header]
    end = 0
    for start, arr in arrays:
        if start > end:
            parts.append(bytes(start - end))
        parts.append(memoryview(arr.reshape(-1).view(np.uint8)) if arr.size else b"")
        end = start + arr.nbytes
    return b"".join(parts)


def decode(data: bytes | bytearray | memoryview, *, max_bytes: int = MAX_MESSAGE_BYTES,
           expect: type[Message] | None = None) -> Message:
    """The message in one frame. Raises only ProtocolError subclasses.

    ``expect``: the message type a topic carries; any other valid message is
    refused with UnknownMessageType.
    """
    try:
        message = _decode(data, max_bytes)
    except ProtocolError:
        raise
    except Exception as exc:  # defensive: nothing but ProtocolError may escape
        raise MalformedMessage(f"undecodable frame: {type(exc).__name__}: {exc}") from exc
    if expect is not None and not isinstance(message, expect):
        raise UnknownMessageType(f"expected a {expect.TYPE} message, got {message.TYPE}")
    return message


def _decode(data, max_bytes: int) -> Message:
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise MalformedMessage(f"expected bytes, got {type(data).__name__}")
    buf = memoryview(data).cast("B")
    if buf.nbytes > max_bytes:
        raise PayloadTooLarge(f"frame of {buf.nbytes} bytes exceeds the limit of {max_bytes}")
    if buf.nbytes < _PREFIX.size:
        raise MalformedMessage(f"frame of {buf.nbytes} bytes is shorter than the {_PREFIX.size}-byte prefix")
    magic, hlen = _PREFIX.unpack_from(buf)
    if magic != MAGIC:
        raise MalformedMessage(f"bad magic {bytes(magic)!r}, expected {MAGIC!r}")
    if hlen > MAX_HEADER_BYTES:
        raise PayloadTooLarge(f"header of {hlen} bytes exceeds the limit of {MAX_HEADER_BYTES}")
    if _PREFIX.size + hlen > buf.nbytes:
        raise MalformedMessage(f"truncated frame: header needs {hlen} bytes, {buf.nbytes - _PREFIX.size} present")
    data_section = buf[_PREFIX.size + hlen :]
    refs: list[tuple[str, list, int, int]] = []
    header = _unpack_header(buf[_PREFIX.size : _PREFIX.size + hlen], refs)
    if not isinstance(header, dict) or set(header) != {"v", "t", "f"}:
        raise MalformedMessage("header must be a map with exactly the keys v, t, f")
    if header["v"] != SCHEMA_VERSION:
        raise SchemaVersionError(
            f"schema version {header['v']!r} is not supported (this build speaks {SCHEMA_VERSION})")
    cls = MESSAGE_TYPES.get(header["t"]) if isinstance(header["t"], str) else None
    if cls is None:
        raise UnknownMessageType(f"unknown message type {header['t']!r}; known: {', '.join(MESSAGE_TYPES)}")
    if not isinstance(header["f"], dict):
        raise MalformedMessage("header field f must be a map of the message's fields")
    arrays = _materialise(refs, data_section)
    return build(cls, _resolve(header["f"], arrays, ""))


class _Ref:
    __slots__ = ("index",)

    def __init__(self, index: int):
        self.index = index


def _unpack_header(raw: memoryview, refs: list) -> Any:
    def ext_hook(code: int, payload: bytes):
        if code != _ARRAY_EXT:
            raise MalformedMessage(f"unknown msgpack extension type {code}")
        if len(refs) >= MAX_ARRAYS:
            raise PayloadTooLarge(f"more than {MAX_ARRAYS} arrays in one frame")
        refs.append(msgpack.unpackb(payload, raw=False, strict_map_key=True))
        return _Ref(len(refs) - 1)

    try:
        return msgpack.unpackb(raw, raw=False, strict_map_key=True, ext_hook=ext_hook, use_list=True)
    except ProtocolError:
        raise
    except Exception as exc:
        raise MalformedMessage(f"header is not valid msgpack: {type(exc).__name__}: {exc}") from exc


def _materialise(refs: list, section: memoryview) -> list[np.ndarray]:
    arrays, expected = [], 0
    for i, ref in enumerate(refs):
        if not (isinstance(ref, list) and len(ref) == 4):
            raise MalformedMessage(f"array #{i}: descriptor must be [dtype, shape, offset, nbytes]")
        dtype_str, shape, offset, nbytes = ref
        dtype = WIRE_DTYPES.get(dtype_str) if isinstance(dtype_str, str) else None
        if dtype is None:
            raise ArrayDtypeError(f"array #{i}: dtype {dtype_str!r} is not a wire dtype")
        if not (isinstance(shape, list) and len(shape) <= 8
                and all(isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in shape)):
            raise ArrayShapeError(f"array #{i}: shape {shape!r} must be a list of at most 8 non-negative ints")
        count = 1
        for d in shape:
            count *= d
        expected = -(-expected // _ALIGN) * _ALIGN
        if offset != expected or nbytes != count * dtype.itemsize:
            raise MalformedMessage(
                f"array #{i}: descriptor (offset {offset!r}, {nbytes!r} bytes) does not match its layout "
                f"(offset {expected}, shape {shape} of {dtype_str} = {count * dtype.itemsize} bytes)")
        if offset + nbytes > section.nbytes:
            raise MalformedMessage(f"truncated frame: array #{i} needs bytes up to {offset + nbytes}, "
                                   f"data section has {section.nbytes}")
        arrays.append(np.frombuffer(section, dtype=dtype, count=count, offset=offset).reshape(shape))
        expected = offset + nbytes
    if expected != section.nbytes:
        raise MalformedMessage(f"frame has {section.nbytes - expected} trailing bytes after its arrays")
    return arrays


def _resolve(value: Any, arrays: list[np.ndarray], path: str) -> Any:
    if isinstance(value, _Ref):
        return arrays[value.index]
    if isinstance(value, dict):
        return {k: _resolve(v, arrays, f"{path}{k}.") for k, v in value.items()}
    if isinstance(value, list):
        return [_resolve(v, arrays, path) for v in value]
    return value

import struct

import msgpack
import numpy as np
import pytest

from protocol import (
    ArrayDtypeError, ArrayShapeError, FieldError, InconsistentLengths, MalformedMessage, NonFiniteValue,
    PayloadTooLarge, ProtocolError, SchemaVersionError, TrajectoryChunk, UnknownMessageType, Weights, decode,
    encode,
)
from protocol.codec import MAGIC
from protocol.schema import to_map
from tests import factories


def assert_same(a, b):
    assert type(a) is type(b)
    ma, mb = to_map(a), to_map(b)
    assert ma.keys() == mb.keys()
    for k in ma:
        _same_value(ma[k], mb[k], k)


def _same_value(x, y, path):
    if isinstance(x, np.ndarray):
        assert isinstance(y, np.ndarray) and x.dtype == y.dtype and x.shape == y.shape, path
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), path
    elif isinstance(x, dict):
        assert x.keys() == y.keys(), path
        for k in x:
            _same_value(x[k], y[k], f"{path}.{k}")
    elif isinstance(x, float) and np.isnan(x):
        assert np.isnan(y), path
    else:
        assert x == y and type(x) is type(y), path


@pytest.mark.parametrize("message", factories.all_messages(), ids=lambda m: type(m).__name__)
def test_round_trip(message):
    frame = encode(message)
    assert frame[:4] == MAGIC
    back = decode(frame)
    assert_same(message, back)
    assert encode(back) == frame  # canonical
    assert_same(decode(bytearray(frame)), message)
    assert_same(decode(memoryview(frame)), message)


def test_empty_and_zero_size_arrays_round_trip():
    m = factories.chunk(t=0, b=3)
    assert_same(decode(encode(m)), m)


def test_big_endian_arrays_are_sent_little_endian():
    w = factories.weights()
    tensors = {k: v.astype(v.dtype.newbyteorder(">")) for k, v in w.tensors.items()}
    w2 = Weights(version=w.version, model=w.model, tensors=tensors)
    back = decode(encode(w2))
    for k, v in w.tensors.items():
        assert back.tensors[k].dtype.byteorder in ("<", "=")
        assert np.array_equal(back.tensors[k], v)


def test_decoded_arrays_are_views_of_the_frame():
    frame = encode(factories.chunk(obs_shape=(16, 16, 3), obs_dtype=np.uint8))
    obs = decode(frame).obs
    assert not obs.flags.writeable and not obs.flags.owndata


def _frame(header, data=b""):
    raw = msgpack.packb(header)
    return struct.pack("<4sI", MAGIC, len(raw)) + raw + data


def _header_of(frame):
    hlen = struct.unpack_from("<I", frame, 4)[0]
    return msgpack.unpackb(frame[8:8 + hlen], raw=False, ext_hook=msgpack.ExtType), frame[8 + hlen:]


def _patched(message, **field_values):
    """Re-frame ``message`` with some header fields replaced (bypassing validation)."""
    header, data = _header_of(encode(message))
    header["f"].update(field_values)
    return _frame(header, data)


def test_wrong_schema_version():
    header, data = _header_of(encode(factories.heartbeat()))
    header["v"] = 99
    with pytest.raises(SchemaVersionError, match="schema version 99"):
        decode(_frame(header, data))


def test_unknown_type():
    header, data = _header_of(encode(factories.heartbeat()))
    header["t"] = "telegram"
    with pytest.raises(UnknownMessageType, match="telegram"):
        decode(_frame(header, data))


@pytest.mark.parametrize("cut", [0, 3, 7, 9, 40])
def test_truncated_frames(cut):
    frame = encode(factories.chunk())
    with pytest.raises(MalformedMessage):
        decode(frame[:cut])


def test_truncated_data_section_names_the_array():
    frame = encode(factories.chunk())
    with pytest.raises(MalformedMessage, match="truncated frame: array #"):
        decode(frame[:-5])


def test_trailing_bytes_and_bad_magic():
    frame = encode(factories.heartbeat())
    with pytest.raises(MalformedMessage, match="trailing"):
        decode(frame + b"\0" * 16)
    with pytest.raises(MalformedMessage, match="magic"):
        decode(b"XXXX" + frame[4:])
    with pytest.raises(MalformedMessage, match="expected bytes"):
        decode("not bytes")


def test_missing_and_unknown_fields():
    header, data = _header_of(encode(factories.heartbeat()))
    del header["f"]["seq"]
    with pytest.raises(FieldError, match="missing field.*seq"):
        decode(_frame(header, data))
    with pytest.raises(FieldError, match="unknown field.*colour"):
        decode(_patched(factories.heartbeat(), colour="red"))


def test_wrong_scalar_types_name_the_field():
    with pytest.raises(FieldError, match="seq: expected an int"):
        decode(_patched(factories.heartbeat(), seq="3"))
    with pytest.raises(FieldError, match="seq: -1 is outside"):
        decode(_patched(factories.heartbeat(), seq=-1))
    with pytest.raises(FieldError, match="source: 'a/b' is not a name"):
        decode(_patched(factories.heartbeat(), source="a/b"))
    with pytest.raises(FieldError, match="role"):
        decode(_patched(factories.heartbeat(), role="pirate"))


def test_wrong_dtype_on_the_wire_names_the_field():
    c = factories.chunk()
    bad = TrajectoryChunk.__new__(TrajectoryChunk)  # an invalid object, to produce an invalid frame
    for k, v in to_map(c).items():
        object.__setattr__(bad, k, v)
    object.__setattr__(bad, "rewards", c.rewards.astype(np.int32))
    frame = _encode_unchecked(bad)
    with pytest.raises(ArrayDtypeError, match="rewards: dtype int32 not allowed"):
        decode(frame)


def _encode_unchecked(message):
    import protocol.codec as codec
    real = type(message).__post_init__
    try:
        type(message).__post_init__ = lambda self: None
        return codec.encode(message)
    finally:
        type(message).__post_init__ = real


def test_wrong_shapes_and_inconsistent_lengths():
    c = factories.chunk(t=8, b=4)
    fields = to_map(c)
    with pytest.raises(ArrayShapeError, match="actions: expected 2 dims"):
        TrajectoryChunk(**{**fields, "actions": fields["actions"].ravel()})
    with pytest.raises(InconsistentLengths, match="rewards: shape \\(8, 3\\) does not match"):
        TrajectoryChunk(**{**fields, "rewards": fields["rewards"][:, :3]})
    with pytest.raises(InconsistentLengths, match="bootstrap_obs"):
        TrajectoryChunk(**{**fields, "bootstrap_obs": fields["bootstrap_obs"][:2]})
    e = to_map(factories.edges(n=16))
    with pytest.raises(InconsistentLengths, match="hash_next"):
        type(factories.edges())(**{**e, "hash_next": e["hash_next"][:5]})


def test_wrong_shape_in_a_frame_is_refused_on_decode():
    c = factories.chunk(t=8, b=4)
    fields = to_map(c)
    bad = TrajectoryChunk.__new__(TrajectoryChunk)
    for k, v in {**fields, "logp_action": fields["logp_action"][:5]}.items():
        object.__setattr__(bad, k, v)
    with pytest.raises(InconsistentLengths, match="logp_action"):
        decode(_encode_unchecked(bad))


def test_non_finite_values():
    fields = to_map(factories.chunk())
    rewards = fields["rewards"].copy()
    rewards[2, 1] = np.nan
    with pytest.raises(NonFiniteValue, match="rewards: holds NaN"):
        TrajectoryChunk(**{**fields, "rewards": rewards})
    w = factories.weights()
    tensors = {**w.tensors, "gate.0.bias": np.full(64, np.inf, np.float32)}
    with pytest.raises(NonFiniteValue, match="gate.0.bias"):
        Weights(version=1, model=w.model, tensors=tensors)
    with pytest.raises(NonFiniteValue, match="wall_time"):
        decode(_patched(factories.heartbeat(), wall_time=float("nan")))


def test_mutated_arrays_are_caught_on_encode():
    c = factories.chunk()
    c.rewards[0, 0] = np.inf  # arrays stay mutable; encode re-validates
    with pytest.raises(NonFiniteValue, match="rewards"):
        encode(c)


def test_oversize_payload():
    frame = encode(factories.chunk(t=64, b=16))
    with pytest.raises(PayloadTooLarge, match="exceeds the limit"):
        decode(frame, max_bytes=1000)
    with pytest.raises(PayloadTooLarge, match="header"):
        decode(struct.pack("<4sI", MAGIC, 2**31) + b"\0" * 10)


def test_bad_model_spec():
    w = factories.weights()
    with pytest.raises(FieldError, match="model.params"):
        decode(_patched(w, model={"arch": "mlp", "params": {"hidden": {"nested": 1}}}))
    with pytest.raises(FieldError, match="missing field.*model.arch"):
        decode(_patched(w, model={"params": {}}))


def test_every_error_is_a_protocol_error_and_a_value_error():
    for cls in (ArrayDtypeError, ArrayShapeError, FieldError, InconsistentLengths, MalformedMessage,
                NonFiniteValue, PayloadTooLarge, SchemaVersionError, UnknownMessageType):
        assert issubclass(cls, ProtocolError) and issubclass(cls, ValueError)


def test_encode_refuses_non_messages():
    with pytest.raises(UnknownMessageType):
        encode({"seq": 1})


def test_decode_can_insist_on_one_message_type():
    frame = encode(factories.heartbeat())
    assert isinstance(decode(frame, expect=type(factories.heartbeat())), type(factories.heartbeat()))
    with pytest.raises(UnknownMessageType, match="expected a weights message, got heartbeat"):
        decode(frame, expect=Weights)

"""Property-based tests: whatever bytes arrive, decode raises only ProtocolError."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from protocol import ProtocolError, StateEdges, TrajectoryChunk, decode, encode
from protocol.codec import MAGIC
from tests import factories
from tests.test_codec import assert_same

FRAMES = [encode(m) for m in factories.all_messages()]
FAST = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def decode_or_protocol_error(data):
    try:
        return decode(data)
    except ProtocolError as exc:
        assert str(exc)  # always says what is wrong
        return None


@FAST
@given(st.binary(max_size=512))
def test_random_bytes(data):
    decode_or_protocol_error(data)


@FAST
@given(st.binary(max_size=512))
def test_random_bytes_after_a_valid_prefix(data):
    decode_or_protocol_error(MAGIC + data)


@FAST
@given(st.sampled_from(FRAMES), st.data())
def test_flipped_bytes(frame, data):
    buf = bytearray(frame)
    for _ in range(data.draw(st.integers(1, 8))):
        i = data.draw(st.integers(0, len(buf) - 1))
        buf[i] = data.draw(st.integers(0, 255))
    decode_or_protocol_error(bytes(buf))


@FAST
@given(st.sampled_from(FRAMES), st.data())
def test_header_bytes_mutated(frame, data):
    # mutate inside the msgpack header, where structure (not array payload) lives
    hlen = int.from_bytes(frame[4:8], "little")
    buf = bytearray(frame)
    i = data.draw(st.integers(8, 8 + hlen - 1))
    buf[i] = data.draw(st.integers(0, 255))
    decode_or_protocol_error(bytes(buf))


@FAST
@given(st.sampled_from(FRAMES), st.data())
def test_truncated_inserted_deleted(frame, data):
    i = data.draw(st.integers(0, len(frame)))
    j = data.draw(st.integers(i, min(len(frame), i + 64)))
    op = data.draw(st.sampled_from(["truncate", "delete", "insert"]))
    if op == "truncate":
        mutated = frame[:i]
    elif op == "delete":
        mutated = frame[:i] + frame[j:]
    else:
        mutated = frame[:i] + data.draw(st.binary(min_size=1, max_size=32)) + frame[i:]
    decode_or_protocol_error(mutated)


obs_dtypes = st.sampled_from([np.uint8, np.int64, np.float32])


@FAST
@given(st.integers(0, 6), st.integers(1, 5), st.lists(st.integers(1, 4), max_size=3), obs_dtypes, st.data())
@pytest.mark.slow
def test_random_valid_chunks_round_trip(t, b, obs_shape, dtype, data):
    elements = {"min_value": 0, "max_value": 9} if dtype != np.float32 else \
        {"min_value": -1e6, "max_value": 1e6}
    arr = lambda shape, dt, **kw: data.draw(hnp.arrays(dt, shape, **kw))
    term = arr((t, b), np.bool_)
    m = TrajectoryChunk(
        actor_id="a", incarnation=data.draw(st.integers(0, 2**63 - 1)), seq=data.draw(st.integers(0, 2**40)),
        policy_version=0, obs=arr((t, b, *obs_shape), dtype, elements=elements),
        actions=arr((t, b), np.int64, elements={"min_value": 0, "max_value": 3}),
        options=arr((t, b), np.int32, elements={"min_value": 0, "max_value": 3}),
        decisions=arr((t, b), np.bool_),
        rewards=arr((t, b), np.float32, elements={"min_value": -10, "max_value": 10}),
        terminated=term, truncated=~term & arr((t, b), np.bool_),
        logp_action=np.zeros((t, b), np.float32), logp_option=np.zeros((t, b), np.float64),
        bootstrap_obs=arr((b, *obs_shape), dtype, elements=elements),
        bootstrap_option=np.zeros(b, np.int64), bootstrap_decision=np.ones(b, bool),
    )
    assert_same(decode(encode(m)), m)


@FAST
@given(st.integers(0, 50), st.data())
def test_random_valid_edges_round_trip(n, data):
    hashes = hnp.arrays(np.uint64, (n,))
    m = StateEdges(actor_id="x", seq=0, hash_s=data.draw(hashes), hash_next=data.draw(hashes),
                   obs=np.arange(n * 4, dtype=np.int64).reshape(n, 4), next_obs=np.zeros((n, 4), np.int64))
    assert_same(decode(encode(m)), m)

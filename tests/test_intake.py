"""Validated intake: what a flood can and cannot push out, and the durable version mark."""

import threading
from collections import Counter

import pytest

from plumbing.intake import Intake, Newest
from plumbing.versions import VersionMark
from protocol import Heartbeat, Weights, encode
from tests import factories


def _beat(source: str, seq: int) -> bytes:
    return encode(Heartbeat(source=source, role="actor", incarnation=1, seq=seq, wall_time=0.0))


def test_malformed_frames_never_take_room_and_are_counted_by_reason():
    intake = Intake(Heartbeat, capacity=2)
    good = _beat("a", 0)
    junks = (b"", b"EHRL" + bytes(4), good[:-3], good.replace(b"heartbeat", b"heartbeaT"), encode(factories.metrics()))
    for junk in junks:
        assert not intake.offer("a", junk)
    assert intake.offer("a", good) and len(intake) == 1
    counts = Counter()
    intake.tally.drain(counts)
    assert counts["received"] == 6 and counts["dropped_malformed"] == 5
    assert sum(v for k, v in counts.items() if k.startswith("malformed.")) == 5
    assert counts["malformed.UnknownMessageType"] >= 1 and counts["malformed.MalformedMessage"] >= 1


def test_a_message_under_another_senders_key_is_refused():
    intake = Intake(Heartbeat, capacity=4)
    assert not intake.offer("b", _beat("a", 0))
    assert intake.offer(None, _beat("a", 1)) and intake.offer("a", _beat("a", 2))
    counts = Counter()
    intake.tally.drain(counts)
    assert counts["dropped_wrong_source"] == 1 and len(intake) == 2


def test_a_flooding_source_only_pushes_out_its_own_messages():
    intake = Intake(Heartbeat, capacity=8)
    assert intake.offer("quiet", _beat("quiet", 0))
    for seq in range(1000):
        intake.offer("loud", _beat("loud", seq))
    assert intake.offer("quiet", _beat("quiet", 1))  # full, but quiet holds less than loud: loud's oldest goes
    got = [intake.get(timeout=0) for _ in range(len(intake))]
    assert [m.seq for m in got if m.source == "quiet"] == [0, 1]
    loud = [m.seq for m in got if m.source == "loud"]
    assert loud == list(range(994, 1000))  # the flood's newest stay
    assert got[0].source != got[1].source  # sources are taken in turn
    assert intake.get(timeout=0) is None


def test_get_waits_for_a_message_from_another_thread():
    intake = Intake(Heartbeat, capacity=1)
    threading.Timer(0.05, intake.offer, ("a", _beat("a", 0))).start()
    assert intake.get(timeout=10).seq == 0


def test_newest_keeps_the_highest_valid_version():
    box = Newest(Weights)
    frames = {v: encode(factories.weights(version=v)) for v in (3, 5)}
    box.put(frames[5])
    box.put(frames[3])
    box.put(b"junk")
    message, frame = box.take()
    assert message.version == 5 and frame == frames[5] and box.take() is None
    box.put(frames[3])  # taken: an older one may wait again, its reader decides
    assert box.take()[0].version == 3


def test_version_mark_survives_and_resumes_above_what_went_out(tmp_path):
    mark = VersionMark(tmp_path / "v")
    assert mark.high == -1 and mark.resume(0) == 0
    for v in (0, 1, 2, 7):
        mark.claim(v)
    mark.claim(3)  # lower: the mark stays
    again = VersionMark(tmp_path / "v")
    assert again.high == 7 and again.resume(5) == 8 and again.resume(7) == 7 and again.resume(9) == 9
    (tmp_path / "v").write_text("seven")
    with pytest.raises(ValueError, match="not a version"):
        VersionMark(tmp_path / "v")

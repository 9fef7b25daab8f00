import pytest

from plumbing.telemetry import Telemetry, parse_sink, read_scalars


def test_saved_recording_reads_back(tmp_path):
    t = Telemetry("run-x", "learner", "learner", "save", tmp_path)
    for u in range(5):
        t.scalars({"loss": 1.0 / (u + 1), "nan_is_skipped": float("nan")}, update=u)
    t.close()
    series = read_scalars(tmp_path / "learner.rrd")
    assert [u for u, _ in series["learner/loss"]] == [0, 1, 2, 3, 4]
    assert series["learner/loss"][2][1] == pytest.approx(1 / 3)
    assert "learner/nan_is_skipped" not in series and t.failures == 0


@pytest.mark.slow
def test_off_writes_nothing_and_no_viewer_does_not_crash(tmp_path):
    off = Telemetry("r", "p", "p", "off", tmp_path)
    off.scalars({"x": 1.0})
    off.close()
    assert not list(tmp_path.iterdir())
    nowhere = Telemetry("r", "p", "p", "connect=rerun+http://127.0.0.1:9/proxy", tmp_path)
    nowhere.scalars({"x": 1.0}, update=1)
    nowhere.close()


def test_bad_sink():
    with pytest.raises(ValueError, match="--rerun"):
        parse_sink("disk")

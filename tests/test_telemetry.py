import numpy as np
import pytest

from plumbing.blueprint import ROUTES, TABS, topic
from plumbing.recordings import read_images, read_scalars, read_texts, read_views
from plumbing.runtime import EventLog
from plumbing.telemetry import Telemetry, incarnation_files, parse_sink
from tests.factories import Lines


def test_saved_recording_reads_back(tmp_path):
    t = Telemetry("run-x", "learner", "learner", "save", tmp_path)
    for u in range(5):
        t.scalars({"loss": 1.0 / (u + 1), "nan_is_skipped": float("nan"), "usage0": 0.25, "usage1": 0.75,
                   "success_rate": 0.5 if u != 2 else float("inf")}, update=u, env_steps=4096 * u)
    t.close()
    series = read_scalars(tmp_path / "learner.rrd")
    assert [u for u, _ in series["learner/loss"]] == [0, 1, 2, 3, 4]
    assert series["learner/loss"][2][1] == pytest.approx(1 / 3)
    assert "learner/nan_is_skipped" not in series and t.failures == 0
    assert [u for u, _ in series["learner/success_rate"]] == [0, 1, 3, 4]  # a non-finite value is a gap
    assert [s for s, _ in read_scalars(tmp_path / "learner.rrd", "env_steps")["learner/usage1"]] == \
        [0, 4096, 8192, 12288, 16384]


def test_figures_of_one_topic_share_a_row_and_an_entity(tmp_path):
    import rerun.chunk as chunk

    t = Telemetry("run-x", "learner", "learner", "save", tmp_path)
    for u in range(3):
        t.scalars({f"usage{o}": 0.25 for o in range(4)} | {"mi": 0.1, "kl_hier": 0.01, "kl_hier_bound": 0.02},
                  update=u)
    t.close()
    rows = {}
    for c in chunk.RrdReader(str(t.path)).stream():
        batch = c.to_record_batch()
        if "Scalars:scalars" in batch.schema.names:
            rows.setdefault(str(c.entity_path).lstrip("/"), []).extend(batch.column("Scalars:scalars").to_pylist())
    assert set(rows) == {"learner/options/usage", "learner/options/information", "learner/options/kl_bound"}
    assert rows["learner/options/usage"] == [[0.25] * 4] * 3  # one row of four series per call


def test_the_optimum_is_drawn_beside_steps_per_optimal(tmp_path):
    t = Telemetry("run-x", "learner", "learner", "save", tmp_path)
    t.scalars({"ratio_to_optimal": 3.0}, update=0)
    t.scalars({"ratio_to_optimal": 1.5}, update=10)
    t.close()
    series = read_scalars(t.path)
    assert series["learner/optimum"] == [(0, 1.0), (10, 1.0)]
    assert series["learner/ratio_to_optimal"] == [(0, 3.0), (10, 1.5)]


def test_a_restart_keeps_the_earlier_incarnation_and_its_own_series(tmp_path):
    first = Telemetry("run-x", "learner", "learner", "save", tmp_path)
    first.scalars({"mi": 1.0, "dropped_stale": 0}, update=5)
    first.close()
    before = (tmp_path / "learner.rrd").read_bytes()
    second = Telemetry("run-x", "learner", "learner", "save", tmp_path)
    second.scalars({"mi": 2.0, "dropped_stale": 3}, update=5)
    second.close()
    assert second.restart == 1 and second.path.name == "learner.restart1.rrd"
    assert (tmp_path / "learner.rrd").read_bytes() == before  # nothing of the first is overwritten
    assert incarnation_files(tmp_path, "learner") == [tmp_path / "learner.rrd", second.path]
    assert read_scalars(tmp_path / "learner.rrd")["learner/mi"] == [(5, 1.0)]
    assert read_scalars(second.path)["learner/mi"] == [(5, 2.0)]

    import rerun.chunk as chunk

    entities = {str(c.entity_path).lstrip("/") for c in chunk.RrdReader(str(second.path)).stream()}
    assert {"learner/options/information/restart1", "health/drops/learner/restart1"} <= entities


def test_without_restarts_the_file_is_overwritten(tmp_path):
    for value in (1.0, 2.0):
        t = Telemetry("h", "heatmaps", "spectral", "save", tmp_path, restarts=False, blueprint="none")
        t.scalars({"loss": value}, update=0)
        t.close()
    assert incarnation_files(tmp_path, "heatmaps") == [tmp_path / "heatmaps.rrd"]
    assert read_scalars(tmp_path / "heatmaps.rrd")["spectral/loss"] == [(0, 2.0)]


def test_events_become_text_logs_with_levels(tmp_path):
    lines = Lines()
    log = EventLog("learner", lines)
    t = Telemetry("run-x", "learner", "learner", "save", tmp_path, events=log)
    t.scalars({"mi": 0.0}, update=3)
    log("ready", version=3)
    log("bad_chunk", error="obs shape")
    log("error", error="boom")
    t.close()
    log("after_close")  # no longer teed
    texts = read_texts(t.path)["learner/events"]
    assert [level for level, _ in texts] == ["INFO", "WARN", "ERROR"]
    assert [text for _, text in texts] == [line.rstrip("\n") for line in lines.lines[:3]]
    assert '"event":"ready"' in texts[0][1]


def test_images_keep_their_shape(tmp_path):
    t = Telemetry("run-x", "learner", "learner", "save", tmp_path)
    rgb = np.arange(16 * 67 * 3, dtype=np.uint8).reshape(16, 67, 3)
    t.image("images/option_map", rgb, update=0)
    t.image("images/option_map", rgb[::-1], update=10)
    t.close()
    shown = read_images(t.path)["learner/images/option_map"]
    assert [u for u, _ in shown] == [0, 10]
    assert np.array_equal(shown[0][1], rgb) and np.array_equal(shown[1][1], rgb[::-1])


def test_the_blueprint_goes_into_the_file_only_when_asked(tmp_path):
    with_layout = Telemetry("run-x", "learner", "learner", "save", tmp_path, blueprint="file")
    with_layout.close()
    without = Telemetry("run-x", "spectral", "spectral", "save", tmp_path)
    without.close()
    views = read_views(with_layout.path)
    expected = {(name, origin) for _, tab in TABS for name, _, origin in tab}
    assert {(v["name"], v["origin"]) for v in views} == expected
    assert {v["class"] for v in views} == {"TimeSeries", "2D", "TextLog"}
    assert read_views(without.path) == []


def test_every_view_shows_something_that_is_logged():
    """Each series view's origin is the topic (or a parent of the topics) some route writes."""
    import re

    entities = ("learner", "spectral", "actors/actor-0", "router")
    topics = {template.format(entity=entity, id=entity.rsplit("/", 1)[-1])
              for pattern, _, template in ROUTES for entity in entities if re.fullmatch(pattern, entity)}
    for _, views in TABS:
        for name, kind, origin in views:
            if kind == "series":
                assert any(t == origin or t.startswith(origin + "/") for t in topics), (name, origin)
    assert topic("actors/actor-1", "env_steps_per_s") == "health/env_steps_per_s/actor-1"
    assert topic("spectral", "dropped_queue_full") == "health/drops/spectral"
    assert topic("learner", "something_new") == "learner/figures"


@pytest.mark.slow
def test_off_writes_nothing_and_no_viewer_does_not_crash(tmp_path):
    off = Telemetry("r", "p", "p", "off", tmp_path)
    off.scalars({"x": 1.0})
    off.close()
    assert not list(tmp_path.iterdir())
    nowhere = Telemetry("r", "p", "p", "connect=rerun+http://127.0.0.1:9/proxy", tmp_path)
    nowhere.scalars({"x": 1.0}, update=1)
    nowhere.close()  # counts the undelivered rows as a failure, and does not raise
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("value, parsed", [
    ("save", (True, None)), ("off", (False, None)),
    ("connect", (False, "rerun+http://127.0.0.1:9876/proxy")),
    ("connect=rerun+http://h:1/proxy", (False, "rerun+http://h:1/proxy")),
    ("save+connect", (True, "rerun+http://127.0.0.1:9876/proxy")),
    ("save+connect=rerun+http://h:1/proxy", (True, "rerun+http://h:1/proxy")),
])
def test_sinks(value, parsed):
    assert parse_sink(value) == parsed


@pytest.mark.parametrize("value", ["disk", "save+off", "save+save", "off+connect"])
def test_bad_sink(value):
    with pytest.raises(ValueError, match="--rerun"):
        parse_sink(value)


@pytest.mark.slow
@pytest.mark.timeout(150)
def test_a_restarted_learner_keeps_both_incarnations(tmp_path, port):
    """The learner stops after 2 updates and starts again on the same run folder: it resumes and trains on, and
    both incarnations' recordings read back, each with its own series."""
    from tests.procs import Proc

    run_id, ep = "restart", f"tcp/127.0.0.1:{port}"
    world = ["--size", "8", "--mode", "deterministic", "--obs", "coords", "--connect", ep, "--run-id", run_id,
             "--run-dir", str(tmp_path)]
    learner = ["-m", "learner", *world, "--batch-steps", "256", "--eval-every", "1", "--eval-episodes", "16",
               "--threads", "1", "--hidden", "16", "16"]
    router = Proc("-m", "plumbing.router", "--listen", ep, "--run-id", run_id, "--rerun", "off")
    procs = [router]
    try:
        router.wait_event("ready", timeout=30)
        procs.append(Proc(*learner, "--total-updates", "2"))
        procs[-1].wait_event("ready", timeout=60)
        actor = Proc("-m", "actors", *world, "--num-envs", "8", "--chunk-steps", "32", "--version-wait", "1")
        procs.append(actor)
        procs[1].wait_event("finished", timeout=60)
        assert procs[1].stop() == 0
        procs.append(Proc(*learner, "--total-updates", "4"))
        assert procs[-1].wait_event("resumed", timeout=60)["version"] == 2
        assert procs[-1].wait_event("finished", timeout=60)["version"] == 4
        assert procs[-1].stop() == 0
    finally:
        for proc in reversed(procs):
            proc.kill()
    assert incarnation_files(tmp_path, "learner") == [tmp_path / "learner.rrd", tmp_path / "learner.restart1.rrd"]
    first, second = (read_scalars(p) for p in incarnation_files(tmp_path, "learner"))
    assert [u for u, _ in first["learner/mi"]] == [1, 2] and [u for u, _ in second["learner/mi"]] == [3, 4]
    assert [u for u, _ in first["learner/success_rate"]] == [0, 1, 2]
    assert [u for u, _ in second["learner/success_rate"]] == [3, 4]
    texts = read_texts(tmp_path / "learner.restart1.rrd")["learner/events/restart1"]
    assert '"event":"resumed"' in texts[0][1] or any('"event":"resumed"' in t for _, t in texts)
    assert "learner/events" in read_texts(tmp_path / "learner.rrd")

    import rerun.chunk as chunk

    paths = {str(c.entity_path).lstrip("/") for c in chunk.RrdReader(str(tmp_path / "learner.restart1.rrd")).stream()}
    assert "learner/options/information/restart1" in paths and "learner/options/information" not in paths

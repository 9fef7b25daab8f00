"""Live logs to Rerun, shared by every process of a run.

All processes of a run log into one Rerun recording: application id
``eigenhrl`` and recording id = the run id, each under its own entity path
(``learner/...``, ``actors/<id>/...``, ``spectral/...``, ``router/...``) and
``health/...`` (plumbing/blueprint.py), on the timelines ``wall`` (every
process), ``update`` (learner updates, as far as the process knows: the
learner's own, an actor's policy version), ``env_steps`` (the learner) and
``iteration`` (the spectral worker's).

Sinks (``--rerun``): ``save`` (default) writes ``runs/<run-id>/<process>.rrd``;
``connect=<url>`` streams to a running viewer (e.g.
``connect=rerun+http://127.0.0.1:9876/proxy``, the default URL when none is
given); ``save+connect[=<url>]`` does both (``python -m deploy up --view``);
``off`` logs nothing. Logging never raises: a failure is counted and the
process goes on.

Cheap by construction: each call to :meth:`Telemetry.scalars` writes one row
per topic (a ``Scalars`` batch of all the topic's figures; topics in
plumbing/blueprint.py), not one per figure, and the file's stream gathers
rows for :data:`FILE_FLUSH_S` seconds into one chunk per entity: every chunk
carries its own schema, which outweighs a row of a few scalars many times
over, so rows written one chunk each, as they came, made files dozens of times
larger. A viewer's stream is flushed at once, so the live view is not delayed
(docs/results.md, "Telemetry").

Restarts: a process that finds its file from an earlier incarnation in the
run folder writes ``<process>.restart<n>.rrd`` instead, and its scalars and
text logs go to ``<topic>/restart<n>``: nothing of the earlier incarnation
is overwritten, and the viewer shows each as its own series. (Images keep
their path: a view shows the latest image of an entity, and the newest
incarnation's is the one to see.)

With ``events=`` an :class:`plumbing.runtime.EventLog`, every JSON event the
process logs is also a ``TextLog`` row under ``<entity>/events``.
"""

from __future__ import annotations

import math
import re
import threading
import time
import zlib
from pathlib import Path

import numpy as np

from .blueprint import constants, layout, topic

APP = "eigenhrl"
FILE_FLUSH_S = 300.0  # seconds of rows the file's stream gathers into one chunk per entity (SIGKILL loses them)
DEFAULT_URL = "rerun+http://127.0.0.1:9876/proxy"
LIVE_FLUSH_S = 2.0  # at close, how long the viewer's stream may take to deliver what is left


def parse_sink(value: str) -> tuple[bool, str | None]:
    """``--rerun`` → (save to a file, viewer URL or None)."""
    save = value.startswith("save+")
    rest = value[len("save+"):] if save else value
    if not save and rest in ("save", "off"):
        return rest == "save", None
    if rest == "connect" or rest.startswith("connect="):
        return save, rest[len("connect="):] or DEFAULT_URL
    raise ValueError(f"--rerun must be save, off, connect=<url> or save+connect=<url>; got {value!r}")


def rrd_name(process: str, restart: int) -> str:
    return f"{process}.rrd" if restart == 0 else f"{process}.restart{restart}.rrd"


def incarnation_files(folder: Path, process: str) -> list[Path]:
    """The recordings of ``process`` in a run folder, one per incarnation, oldest first."""
    pattern = re.compile(re.escape(process) + r"(?:\.restart(\d+))?\.rrd")
    found = [(int(m.group(1) or 0), p) for p in Path(folder).glob(f"{process}*.rrd")
             if (m := pattern.fullmatch(p.name))]
    return [p for _, p in sorted(found)]


def _level(record: dict) -> str:
    event = str(record.get("event", ""))
    if event == "error":
        return "ERROR"
    return "WARN" if "error" in record or event.startswith(("bad_", "not_ready", "kill")) else "INFO"


def _colours(who: str, count: int) -> np.ndarray:
    """Colours for one process' series in a plot it shares with others: the viewer would give every process'
    first series the same colour, so each process starts at its own place in the palette."""
    from .images import palette

    colours = palette(20)
    start = zlib.crc32(who.encode())
    return colours[[(start + i) % len(colours) for i in range(count)]]


class Telemetry:
    """One process' logs to Rerun (module doc).

    ``blueprint``: where the run's layout (plumbing/blueprint.py) goes:
    ``viewer`` (default) to a connected viewer only, ``file`` into the .rrd
    as well (the learner's: a blueprint weighs as much as minutes of scalars,
    once per run is enough, and ``python -m deploy view`` opens every file of
    the run together), ``none`` nowhere. ``restarts``: a file of an earlier
    incarnation makes this one a restart (module doc); without, the file is
    overwritten.
    """

    def __init__(self, run_id: str, process: str, entity: str, sink: str = "save", run_dir: Path | None = None,
                 *, events=None, blueprint: str = "viewer", restarts: bool = True):
        self.entity = entity.strip("/")
        self.failures = 0
        self.path: Path | None = None
        self.restart = 0
        self.suffix = ""  # /restart<n> on a restart's topics
        self._streams: list = []
        self._topics: dict[str, list[str]] = {}  # topic path -> its figures, in instance order
        self._times: dict[str, int] = {}  # the sequence timelines of the last stamp
        self._lock = threading.Lock()
        self._events = None
        self._live = False  # the last stream goes to a viewer
        if blueprint not in ("none", "viewer", "file"):
            raise ValueError(f"blueprint must be none, viewer or file; got {blueprint!r}")
        save, url = parse_sink(sink)
        if not save and url is None:
            return
        import rerun as rr

        self._rr = rr
        bp = None
        if blueprint != "none":
            try:
                bp = layout()
            except Exception:  # an SDK without some view type: the recording is still written, without a layout
                self.failures += 1
        if save:
            folder = Path(run_dir) if run_dir is not None else Path("runs") / run_id
            folder.mkdir(parents=True, exist_ok=True)
            self.restart = len(incarnation_files(folder, process)) if restarts else 0
            self.path = folder / rrd_name(process, self.restart)
            rec = rr.RecordingStream(APP, recording_id=run_id,
                                     batcher_config=rr.ChunkBatcherConfig(flush_tick=FILE_FLUSH_S))
            rec.set_sinks(rr.FileSink(str(self.path)), default_blueprint=bp if blueprint == "file" else None)
            self._streams.append(rec)
        if url is not None:
            rec = rr.RecordingStream(APP, recording_id=run_id)
            rec.set_sinks(rr.GrpcSink(url), default_blueprint=bp)
            self._streams.append(rec)
            self._live = True
        for rec in self._streams:
            rec.set_log_time_enabled(False)  # `wall` is the time; the SDK's own would add a column to every row
        if self.restart:
            self.suffix = f"/restart{self.restart}"
        if events is not None:
            self._events = events
            events.tee(self.event)

    @property
    def enabled(self) -> bool:
        return bool(self._streams)

    # writing ------------------------------------------------------------------------------------
    def _stamp(self, rec, times: dict[str, int], wall: float | None = None) -> None:
        for name, value in times.items():
            rec.set_time(name, sequence=int(value))
        rec.set_time("wall", timestamp=time.time() if wall is None else wall)

    def _log(self, path: str, *archetypes, times: dict[str, int] | None = None, wall: float | None = None,
             static: bool = False) -> None:
        for rec in self._streams:
            if not static:
                self._stamp(rec, self._times if times is None else times, wall)
            rec.log(path, *archetypes, static=static)

    def _times_of(self, update: int | None, timelines: dict) -> dict[str, int]:
        """Remember the timelines given (``update`` and any other sequence), for the events that follow."""
        if update is not None:
            self._times["update"] = int(update)
        self._times.update({k: int(v) for k, v in timelines.items() if v is not None})
        return dict(self._times)

    def scalars(self, values: dict[str, float], update: int | None = None, **timelines: int) -> None:
        """Log named scalars: one row per topic they fall in, stamped with ``update`` and ``timelines``
        (sequences, e.g. ``env_steps=``) and the wall time. A non-finite value leaves a gap (NaN)."""
        if not self._streams:
            return
        try:
            with self._lock:
                times = self._times_of(update, timelines)
                rows: dict[str, dict[str, float]] = {}
                for name, value in values.items():
                    rows.setdefault(topic(self.entity, name) + self.suffix, {})[name] = float(value)
                for path, row in rows.items():
                    row.update(constants(path[:len(path) - len(self.suffix)]))
                    names = self._names(path, row)
                    batch = np.array([row.get(n, math.nan) for n in names], dtype=np.float64)
                    batch[~np.isfinite(batch)] = math.nan
                    self._log(path, self._rr.Scalars(batch), times=times)
        except Exception:  # telemetry must never take a process down
            self.failures += 1

    def _names(self, path: str, row: dict) -> list[str]:
        """The topic's figures in instance order; a new one is appended and the names logged again."""
        names = self._topics.setdefault(path, [])
        new = [n for n in row if n not in names]
        if new:
            names.extend(new)
            shared = path.startswith("health/")  # one plot for several processes: say whose
            who = self.entity.rsplit("/", 1)[-1]
            legend = [(f"{who} {n}" if shared else n) + (f" (restart {self.restart})" if self.restart else "")
                      for n in names]
            keys = [f"{self.entity}/{n}" for n in names]
            lines = self._rr.SeriesLines(names=legend, colors=_colours(who, len(names)) if shared else None)
            self._log(path, lines, self._rr.AnyValues(series_keys=keys), static=True)
        return names

    def image(self, name: str, rgb, update: int | None = None, **timelines: int) -> None:
        """Log an (h, w, 3) uint8 image at ``<entity>/<name>``, drawn with sharp pixels."""
        if not self._streams:
            return
        try:
            with self._lock:
                times = self._times_of(update, timelines)
                self._log(f"{self.entity}/{name}",
                          self._rr.Image(rgb, color_model="RGB", magnification_filter="Nearest"), times=times)
        except Exception:  # telemetry must never take a process down
            self.failures += 1

    def event(self, record: dict, line: str) -> None:
        """An EventLog record as a text-log row under ``<entity>/events`` (EventLog.tee calls this)."""
        if not self._streams:
            return
        try:
            with self._lock:
                wall = record.get("ts")
                self._log(f"{self.entity}/events{self.suffix}", self._rr.TextLog(line, level=_level(record)),
                          wall=float(wall) if isinstance(wall, (int, float)) else None)
        except Exception:  # telemetry must never take a process down
            self.failures += 1

    def close(self) -> None:
        if self._events is not None:
            self._events.untee(self.event)
            self._events = None
        # the file first: a viewer that is gone makes the live stream's flush wait and fail (about 6 s)
        for i, rec in enumerate(self._streams):
            live = i == len(self._streams) - 1 and self._live
            try:
                rec.flush(timeout_sec=LIVE_FLUSH_S) if live else rec.flush()
            except Exception:
                self.failures += 1
            try:
                rec.disconnect()
            except Exception:
                self.failures += 1
        self._streams = []


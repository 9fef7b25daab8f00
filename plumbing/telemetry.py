"""Live logs to Rerun, shared by every process of a run.

All processes of a run log into one Rerun recording: application id
``eigenhrl`` and recording id = the run id, each under its own entity path
(``learner/...``, ``actors/<id>/...``, ``router/...``), on two timelines:
``update`` (learner updates, as far as the process knows) and ``wall``.

Sinks (``--rerun``): ``save`` (default) writes ``runs/<run-id>/<process>.rrd``,
which the ``rerun`` viewer opens; ``connect=<url>`` streams to a running viewer
(e.g. ``connect=rerun+http://127.0.0.1:9876/proxy``); ``off`` logs nothing.
Logging never raises: a failure is counted and the process goes on.
"""

from __future__ import annotations

import math
import time
from pathlib import Path


def parse_sink(value: str) -> tuple[str, str | None]:
    if value in ("save", "off"):
        return value, None
    if value.startswith("connect="):
        return "connect", value[len("connect="):] or None
    if value == "connect":
        return "connect", None
    raise ValueError(f"--rerun must be save, off or connect=<url>; got {value!r}")


class Telemetry:
    def __init__(self, run_id: str, process: str, entity: str, sink: str = "save", run_dir: Path | None = None):
        self.entity = entity.strip("/")
        self.failures = 0
        self.path: Path | None = None
        self._rec = None
        kind, url = parse_sink(sink)
        if kind == "off":
            return
        import rerun as rr

        self._rr = rr
        self._rec = rr.RecordingStream("eigenhrl", recording_id=run_id)
        if kind == "save":
            folder = Path(run_dir) if run_dir is not None else Path("runs") / run_id
            folder.mkdir(parents=True, exist_ok=True)
            self.path = folder / f"{process}.rrd"
            self._rec.save(str(self.path))
        else:
            self._rec.connect_grpc(url) if url else self._rec.connect_grpc()

    @property
    def enabled(self) -> bool:
        return self._rec is not None

    def _stamp(self, update: int | None) -> None:
        if update is not None:
            self._rec.set_time("update", sequence=int(update))
        self._rec.set_time("wall", timestamp=time.time())

    def image(self, name: str, rgb, update: int | None = None) -> None:
        """Log an (h, w, 3) uint8 image under this process' entity path, drawn with sharp pixels."""
        if self._rec is None:
            return
        try:
            self._stamp(update)
            self._rec.log(f"{self.entity}/{name}",
                          self._rr.Image(rgb, color_model="RGB", magnification_filter="Nearest"))
        except Exception:  # telemetry must never take a process down
            self.failures += 1

    def scalars(self, values: dict[str, float], update: int | None = None) -> None:
        """Log named scalars under this process' entity path."""
        if self._rec is None:
            return
        try:
            self._stamp(update)
            for name, value in values.items():
                value = float(value)
                if math.isfinite(value):
                    self._rec.log(f"{self.entity}/{name}", self._rr.Scalars(value))
        except Exception:  # telemetry must never take a process down
            self.failures += 1

    def close(self) -> None:
        if self._rec is None:
            return
        try:
            self._rec.flush()
            self._rec.disconnect()
        except Exception:
            self.failures += 1
        self._rec = None


def read_scalars(path: Path) -> dict[str, list[tuple[int | None, float]]]:
    """Read the scalar series of an .rrd file back: entity path → [(update, value)]."""
    import rerun.chunk as chunk

    series: dict[str, list] = {}
    for c in chunk.RrdReader(str(path)).stream():
        batch = c.to_record_batch()
        names = batch.schema.names
        if "Scalars:scalars" not in names:
            continue
        values = batch.column("Scalars:scalars").to_pylist()
        updates = batch.column("update").to_pylist() if "update" in names else [None] * len(values)
        out = series.setdefault(str(c.entity_path).lstrip("/"), [])
        for u, v in zip(updates, values):
            out.append((u, float(v[0] if isinstance(v, list) else v)))
    return series

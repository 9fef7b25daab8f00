"""Reading a run's Rerun recordings back (``rerun.chunk.RrdReader``): scalars, images, text logs, blueprint.

The counterpart of plumbing/telemetry.py, for tests, benchmarks and reports.
A scalar is keyed ``<process entity>/<figure>`` (``learner/mi``,
``actors/actor-0/env_steps_per_s``) whatever topic it was logged in: each
topic carries the keys of its series beside their legend names.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np


def _chunks(path: Path, blueprint: bool = False):
    import rerun.chunk as chunk

    reader = chunk.RrdReader(str(path))
    if not blueprint:
        yield from reader.stream()
        return
    for store in reader.blueprints():
        yield from reader.stream(store=store)


def _entity(c) -> str:
    return str(c.entity_path).lstrip("/")


def _column(batch, name: str, default=None) -> list:
    return batch.column(name).to_pylist() if name in batch.schema.names else [default] * batch.num_rows


def read_scalars(path: Path, timeline: str = "update") -> dict[str, list[tuple[int | None, float]]]:
    """The scalar series of an .rrd file: ``<entity>/<figure>`` → [(time on ``timeline``, value)], in the
    order logged; gaps (NaN) left out."""
    keys: dict[str, list[str]] = {}
    rows: list[tuple[str, list, list]] = []
    for c in _chunks(Path(path)):
        batch = c.to_record_batch()
        names = batch.schema.names
        if "series_keys" in names:
            keys[_entity(c)] = _column(batch, "series_keys")[-1]
        if "Scalars:scalars" in names:
            rows.append((_entity(c), _column(batch, timeline), _column(batch, "Scalars:scalars")))
    series: dict[str, list] = defaultdict(list)
    for entity, times, values in rows:
        names = keys.get(entity, [])
        for t, row in zip(times, values):
            row = row if isinstance(row, list) else [row]
            for i, v in enumerate(row):
                if v is not None and not math.isnan(v):
                    # a series without keys: one figure per entity, as recordings were written before topics
                    key = names[i] if i < len(names) else entity if len(row) == 1 else f"{entity}[{i}]"
                    series[key].append((t, float(v)))
    return dict(series)


def read_images(path: Path, timeline: str = "update") -> dict[str, list[tuple[int | None, np.ndarray]]]:
    """The images of an .rrd file: entity → [(time on ``timeline``, (h, w, channels) uint8 array)]."""
    out: dict[str, list] = defaultdict(list)
    for c in _chunks(Path(path)):
        batch = c.to_record_batch()
        if "Image:buffer" not in batch.schema.names:
            continue
        for t, buf, fmt in zip(_column(batch, timeline), _column(batch, "Image:buffer"),
                               _column(batch, "Image:format")):
            f = fmt[0]
            pixels = np.asarray(buf[0], dtype=np.uint8)
            out[_entity(c)].append((t, pixels.reshape(f["height"], f["width"], -1)))
    return dict(out)


def read_texts(path: Path) -> dict[str, list[tuple[str, str]]]:
    """The text logs of an .rrd file: entity → [(level, text)]."""
    out: dict[str, list] = defaultdict(list)
    for c in _chunks(Path(path)):
        batch = c.to_record_batch()
        if "TextLog:text" in batch.schema.names:
            for text, level in zip(_column(batch, "TextLog:text"), _column(batch, "TextLog:level", [None])):
                out[_entity(c)].append(((level or [None])[0], text[0]))
    return dict(out)


def read_views(path: Path) -> list[dict]:
    """The views of the blueprint an .rrd file carries: [{"name", "class", "origin"}] (empty without one)."""
    views = []
    for c in _chunks(Path(path), blueprint=True):
        batch = c.to_record_batch()
        if "ViewBlueprint:class_identifier" in batch.schema.names:
            for cls, name, origin in zip(_column(batch, "ViewBlueprint:class_identifier"),
                                         _column(batch, "ViewBlueprint:display_name", [None]),
                                         _column(batch, "ViewBlueprint:space_origin", [None])):
                views.append({"class": cls[0], "name": (name or [None])[0], "origin": (origin or [None])[0]})
    return views

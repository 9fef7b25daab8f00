"""Shared output of the benchmarks: a printed table and bench/results/<name>.json."""

from __future__ import annotations

import json
import math
import operator
import os
import platform
import shlex
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
_OPS = {">=": operator.ge, "<=": operator.le, ">": operator.gt, "<": operator.lt}


def pin_to_one_core() -> int:
    """Run this process on a single CPU so 'per core' figures mean what they say."""
    cpu = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    return cpu


def target(figure: str, op: str, value: float) -> dict:
    return {"figure": figure, "op": op, "value": value}


def write(name: str, figures: dict[str, float], targets: list[dict], rows: list[list], header: list[str]) -> dict:
    """Print ``rows`` under ``header`` and the targets, and write the results file."""
    widths = [max(len(str(h)), *(len(_fmt(r[i])) for r in rows)) for i, h in enumerate(header)]
    print("  ".join(str(h).rjust(w) for h, w in zip(header, widths)))
    for r in rows:
        print("  ".join(_fmt(v).rjust(w) for v, w in zip(r, widths)))
    figures = {k: _finite_or_none(v) for k, v in figures.items()}
    checked = []
    for t in targets:
        value = figures[t["figure"]]
        met = value is not None and bool(_OPS[t["op"]](value, t["value"]))
        checked.append({**t, "met": met})
        print(f"target {t['figure']} {t['op']} {t['value']:,}: {_fmt(figures[t['figure']])} "
              f"{'met' if met else 'NOT MET'}")
    result = {
        "command": command(),
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "platform": platform.platform()},
        "figures": figures,
        "targets": checked,
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {path}")
    return result


def command() -> str:
    """How this benchmark was started: ``python -m bench.<name> ...`` (under ``-m``, argv[0] is the file's path)."""
    spec = getattr(sys.modules["__main__"], "__spec__", None)
    start = ["-m", spec.name] if spec is not None else sys.argv[:1]
    return " ".join(["python", *map(shlex.quote, [*start, *sys.argv[1:]])])


def _finite_or_none(v):
    """JSON has no infinity or NaN: a figure that never happened is null."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _fmt(v) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:,.3f}" if abs(v) < 100 else f"{v:,.0f}"
    return f"{v:,}" if isinstance(v, int) else str(v)

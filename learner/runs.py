"""A ``python -m learner.local`` run folder, read back: which flags it ran, whether it is done.

A long run (the 30M-step n=36 one) spans sessions, so whoever launches runs
(bench/learning.py) needs to tell a finished run of the same settings, which
it reads back, from an unfinished one, which it resumes from its checkpoint,
and from a run of other settings, which it starts afresh.
"""

from __future__ import annotations

import json
from pathlib import Path

from .cli import config_from, target_from
from .config import EIGEN_ONLY, PREDATING, UNUSED_BY_TRPO
from .core import RESUMABLE
from .local import build_parser


def parsed(flags: list[str]):
    """``learner.local``'s parsed arguments for ``flags``."""
    return build_parser().parse_args([*flags, "--out", "unused"])


def expected_config(flags: list[str]) -> dict:
    """The config.json that ``python -m learner.local <flags>`` writes."""
    return _config_of(parsed(flags))


def _config_of(args) -> dict:
    return json.loads(json.dumps(config_from(args).to_dict()))


def _trained_alike(a: dict, b: dict) -> bool:
    """The same run, but for the settings a resumed run may change (a longer budget, say)."""
    a, b = ({k: v for k, v in {**PREDATING, **c}.items() if k not in RESUMABLE} for c in (a, b))
    if a.get("eigenoptions") == b.get("eigenoptions") == "none":
        a, b = ({k: v for k, v in c.items() if k not in EIGEN_ONLY} for c in (a, b))
    if a.get("algo") == b.get("algo") == "trpo":
        a, b = ({k: v for k, v in c.items() if k not in UNUSED_BY_TRPO} for c in (a, b))
    return a == b


def previous_run(out: Path, flags: list[str]) -> str | None:
    """"finished" or "resumable" when ``out`` holds a run of exactly these flags, else None.

    A run is finished when its budget is spent, or when it stopped at its target (``--target-success``,
    ``--target-ratio``, held over ``--target-hold`` evaluations, as the run itself decides)."""
    args = parsed(flags)
    want, target = _config_of(args), target_from(args)
    try:
        same = _trained_alike(json.loads((out / "config.json").read_text()), want)
        rows = json.loads((out / "curve.json").read_text()) if (out / "curve.json").exists() else []
    except (OSError, ValueError):
        return None
    if not same:
        return None
    if rows and (rows[-1]["env_steps"] + want["batch_steps"] > want["total_steps"]
                 or target.reached(rows)):
        return "finished"
    return "resumable" if (out / "checkpoint.pt").exists() else None


def option_usage(out: Path, last: int = 10) -> list[float]:
    """Each option's share of the steps over the run's last ``last`` updates (updates.jsonl)."""
    rows = [json.loads(line) for line in (out / "updates.jsonl").read_text().splitlines()[-last:]]
    k = sum(1 for key in rows[-1] if key.startswith("usage") and key[5:].isdigit())
    return [sum(r[f"usage{o}"] for r in rows) / len(rows) for o in range(k)]

"""When a run has learned enough to stop: the target both trainers share.

Success at the step limit alone means little (a random walk reaches most
n=36 goals before the limit, and the untrained n=16 policy most n=16 ones:
docs/results.md, "Evaluation"), so the target asks for a success rate *and*
a ratio of steps to the exact optimum, and for both to hold over ``hold``
consecutive evaluations, so one lucky evaluation does not end a run. It
reads the learning curve, so a resumed run stops where an uninterrupted one
would.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from plumbing.flags import setting


@dataclass(frozen=True)
class Target:
    """Flags ``--target-success``, ``--target-ratio``, ``--target-hold`` (learner/cli.py)."""

    success: float | None = setting(None, "stop once evaluation success reaches this (and the ratio holds)")
    ratio: float | None = setting(None, "stop once mean steps / optimal steps is at most this (and success holds)")
    hold: int = setting(2, "both over this many consecutive evaluations of the trained policy")

    def __post_init__(self) -> None:
        if self.success is not None and not 0 <= self.success <= 1:
            raise ValueError(f"target_success must be in [0, 1]; got {self.success!r}")
        if self.ratio is not None and not (self.ratio >= 1 and math.isfinite(self.ratio)):
            raise ValueError(f"target_ratio must be a finite number >= 1 (steps / optimal steps); got {self.ratio!r}")
        if self.hold < 1:
            raise ValueError(f"target hold must be >= 1; got {self.hold!r}")

    @property
    def active(self) -> bool:
        return self.success is not None or self.ratio is not None

    def met_by(self, row: dict) -> bool:
        """One evaluation meets both bounds (a missing bound always holds)."""
        return ((self.success is None or row["success_rate"] >= self.success)
                and (self.ratio is None or row["ratio_to_optimal"] <= self.ratio))

    def reached(self, curve: list[dict]) -> bool:
        """The last ``hold`` evaluations of the curve all meet the target. The untrained evaluation
        (update 0) never counts: a run stops on what it learned."""
        trained = [row for row in curve[-self.hold:] if row.get("update", 1) > 0]
        if not self.active or len(trained) < self.hold:
            return False
        return all(self.met_by(row) for row in trained)

    def describe(self) -> str:
        parts = ([f"success >= {self.success}"] if self.success is not None else []) + \
                ([f"steps/optimal <= {self.ratio}"] if self.ratio is not None else [])
        return " and ".join(parts) + f", over {self.hold} consecutive evaluations" if parts else "none"


def report(curve: list[dict]) -> dict:
    """The untrained evaluation (the curve's first row, at update 0) beside the final one."""
    out = {}
    for label, row in (("untrained", curve[0] if curve else None), ("final", curve[-1] if curve else None)):
        if row is not None:
            out[label] = {k: row[k] for k in ("update", "env_steps", "success_rate", "ratio_to_optimal") if k in row}
    return out

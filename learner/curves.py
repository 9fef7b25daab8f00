"""Learning-curve files: CSV, JSON and a PNG plot."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path


def write_curve(out: Path, rows: list[dict]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "curve.json").write_text(json.dumps(rows, indent=1) + "\n")
    if not rows:
        return
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(out / "curve.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


def _style(label: str, labels: list[str], points: int) -> dict:
    """One colour per family (the label without its "-s<seed>"), one line style per seed, and
    markers for a series of a few points (a run that stopped at its target)."""
    family = lambda name: re.sub(r"-s\d+$", "", name)
    families = list(dict.fromkeys(family(n) for n in labels))
    seeds = [n for n in labels if family(n) == family(label)]
    style = {"color": f"C{families.index(family(label)) % 10}", "ls": ("-", "--", ":", "-.")[seeds.index(label) % 4]}
    return {**style, "marker": "o"} if points < 5 else style


def plot_curves(path: Path, series: dict[str, list[dict]], title: str) -> None:
    """Success rate and steps / optimal against env steps, one line per series."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
    for label, rows in series.items():
        xs = [r["env_steps"] for r in rows]
        style = _style(label, list(series), len(rows))
        ax1.plot(xs, [r["success_rate"] for r in rows], label=label, **style)
        ax2.plot(xs, [r["ratio_to_optimal"] for r in rows], label=label, **style)
    ax1.set(xlabel="env steps", ylabel="success rate", ylim=(0, 1.02))
    ax2.set(xlabel="env steps", ylabel="mean steps / optimal", yscale="log")
    ax2.axhline(1.0, color="grey", lw=0.8, ls=":")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)

"""Where the eigenoptions of spectral weights frames lead on n=36: one row per frame and eigenoption.

For each frame (``python -m spectral_worker.offline --out FILE`` writes one) and each eigenoption of its
φ_1..φ_m, as the learner builds them (``--rotation`` and ``--directions D`` as the learner's
``--eigen-rotation`` and ``--eigen-directions``): the cell of its maximum, its local maxima
(learner/eigenoptions.py ``peaks``) and the share of cells from which its eigenpurpose's exact optimum climbs
to that maximum (``optimum_reach``, at the eigenoptions' discount). The exact eigenvectors come first, as the
reference. Per frame it also gives the angle of φ_1 in the plane of the exact φ_1, φ_2 (least squares), as
learned and as used: on n=36 λ_2 = λ_3, so any angle spans the right plane, but the exact pair's
eigenoptions climb to the four corners and the pair turned by 45° to the middles of the walls.

    python -m bench.frames runs/spectral36/weights.bin runs/spectral36s1/weights.bin [--rotation varimax]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from actors.fourrooms import make_layout
from bench.report import target, write
from learner import eigenoptions as eo


def facts(table: np.ndarray, room, gamma: float) -> tuple[list[tuple[int, int]], np.ndarray, np.ndarray]:
    """Per eigenoption of ``table`` (n*n, columns): its maximum's cell, its local maxima and its reach."""
    tops = [divmod(int(cell), room.size) for cell in eo.maxima(table, room)]
    return tops, eo.peaks(table, room)[room.free_flat].sum(axis=0), eo.optimum_reach(table, room, gamma)


def angle(table: np.ndarray, exact: np.ndarray, room) -> float:
    """Degrees of the table's φ_1 in the plane of the exact φ_1, φ_2 (least-squares coefficients)."""
    free = room.free_flat
    c = np.linalg.lstsq(exact[free, :2].astype(float), table[free, 0].astype(float), rcond=None)[0]
    return float(np.degrees(np.arctan2(c[1], c[0])))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.frames", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("frames", nargs="+", type=Path, help="spectral weights frames of the n=36 onehot room")
    p.add_argument("--eigenfunctions", type=int, default=2, help="m, as the learner's --eigenfunctions")
    p.add_argument("--directions", type=int, default=0, help="D, as the learner's --eigen-directions")
    p.add_argument("--rotation", default="none", choices=eo.ROTATIONS,
                   help="as the learner's --eigen-rotation, applied before --directions")
    p.add_argument("--gamma", type=float, default=0.8, help="the eigenoptions' discount (--eigen-gamma)")
    p.add_argument("--name", default="frames", help="bench/results/<name>.json")
    args = p.parse_args(argv)
    for f in args.frames:
        if not f.is_file():
            p.error(f"no weights frame at {f}")
    room = make_layout("thesis", 36)
    exact = eo.exact_table(room, args.eigenfunctions)
    tables = {"exact": exact}
    for f in args.frames:
        tables[str(f)] = eo.learned_table(f.read_bytes(), room, "onehot", args.eigenfunctions)[0]
    rows, figures = [], {}
    for i, (name, table) in enumerate(tables.items()):
        turned = eo.arrange(table, room, args.rotation, args.directions)
        tops, counts, reach = facts(turned, room, args.gamma)
        deg = angle(table, exact, room) + 0.0  # no "-0.0" for the exact table
        used = angle(turned, exact, room) + 0.0
        for j, (top, count, r) in enumerate(zip(tops, counts, reach)):
            first = j == 0
            rows.append([name if first else "", round(deg, 1) if first else "", round(used, 1) if first else "",
                         j, str(top), int(count), round(float(r), 3)])
        figures[f"frame{i}.angle_deg"] = deg
        figures[f"frame{i}.used_angle_deg"] = used
        figures[f"frame{i}.peaks_total"] = float(counts.sum())
        figures[f"frame{i}.reach_min"] = float(reach.min())
    figures["learned_reach_min"] = min(figures[f"frame{i}.reach_min"] for i in range(1, len(tables)))
    write(args.name, figures, [target("learned_reach_min", ">=", 0.9)], rows,
          ["frame", "phi_1 angle", "used angle", "eigenoption", "maximum", "local maxima", "optimum reach"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

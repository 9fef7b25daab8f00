"""What a (re)started process spends before its first update: each import it waits on, in fresh interpreters.

A restarted learner or actor recovers in about its cold start, and that is mostly importing
(docs/results.md, "Faults and hostile input"). Each case runs ``--repeats`` times in a new
``python -c`` (one at a time, one torch thread) and reports the median seconds of the timed part:
what torch's own import costs, and each cost the learner's and the actors' start used to pay beside
it, against what they do now:

- ``torch.optim.Adam(...)``, whose first construction imports torch._dynamo, against nets/adam.py;
- the first ``torch.autograd.grad`` with a tensor ``grad_outputs`` (it imports sympy), against the
  gradient of the scalar (value · w).sum() that learner/trust_region.py takes now;
- ``scipy.sparse.csgraph.shortest_path`` for the room's distances, import included, against the
  breadth-first search of actors/fourrooms/graph.py;
- and the whole import of each process' module (``learner.service``, ``actors.service``).

    python -m bench.startup [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
from pathlib import Path

from bench.report import target, write

ROOT = Path(__file__).resolve().parents[1]
# each case: (setup, the timed statement); the timed part's seconds are printed by the child
CASES = {
    "import torch": ("", "import torch"),
    "torch.optim.Adam, first": ("import torch; p = [torch.zeros(3, requires_grad=True)]", "torch.optim.Adam(p)"),
    "nets.adam.Adam, first": ("import torch; from nets.adam import Adam; p = [torch.zeros(3, requires_grad=True)]",
                              "Adam(p)"),
    "grad, tensor grad_outputs, first": (
        "import torch; x = torch.ones(4, requires_grad=True); y = x * 2; w = torch.ones(4)",
        "torch.autograd.grad(y, [x], grad_outputs=w)"),
    "grad of (y·w).sum(), first": (
        "import torch; x = torch.ones(4, requires_grad=True); y = x * 2; w = torch.ones(4)",
        "torch.autograd.grad((y * w).sum(), [x])"),
    "scipy distances, n=16": (
        "import numpy; from actors.fourrooms.layout import make_layout; room = make_layout('thesis', 16)",
        "from scipy.sparse import csgraph; from actors.fourrooms import adjacency; "
        "csgraph.shortest_path(adjacency(room), method='D', unweighted=True)"),
    "BFS distances, n=16": (
        "import numpy; from actors.fourrooms.layout import make_layout; room = make_layout('thesis', 16)",
        "from actors.fourrooms.graph import distances; distances(room)"),
    "import learner.service": ("", "import learner.service"),
    "import actors.service": ("", "import actors.service"),
}


def timed(setup: str, statement: str) -> float:
    code = f"{setup}\nimport time\nt0 = time.perf_counter()\n{statement}\nprint(time.perf_counter() - t0)"
    env = {**os.environ, "OMP_NUM_THREADS": "1",
           "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=300, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.startup", description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=5, help="fresh interpreters per case (the median is reported)")
    args = p.parse_args(argv)
    if args.repeats < 1:
        p.error("--repeats must be >= 1")
    load_before = os.getloadavg()[0]
    runs: dict[str, list[float]] = {name: [] for name in CASES}
    for _ in range(args.repeats):  # interleaved, so a change in the host's load touches every case alike
        for name, (setup, statement) in CASES.items():
            runs[name].append(timed(setup, statement))
    med = {name: statistics.median(v) for name, v in runs.items()}
    figures = {f"s.{name}": v for name, v in med.items()}
    figures.update({"load_before": load_before, "load_after": os.getloadavg()[0], "repeats": args.repeats,
                    "saved_s.adam": med["torch.optim.Adam, first"] - med["nets.adam.Adam, first"],
                    "saved_s.grad": med["grad, tensor grad_outputs, first"] - med["grad of (y·w).sum(), first"],
                    "saved_s.distances": med["scipy distances, n=16"] - med["BFS distances, n=16"]})
    targets = [target("saved_s.adam", ">", 0), target("saved_s.grad", ">", 0), target("saved_s.distances", ">", 0)]
    rows = [[name, med[name], min(runs[name]), max(runs[name])] for name in CASES]
    write("startup", figures, targets, rows, ["case", "median s", "min s", "max s"])
    print(f"load average {load_before:.1f} before, {figures['load_after']:.1f} after")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

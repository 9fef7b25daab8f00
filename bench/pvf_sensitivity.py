"""How far LSPI's figures move when an exact Laplacian basis is tilted slightly: the yardstick for the learned bases.

A learned basis never spans the exact eigenvectors' span exactly. To tell how close it must be for
``bench.pvf``'s target (the same success share as the exact basis, the value error within 1.1×),
this tilts the first k eigenvectors V_k of L_sym and of L towards the rest, V_k + ε V_rest G /
√(N − k) with G standard normal (one draw per seed), and runs LSPI from the model on each. It
reports, per basis, size and ε, the subspace similarity of the tilted span to V_k (the measure
``pvf.py --learn-curve`` gives for a network) and the range of the error and of the success share
over the seeds, and how many seeds keep the exact basis' success share.

    python -m bench.pvf_sensitivity
    python -m bench.pvf_sensitivity --bases comb --sizes 50 --eps 0.001,0.01 --seeds 10
"""

from __future__ import annotations

import argparse

import numpy as np

from bench.report import write
from spectral_worker import pvf
from spectral_worker.spectrum import subspace_similarity


def tilted(vectors: np.ndarray, k: int, eps: float, seed: int) -> np.ndarray:
    rest = vectors[:, k:]
    g = np.random.default_rng(seed).standard_normal((rest.shape[1], k))
    return vectors[:, :k] + eps * rest @ g / np.sqrt(rest.shape[1])


def figures(task: pvf.GoalTask, basis: np.ndarray, data, v_star, max_iterations: int) -> dict:
    res = pvf.lspi(task, pvf.orthonormal_features(task, basis), data, max_iterations)
    return pvf.assess(task, res.q, res.policy, v_star)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.pvf_sensitivity", description=__doc__.split("\n\n")[0])
    d = " (default %(default)s)"
    p.add_argument("--size", type=int, default=16, help="grid side n of the thesis room" + d)
    p.add_argument("--gamma", type=float, default=pvf.GAMMA, help="discount" + d)
    p.add_argument("--bases", default="lsym,comb", help="exact bases: lsym, comb" + d)
    p.add_argument("--sizes", default="5,10,20,50", help="basis sizes" + d)
    p.add_argument("--eps", default="0.001,0.003,0.01,0.03,0.1", help="tilts ε" + d)
    p.add_argument("--seeds", type=int, default=5, help="draws of G per size and ε" + d)
    p.add_argument("--max-iterations", type=int, default=pvf.MAX_ITERATIONS, help="policy-iteration steps at most" + d)
    args = p.parse_args(argv)
    from threadpoolctl import threadpool_limits

    task = pvf.GoalTask.of(args.size, gamma=args.gamma)
    data = pvf.model_transitions(task)
    v_star = pvf.value_iteration(task).max(axis=1)
    sizes = pvf.parse_sizes(args.sizes, task.states.size)
    names = [b.strip() for b in args.bases.split(",")]
    if not names or any(b not in ("lsym", "comb") for b in names):
        p.error(f"--bases: choose from lsym, comb; got {args.bases!r}")
    eps = [float(e) for e in args.eps.split(",")]
    out, rows = {}, []
    with threadpool_limits(1):
        for name in names:
            vectors = pvf.laplacian_basis(task.room, normalized=name == "lsym")
            for k in sizes:
                exact = figures(task, vectors[:, :k], data, v_star, args.max_iterations)
                out[f"{name}_{k}_exact_rel_error"] = exact["rel_error"]
                out[f"{name}_{k}_exact_success"] = exact["success"]
                for e in eps:
                    tilts = [tilted(vectors, k, e, s) for s in range(args.seeds)]
                    runs = [(subspace_similarity(b, vectors[:, :k]),
                             figures(task, b, data, v_star, args.max_iterations)) for b in tilts]
                    sim = float(np.mean([r[0] for r in runs]))
                    err = [r[1]["rel_error"] for r in runs]
                    suc = [r[1]["success"] for r in runs]
                    same = sum(s == exact["success"] for s in suc)
                    key = f"{name}_{k}_eps{e:g}"
                    out.update({f"{key}_subspace": sim, f"{key}_same_success": same,
                                f"{key}_rel_error_min": min(err), f"{key}_rel_error_max": max(err),
                                f"{key}_success_min": min(suc), f"{key}_success_max": max(suc)})
                    rows.append([name, k, f"{e:g}", f"{1 - sim:.1e}", f"{exact['rel_error']:.3f}",
                                 f"{min(err):.3f}-{max(err):.3f}", f"{exact['success']:.3f}",
                                 f"{min(suc):.3f}-{max(suc):.3f}", f"{same}/{args.seeds}"])
    write("pvf_sensitivity", out, [], rows,
          ["basis", "size", "eps", "1 - subspace", "error (exact)", "error (tilted)", "success (exact)",
           "success (tilted)", "same success"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

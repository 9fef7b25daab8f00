"""Proto-value functions: LSPI on the exact, learned and kernel bases, against the issue's targets.

Runs ``python -m spectral_worker.pvf`` with the same flags (and writes the same files under
``--out``), then checks:

- the full exact bases (L_sym and L) recover V* to a relative error ≤ 1e-6 and succeed from
  every cell, with the model's LSTD and with the random walk's samples;
- the learned basis, at each size it has, is within 1.1× the value error of the exact basis it
  learns (the combinatorial L's eigenvectors) with the same success share (model LSTD);

and reports, as figures without targets, the smallest size that succeeds from every cell for each
basis, and the geodesic kernels' error over L_sym's at the small sizes.

    python -m bench.pvf                                   # trains the learned basis here (minutes)
    python -m bench.pvf --learned runs/pvf/learned_weights.bin
"""

from __future__ import annotations

from bench.report import target, write
from spectral_worker import pvf

SMALL = (5, 10, 20)


def figures_of(result: dict) -> tuple[dict, list[dict]]:
    rows = {(r["basis"], r["source"], r["size"]): r for r in result["rows"]}
    full = max(result["sizes"])
    figures, targets = {}, []
    for basis in ("lsym", "comb", "ggk"):
        for source in pvf.SOURCES:
            r = rows.get((basis, source, full))
            if r is None:
                continue
            figures[f"{basis}_{source}_full_rel_error"] = r["rel_error"]
            figures[f"{basis}_{source}_full_success"] = r["success"]
            if basis != "ggk":
                targets += [target(f"{basis}_{source}_full_rel_error", "<=", 1e-6),
                            target(f"{basis}_{source}_full_success", ">=", 1.0)]
    ratios, gaps = [], []
    for (basis, source, size), r in sorted(rows.items()):
        exact = rows.get(("comb", source, size))
        if basis == "learned" and source == "model" and exact is not None:
            ratios.append(r["rel_error"] / exact["rel_error"])
            gaps.append(abs(r["success"] - exact["success"]))
            figures[f"learned_over_comb_rel_error_{size}"] = ratios[-1]
            figures[f"learned_minus_comb_success_{size}"] = r["success"] - exact["success"]
    if ratios:
        figures["learned_over_comb_rel_error_max"] = max(ratios)
        figures["learned_comb_success_gap_max"] = max(gaps)
        targets += [target("learned_over_comb_rel_error_max", "<=", 1.1),
                    target("learned_comb_success_gap_max", "<=", 0.0)]
    for size in SMALL:
        ggk, lsym = rows.get(("ggk", "model", size)), rows.get(("lsym", "model", size))
        if ggk and lsym:
            figures[f"ggk_over_lsym_rel_error_{size}"] = ggk["rel_error"] / lsym["rel_error"]
    for key, size in result["smallest_succeeding"].items():
        figures[f"smallest_succeeding_{key.replace('/', '_')}"] = size
    return figures, targets


def main(argv=None) -> int:
    parser = pvf.build_parser()
    parser.prog = "python -m bench.pvf"
    parser.set_defaults(out="runs/pvf/bench")
    args = parser.parse_args(argv)
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(args.threads)
    with threadpool_limits(args.threads):
        result = pvf.run(args)
    print(pvf.report(result))
    figures, targets = figures_of(result)
    header = ["basis", "LSTD", "size", "rel error", "success", "false absorbing"]
    rows = [[r["basis"], r["source"], r["size"], r["rel_error"], r["success"], r["false_absorbing"]]
            for r in result["rows"]]
    write("pvf", figures, targets, rows, header)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

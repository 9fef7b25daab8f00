"""Proto-value functions: LSPI on the exact, learned and kernel bases, against the issue's targets.

Runs ``python -m spectral_worker.pvf`` with the same flags (and writes the same files under
``--out``), then checks:

- the full exact bases (L_sym and L) recover V* to a relative error ≤ 1e-6 and succeed from
  every cell, with the model's LSTD and with the random walk's samples;
- each learned basis, at each size it has, is within 1.1× the value error of the exact basis it
  learns (``learned`` and its Ritz-rotated ``learned_ritz``: the combinatorial L's eigenvectors;
  ``learned_lsym`` and ``learned_lsym_ritz``: L_sym's) with the same success share (model LSTD).
  Errors below ``EXACT`` (the full-basis tolerance) count as equal: both bases then recover V*,
  and their ratio is one of round-off. With each verdict goes, as a figure, the subspace similarity
  of the learned columns to the exact ones (``<basis>_<size>_subspace``), the measure that
  ``bench.pvf_sensitivity`` tilts the exact basis by;

and reports, as figures without targets, the smallest size that succeeds from every cell for each
basis, and the geodesic kernels' error over L_sym's at the small sizes.

    python -m bench.pvf                         # trains the networks here (an hour), or reads them from --out
    python -m bench.pvf --out runs/pvf          # the networks that python -m spectral_worker.pvf saved there
"""

from __future__ import annotations

from bench.report import target, write
from spectral_worker import pvf

SMALL = (5, 10, 20)
EXACT = 1e-6  # the full-basis target: errors below it are V* recovered, whatever their round-off


def figures_of(result: dict) -> tuple[dict, list[dict]]:
    rows = {(r["basis"], r["source"], r["size"]): r for r in result["rows"]}
    full = result["cells"] - 1  # every non-goal cell: the full basis, checked only where the run has that size
    figures, targets = {}, []
    for basis in ("lsym", "comb", "ggk"):
        for source in pvf.SOURCES:
            r = rows.get((basis, source, full))
            if r is None:
                continue
            figures[f"{basis}_{source}_full_rel_error"] = r["rel_error"]
            figures[f"{basis}_{source}_full_success"] = r["success"]
            if basis != "ggk":
                targets += [target(f"{basis}_{source}_full_rel_error", "<=", EXACT),
                            target(f"{basis}_{source}_full_success", ">=", 1.0)]
    for learned, exact_name in pvf.LEARNS.items():
        for (basis, source, size), r in sorted(rows.items()):
            exact = rows.get((exact_name, source, size))
            if basis != learned or source != "model" or exact is None:
                continue
            key = f"{learned}_{size}"
            figures[f"{key}_rel_error_ratio"] = max(r["rel_error"], EXACT) / max(exact["rel_error"], EXACT)
            figures[f"{key}_success_gap"] = abs(r["success"] - exact["success"])
            figures[f"{key}_exact_success"] = exact["success"]
            figures[f"{key}_subspace"] = r["subspace"]
            targets += [target(f"{key}_rel_error_ratio", "<=", 1.1), target(f"{key}_success_gap", "<=", 0.0)]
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
    parser.set_defaults(out="runs/pvf")
    args = parser.parse_args(argv)
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(args.threads)
    with threadpool_limits(args.threads):
        result = pvf.run(args)
    print(pvf.report(result))
    figures, targets = figures_of(result)
    header = ["basis", "LSTD", "size", "rel error", "success", "false absorbing", "subspace"]
    rows = [[r["basis"], r["source"], r["size"], r["rel_error"], r["success"], r["false_absorbing"],
             "-" if r["subspace"] is None else f"{r['subspace']:.6f}"] for r in result["rows"]]
    write("pvf", figures, targets, rows, header)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

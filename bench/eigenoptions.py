"""TRHPO with eigenoptions on n=36, against TRPO and plain TRHPO.

Each run is ``python -m learner.local`` in its own process (``--workers`` at a
time, one torch thread each), on n=36 stochastic onehot with the n=36 batch
of bench/learning.py (N36_FLAGS: 1,024 envs, 64k-step batches, β=0.01),
evaluating 256 episodes every 5 updates. Methods:

    trpo       the flat baseline
    trhpo      k=4 task options
    exact      k=4 task options + 2m eigenoptions of the room's exact eigenvectors (--eigenfunctions m),
               and every network also reads φ of the agent's and the goal's cell (--eigen-uses both)
    learned    the same with φ from a spectral worker's published weights file (--spectral-weights;
               the learner service follows the live worker, tests/test_services.py; one process reads a file;
               python -m spectral_worker.offline writes one without a service, and the bench runs it first
               when the file does not exist)
    exact-options  ablation: the eigenoptions alone (--eigen-uses options, the runs of stop 24)
    exact-inputs   ablation: φ as inputs alone, no eigenoptions (--eigen-uses inputs)

The exact and learned runs take the flags of ``--setting`` (SETTINGS): by default ``switch``, the setting
with which the learned method met the targets (stop 39); ``defaults`` leaves learner.local's own, as every
run before stop 40 did. ``--extra`` flags come after them and override them.

Runs are ``<method>-s<seed>``, up to ``--steps`` env steps (30M), stopping
once success ≥ 0.95 at ≤ 1.5× the optimal steps has held over 5
evaluations. The sparse task, ``sparse-<method>-s<seed>``: n=36
deterministic, from the top-left corner cell to the bottom-right one, the
env's step limit, running its whole budget; it reports the env steps until
a training episode first reaches the goal (the end of the update whose
batch held the first success) and until 95% evaluation success; where plain
TRHPO never reached the goal, the steps its run took bound its first goal.

Every run's untrained evaluation (update 0) is in its curve and in the table.
Runs with eigenoptions add their quality at the last evaluation: the share
of cells whose greedy step raises each eigenoption's intrinsic return (min
and mean over the eigenoptions) and the mean share where it is optimal
(learner/eigenoptions.py ``raising_shares``, ``optimal_shares``), and the
smallest share of cells from which an eigenoption's exact optimum climbs to
its maximum (``optimum_reach``; runs saved before it have none).
Wall time is the run's compute time, acting plus updating, summed from
``updates.jsonl`` (evaluations excluded, so runs that shared the machine
differently compare).

    python -m bench.eigenoptions [--seeds 3] [--methods trhpo,exact] [--steps 30000000] [--workers 2]
    python -m bench.eigenoptions --reuse ...   # read back finished runs, resume unfinished ones
    python -m bench.eigenoptions --report-only ...   # the table of the runs as far as they got, training nothing
    python -m bench.eigenoptions --only-sparse --methods trhpo,exact   # the sparse task alone
    python -m bench.eigenoptions --methods exact --tag task --extra=--usage-over --extra=task   # a variant

The whole comparison is many hours here: ``--reuse`` continues where it
stopped, from each run's checkpoint.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

from bench.learning import N36_FLAGS, ROOT, run_all, selected
from bench.report import RESULTS, target, write
from learner.curves import plot_curves
from learner.runs import previous_run

METHODS = ("trpo", "trhpo", "exact", "learned")
ABLATIONS = {"exact-options": "options", "exact-inputs": "inputs"}  # method: --eigen-uses, with exact φ
SUCCESS, RATIO, HOLD = 0.95, 1.5, 5  # the target, held over its last 5 evaluations
SPARSE_SUCCESS = 0.95
# --setting: learner.local flags of the runs with eigenoptions (exact, learned), before any --extra, which may
# override them. "switch" is the setting with which the learned method met the targets (docs/results.md, stop 39):
# the usage term over all options until the first evaluation at >= 0.95 success and <= 3x, then over the task
# options, with the MI term over them, a wider gate step and no task-option entropy bonus; the eigenoptions run
# 32 steps (--eigen-duration) until the first evaluation at <= 150x, then 8, ending at their first step that does
# not climb and starting only where one climbs; the degenerate pair turned to its most peaked rotation. The
# eigenoptions' entropy weight stays at 0.01, below the learner's default: on n=36 0.3 let their greedy steps
# flip where the gate no longer runs them. Their keypoints statistics are held after the first batch, the
# learner's default since stop 42 (stop 43 ran the learned method so); stops 39-40 moved them, which --extra
# --eigen-calibration --extra running gives back (docs/results.md, "Option quality"). One env in 16 of each
# actor draws the eigenoptions uniformly (--eigen-explore 0.0625), the learner's default since stop 45; every
# run before it had the gate choose everywhere, which --extra=--eigen-explore --extra=0 gives back.
SETTINGS = {
    "switch": ["--usage-task-below", "3.0", "--mi-after", "task", "--gate-max-kl-after", "0.04",
               "--entropy-weight-after", "0", "--eigen-rules-below", "150", "--eigen-stop-after", "no-raise",
               "--eigen-start-after", "climbing", "--eigen-rotation", "varimax", "--eigen-duration", "32",
               "--eigen-duration-after", "8", "--eigen-entropy-weight", "0.01"],
    "defaults": [],
}
# and on the sparse task: the keypoints statistics running. Its episodes all start in one corner, so the first
# batch, whose statistics "first" holds, saw only a corner of the room, and with them some runs never reached 95%
# evaluation success in the budget (docs/results.md, "Option quality", stop 43)
SPARSE_SETTINGS = {"switch": ["--eigen-calibration", "running"], "defaults": []}
# the frame the learned method reads when --spectral-weights names no file that exists: the worker's network
# trained on the n=36 goal-free room's exact graph (spectral_worker/offline.py), seed 0
OFFLINE_FLAGS = ["--size", "36", "--obs", "onehot", "--iterations", "1500", "--state-batch", "4096",
                 "--edge-batch", "4096", "--seed", "0"]
DEFAULT_WEIGHTS = Path("runs/spectral36/weights.bin")


def method_flags(method: str, args) -> list[str]:
    if method == "trpo":
        return ["--algo", "trpo"]
    flags = ["--algo", "trhpo"]
    if method in ("exact", "learned", *ABLATIONS):
        source = "exact" if method in ABLATIONS else method
        flags += ["--eigenoptions", source, "--eigenfunctions", str(args.eigenfunctions),
                  "--eigen-uses", ABLATIONS.get(method, "both")]
    if method in ("exact", "learned"):
        flags += SETTINGS[args.setting]
    if method == "learned":
        flags += ["--spectral-weights", str(args.spectral_weights)]
    return flags


def plan(args) -> dict[str, list[str]]:
    common = ["--threads", "1", "--size", "36", "--obs", "onehot", "--eval-every", "5", "--eval-episodes", "256",
              *N36_FLAGS, "--total-steps", str(args.steps)]
    dense = ["--mode", "stochastic", *common, "--target-success", str(SUCCESS), "--target-ratio", str(RATIO),
             "--target-hold", str(HOLD)]
    # no stopping target: a sparse run that stopped at 95% evaluation success could end before any training
    # episode had reached the goal (seed 3), which left its first goal unmeasured
    sparse = ["--mode", "deterministic", *common]
    extra, tag = args.extra or [], f"-{args.tag}" if args.tag else ""
    out = {}
    for s in range(args.seeds):
        for m in [] if args.only_sparse else args.methods:
            out[f"{m}{tag}-s{s}"] = dense + method_flags(m, args) + extra + ["--seed", str(s)]
        if args.sparse:
            for m in args.methods:
                own = SPARSE_SETTINGS[args.setting] if m in ("exact", "learned") else []
                out[f"sparse-{m}{tag}-s{s}"] = sparse + method_flags(m, args) + own + extra + ["--seed", str(s)]
    return out


def updates_of(folder: Path) -> list[dict]:
    path = folder / "updates.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def compute_seconds(updates: list[dict]) -> list[float]:
    """Acting plus updating seconds after each update, cumulative."""
    out, total = [], 0.0
    for u in updates:
        total += u.get("update_s", 0.0) + u.get("acting_s", 0.0)
        out.append(total)
    return out


def first_held(curve: list[dict], success: float, ratio: float | None, hold: int) -> float:
    """Env steps at the first evaluation that ends a run of ``hold`` evaluations meeting both bounds."""
    run = 0
    for row in curve:
        ok = (row["update"] > 0 and row["success_rate"] >= success
              and (ratio is None or row["ratio_to_optimal"] <= ratio))
        run = run + 1 if ok else 0
        if run >= hold:
            return float(row["env_steps"])
    return math.inf


def steps_to_ratio(curve: list[dict], ratio: float) -> float:
    for row in curve:
        if row["update"] > 0 and row["ratio_to_optimal"] <= ratio:
            return float(row["env_steps"])
    return math.inf


def first_goal(updates: list[dict], batch_steps: int) -> float:
    for i, u in enumerate(updates):
        if u.get("train_success", 0.0) > 0:
            return float((i + 1) * batch_steps)
    return math.inf


def eigen_quality(row: dict, measure: str) -> tuple[float, float]:
    """(min, mean) over the eigenoptions of an evaluation's ``eigen<j>.<measure>``; nan without eigenoptions."""
    values = [v for k, v in row.items() if k.startswith("eigen") and k.endswith("." + measure)]
    return (min(values), sum(values) / len(values)) if values else (math.nan, math.nan)


def summarise(name: str, curve: list[dict], updates: list[dict], batch_steps: int) -> dict:
    seconds = compute_seconds(updates)
    last, first = curve[-1], curve[0]
    raises, optimal = eigen_quality(last, "raises"), eigen_quality(last, "optimal")
    reach = eigen_quality(last, "optimum_reach")
    out = {"eigen_raises_min": raises[0], "eigen_raises_mean": raises[1], "eigen_optimal_min": optimal[0],
           "eigen_optimal_mean": optimal[1], "eigen_optimum_reach_min": reach[0],
           "untrained_success": first["success_rate"], "untrained_ratio": first["ratio_to_optimal"],
           "final_success": last["success_rate"], "final_ratio": last["ratio_to_optimal"],
           "best_ratio": min(r["ratio_to_optimal"] for r in curve[1:]) if len(curve) > 1 else math.inf,
           "env_steps": float(last["env_steps"]), "compute_s": seconds[-1] if seconds else 0.0}
    if name.startswith("sparse-"):
        out["steps_to_first_goal"] = first_goal(updates, batch_steps)
        out["steps_to_95"] = first_held(curve, SPARSE_SUCCESS, None, 1)
    else:
        out["steps_to_target"] = first_held(curve, SUCCESS, RATIO, HOLD)
        out["held_last_5"] = float(len(curve) > HOLD and all(
            r["success_rate"] >= SUCCESS and r["ratio_to_optimal"] <= RATIO for r in curve[-HOLD:]))
    return out


def trhpo_baseline(curves: dict, folder: Path, args, seed: int) -> tuple[str | None, list[dict] | None]:
    """Plain TRHPO's run for a seed, as (name, curve): the tagged run if it was selected, else the untagged
    ``trhpo-s<seed>`` from ``folder`` (the baseline of a tag whose --extra changes the eigenoptions alone);
    (None, None) for an untagged comparison that did not select it.

    The curve is None unless that run is finished (its target held, or its budget spent): TRHPO's best so far
    in a run still going is not TRHPO's best, and half its steps to it would judge the target too early."""
    tag = f"-{args.tag}" if args.tag else ""
    if f"trhpo{tag}-s{seed}" in curves:
        name, flags = f"trhpo{tag}-s{seed}", plan(args)
    elif tag:
        untagged = argparse.Namespace(**{**vars(args), "tag": "", "extra": None, "methods": ["trhpo"],
                                         "only_sparse": False, "sparse": False})
        name, flags = f"trhpo-s{seed}", plan(untagged)
    else:
        return None, None
    if previous_run(folder / name, flags[name]) != "finished":
        return name, None
    return name, curves.get(name) or json.loads((folder / name / "curve.json").read_text())


def targets_for(figures: dict, curves: dict, args, folder: Path = RESULTS / "eigenoptions",
                batch_steps: int = 65536) -> list[dict]:
    out = []
    tag = f"-{args.tag}" if args.tag else ""
    for s in range(args.seeds):
        learned, (base_name, baseline) = f"learned{tag}-s{s}", trhpo_baseline(curves, folder, args, s)
        if learned in curves:
            out.append(target(f"{learned}.held_last_5", ">=", 1.0))
        if learned in curves and baseline is None and base_name and (folder / base_name / "curve.json").is_file():
            print(f"s{s}: {base_name} is not finished, so the half-steps target of {learned} is not judged")
        if learned in curves and baseline is not None:
            best = min(r["ratio_to_optimal"] for r in baseline[1:]) if len(baseline) > 1 else math.inf
            figures[f"s{s}.trhpo_best_ratio"] = best
            mine, theirs = steps_to_ratio(curves[learned], best), steps_to_ratio(baseline, best)
            figures[f"s{s}.trhpo_steps_to_its_best"] = theirs
            figures[f"s{s}.learned_over_trhpo_steps_to_trhpo_best"] = mine / theirs
            # the target's verdict where the learned run stopped short of TRHPO's best: its best steps/opt within
            # half of TRHPO's steps to it (met iff at most TRHPO's best), and how far that half was covered
            half = [r["ratio_to_optimal"] for r in curves[learned][1:] if r["env_steps"] <= theirs / 2]
            figures[f"s{s}.learned_best_ratio_within_half_trhpo_steps"] = min(half, default=math.inf)
            figures[f"s{s}.learned_steps_over_half_trhpo_steps"] = curves[learned][-1]["env_steps"] / (theirs / 2)
            out.append(target(f"s{s}.learned_over_trhpo_steps_to_trhpo_best", "<=", 0.5))
        sl, st = f"sparse-learned{tag}-s{s}", f"sparse-trhpo-s{s}"
        if sl in curves and st not in curves and tag:
            st_curve = folder / st / "curve.json"
            if st_curve.is_file():  # the untagged baseline, as for the dense runs
                summary = summarise(st, json.loads(st_curve.read_text()), updates_of(folder / st), batch_steps)
                figures.update({f"{st}.{k}": v for k, v in summary.items()})
        if sl in curves and f"{st}.steps_to_first_goal" in figures:
            # where TRHPO never reached the goal its first goal lies past its run: the run's steps bound it
            theirs = figures[f"{st}.steps_to_first_goal"]
            if math.isinf(theirs):
                theirs = figures[f"{st}.env_steps"]
            figures[f"s{s}.sparse_first_goal_learned_minus_trhpo"] = figures[f"{sl}.steps_to_first_goal"] - theirs
            out.append(target(f"s{s}.sparse_first_goal_learned_minus_trhpo", "<", 0))
    return out


def ensure_weights(path: Path) -> None:
    """Trains the learned method's frame into ``path`` (spectral_worker.offline, OFFLINE_FLAGS) unless it exists."""
    if path.is_file():
        return
    command = [sys.executable, "-m", "spectral_worker.offline", *OFFLINE_FLAGS, "--out", str(path)]
    print(f"{path} does not exist: training it first (about 25 minutes on one core): "
          f"python -m spectral_worker.offline {' '.join(OFFLINE_FLAGS)} --out {path}", flush=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    if subprocess.run(command, cwd=ROOT).returncode != 0 or not path.is_file():
        raise SystemExit(f"training the spectral frame {path} failed")


def main() -> None:
    p = argparse.ArgumentParser(prog="python -m bench.eigenoptions", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--methods", default=",".join(METHODS),
                   help=f"comma-separated, of {', '.join(METHODS)} and the ablations {', '.join(ABLATIONS)}")
    p.add_argument("--steps", type=int, default=30_000_000, help="env steps per run at most")
    p.add_argument("--eigenfunctions", type=int, default=2, help="m: eigenfunctions, two eigenoptions each")
    p.add_argument("--spectral-weights", type=Path, default=DEFAULT_WEIGHTS,
                   help="the learned method's φ: a spectral worker's weights.bin for the n=36 goal-free room; "
                        "trained first (python -m spectral_worker.offline, about 25 minutes) if it does not exist")
    p.add_argument("--setting", choices=sorted(SETTINGS), default="switch",
                   help="learner.local flags of the exact and learned runs: switch (those of the runs that met "
                        f"the targets: {' '.join(SETTINGS['switch'])}, and on the sparse task "
                        f"{' '.join(SPARSE_SETTINGS['switch'])}) or defaults (learner.local's own); "
                        "--extra comes after them")
    p.add_argument("--no-sparse", dest="sparse", action="store_false", help="leave out the corner-to-corner task")
    p.add_argument("--only-sparse", action="store_true",
                   help="the corner-to-corner task alone, without the n=36 stochastic runs")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--only", default=None, help="comma-separated run names (e.g. sparse-exact-s0,trhpo-s1)")
    p.add_argument("--extra", action="append", default=None, metavar="ARG",
                   help="one more learner.local argument for every run, repeatable: --extra=--usage-over --extra=task")
    p.add_argument("--tag", default="", help="a suffix of the run names, for runs with --extra (<method>-<tag>-s<S>)")
    p.add_argument("--reuse", action="store_true", help="read back finished runs, resume unfinished ones")
    p.add_argument("--report-only", action="store_true",
                   help="train nothing: the table and results file of the selected runs as far as they got")
    args = p.parse_args()
    if args.only_sparse and not args.sparse:
        p.error("--only-sparse and --no-sparse leave nothing to run")
    args.methods = [m for m in args.methods.split(",") if m]
    unknown = set(args.methods) - set(METHODS) - set(ABLATIONS)
    if unknown:
        p.error(f"unknown method(s) {', '.join(sorted(unknown))}; known: {', '.join([*METHODS, *ABLATIONS])}")
    folder = RESULTS / "eigenoptions"
    chosen = selected(plan(args), args.only, p)
    if not args.report_only and any("--spectral-weights" in flags for flags in chosen.values()):
        ensure_weights(args.spectral_weights)
    if args.report_only:
        curves = {name: json.loads((folder / name / "curve.json").read_text()) for name in chosen
                  if (folder / name / "curve.json").is_file()}
        if not curves:
            p.error(f"--report-only: none of {', '.join(chosen)} has a curve under {folder}")
    else:
        curves = run_all(chosen, folder, args.workers, args.reuse)
    batch = int(N36_FLAGS[N36_FLAGS.index("--batch-steps") + 1])
    figures, rows = {}, []
    for name, curve in curves.items():
        summary = summarise(name, curve, updates_of(folder / name), batch)
        figures.update({f"{name}.{k}": v for k, v in summary.items()})
        rows.append([name, summary["untrained_success"], summary["untrained_ratio"], summary["env_steps"],
                     summary["compute_s"], summary["final_success"], summary["final_ratio"], summary["best_ratio"],
                     summary.get("steps_to_target", math.nan), summary.get("steps_to_first_goal", math.nan),
                     summary.get("steps_to_95", math.nan), summary["eigen_raises_min"],
                     summary["eigen_raises_mean"], summary["eigen_optimal_mean"], summary["eigen_optimum_reach_min"]])
    targets = targets_for(figures, curves, args, folder, batch)
    dense = {k: v for k, v in curves.items() if not k.startswith("sparse-")}
    if dense:
        plot_curves(folder / "eigenoptions.png", dense, "four rooms n=36, stochastic: eigenoptions")
        print(f"plot: {folder / 'eigenoptions.png'}")
    write("eigenoptions", figures, targets, rows,
          ["run", "untrained success", "untrained steps/opt", "env steps", "compute s", "success", "steps/opt",
           "best steps/opt", "steps to target", "sparse: first goal", "sparse: 95%", "eigen raises min",
           "eigen raises mean", "eigen optimal mean", "eigen optimum reach min"])


if __name__ == "__main__":
    main()

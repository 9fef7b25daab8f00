"""Learning curves of TRPO and TRHPO against the exact optimum.

Each run is ``python -m learner.local`` in its own process (``--workers`` at a
time, one torch thread each); curves come from evaluations every few updates:
success rate and mean steps / optimal steps (BFS). The headline figures and the
targets are those of the policy as it acts (sampling gate and options); each
evaluation also runs the greedy policy (argmax of gate and options), reported
as ``greedy_*``. Runs:

    trpo-s<seed>, trhpo-s<seed>   n=16 stochastic, onehot, --total-steps (3M)
    trhpo-eta0-s<seed>            η=0: λ·Î without the gate's usage term
    trhpo-lam0-s0                 the ablation of both: λ=0, η=0
    trhpo-rgb-s0                  rgb observations (learning from the screen), keypoints encoder
    trpo-n36-s0, trhpo-n36-s0     n=36 stochastic, up to --n36-steps (30M), 1,024 envs and
                                  64k-step batches (N36_FLAGS); they stop at the target (80%
                                  success) and evaluate 256 episodes every 5 updates without
                                  the greedy policy: an episode that fails runs to the
                                  10,970-step limit (10 x 1,097 free cells), so evaluations cost more than training

    python -m bench.learning [--seeds 3] [--only trpo-s0,trhpo-s0] [--workers 2] [--extra=--gamma --extra=0.95]
    python -m bench.learning --reuse ...   # read back finished runs, resume unfinished ones
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from bench.report import RESULTS, target, write
from learner.curves import plot_curves
from learner.runs import option_usage, parsed, previous_run

ROOT = Path(__file__).resolve().parents[1]
MIN_USAGE = 0.05  # an option "in use" keeps at least a fifth of its fair share 1/k (k=4)
N36_SUCCESS = 0.8  # the n=36 target; those runs stop once they reach it
# n=36: a random walk rarely finds the goal, so a 4,096-step batch of 64 envs held almost no reward,
# every trust-region step followed noise and success fell. 1,024 envs × 64 steps per update, with
# β=0.01 to keep the options exploring, reach the target within a few updates; run on, success falls
# back while successful episodes get shorter, whatever γ, δ or β (docs/results.md, "Learning on n=36").
N36_FLAGS = ["--num-envs", "1024", "--batch-steps", "65536", "--entropy-weight", "0.01"]


def runs(args) -> dict[str, list[str]]:
    base = ["--mode", "stochastic", "--threads", "1"]
    n16 = base + ["--eval-every", "10", "--eval-greedy", *(args.extra or []), "--size", "16", "--obs", "onehot",
                  "--total-steps", str(args.total_steps)]
    n36 = base + ["--eval-every", "5", "--eval-episodes", "256", *(args.extra or []), *N36_FLAGS, "--size", "36",
                  "--obs", "onehot", "--total-steps", str(args.n36_steps), "--target-success", str(N36_SUCCESS)]
    out = {}
    for s in range(args.seeds):
        out[f"trpo-s{s}"] = n16 + ["--algo", "trpo", "--seed", str(s)]
        out[f"trhpo-s{s}"] = n16 + ["--algo", "trhpo", "--seed", str(s)]
    for s in range(args.seeds):
        out[f"trhpo-eta0-s{s}"] = n16 + ["--algo", "trhpo", "--usage-weight", "0", "--seed", str(s)]
    out["trhpo-lam0-s0"] = n16 + ["--algo", "trhpo", "--mi-weight", "0", "--usage-weight", "0", "--seed", "0"]
    # keypoints: the CNN is far too slow here, and keypoints meets the target (docs/results.md, "The policy's encoders")
    out["trhpo-rgb-s0"] = [a if a != "onehot" else "rgb" for a in n16] + ["--algo", "trhpo", "--seed", "0",
                                                                          "--encoder", "keypoints"]
    out["trpo-n36-s0"] = n36 + ["--algo", "trpo", "--seed", "0"]
    out["trhpo-n36-s0"] = n36 + ["--algo", "trhpo", "--seed", "0"]
    return out


def run_one(name: str, flags: list[str], folder: Path, reuse: bool = False) -> list[dict]:
    """Runs one learner.local; with ``reuse``, a finished run of the same config is read back and an
    unfinished one continues from its checkpoint (so a 30M-step run can span sessions)."""
    out = folder / name
    log = folder / f"{name}.log"
    found = previous_run(out, flags) if reuse else None
    if found == "finished":
        print(f"reuse {name}: {out / 'curve.json'}", flush=True)
        return json.loads((out / "curve.json").read_text())
    resume = ["--resume"] if found == "resumable" else []
    print(f"{'resume' if resume else 'start'} {name}: python -m learner.local {' '.join(flags + resume)}", flush=True)
    with open(log, "a" if resume else "w") as f:
        proc = subprocess.run([sys.executable, "-m", "learner.local", *flags, *resume, "--out", str(out)], cwd=ROOT,
                              stdout=f, stderr=subprocess.STDOUT)
    if proc.returncode != 0:
        raise RuntimeError(f"{name} failed (exit {proc.returncode}); see {log}")
    rows = json.loads((out / "curve.json").read_text())
    last = rows[-1]
    greedy = (f"; greedy success {last['greedy_success_rate']:.3f}, steps/opt {last['greedy_ratio_to_optimal']:.2f}"
              if "greedy_success_rate" in last else "")
    print(f"done  {name}: success {last['success_rate']:.3f}, steps/opt {last['ratio_to_optimal']:.2f}{greedy}",
          flush=True)
    return rows


def selected(plan: dict[str, list[str]], only: str | None, parser: argparse.ArgumentParser) -> dict[str, list[str]]:
    """The runs named in ``only`` (comma-separated), or all; an unknown name is a usage error."""
    if not only:
        return plan
    unknown = set(only.split(",")) - plan.keys()
    if unknown:
        parser.error(f"unknown run(s) {', '.join(sorted(unknown))}; known: {', '.join(plan)}")
    return {k: v for k, v in plan.items() if k in only.split(",")}


def run_all(plan: dict[str, list[str]], folder: Path, workers: int, reuse: bool) -> dict[str, list[dict]]:
    """Every run of ``plan`` under ``folder``, ``workers`` at a time: name -> curve."""
    folder.mkdir(parents=True, exist_ok=True)
    with ThreadPoolExecutor(workers) as pool:
        return dict(zip(plan, pool.map(lambda kv: run_one(kv[0], kv[1], folder, reuse), plan.items())))


def untrained(flags: list[str]) -> dict:
    """The run's policy before its first update, evaluated as the run evaluates: the baseline a
    target on n=36 must beat, since a random walk often finds the goal within its step limit."""
    import torch

    from learner.local import config_from
    from learner.trainer import Trainer

    torch.set_num_threads(1)
    return Trainer(config_from(parsed(flags))).evaluate()


def first_reaching(rows: list[dict], success: float, ratio: float | None) -> float:
    for r in rows:
        if r["success_rate"] >= success and (ratio is None or r["ratio_to_optimal"] <= ratio):
            return float(r["env_steps"])
    return float("inf")


def main() -> None:
    p = argparse.ArgumentParser(prog="python -m bench.learning", description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--total-steps", type=int, default=3_000_000)
    p.add_argument("--n36-steps", type=int, default=30_000_000)
    p.add_argument("--only", default=None, help="comma-separated run names")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--reuse", action="store_true",
                   help="read back finished runs under bench/results/learning whose config.json matches, and "
                        "resume unfinished ones from their checkpoints")
    p.add_argument("--extra", action="append", default=None, metavar="ARG",
                   help="one more learner.local argument for every run, repeatable: --extra=--gamma --extra=0.95")
    args = p.parse_args()
    plan = selected(runs(args), args.only, p)
    folder = RESULTS / "learning"
    curves = run_all(plan, folder, args.workers, args.reuse)
    figures, rows = {}, []
    for name, curve in curves.items():
        last = curve[-1]
        reach = first_reaching(curve, 0.95, 1.2) if "n36" not in name else first_reaching(curve, N36_SUCCESS, None)
        figures.update({f"{name}.final_success": last["success_rate"], f"{name}.final_ratio": last["ratio_to_optimal"],
                        f"{name}.steps_to_target": reach, f"{name}.final_mi": last.get("mi", 0.0),
                        f"{name}.final_usage_entropy": last.get("usage_entropy", 0.0)})
        nan = float("nan")
        if "greedy_success_rate" in last:
            greedy_rows = [{"env_steps": r["env_steps"], "success_rate": r["greedy_success_rate"],
                            "ratio_to_optimal": r["greedy_ratio_to_optimal"]} for r in curve]
            greedy_reach = (first_reaching(greedy_rows, 0.95, 1.2) if "n36" not in name
                            else first_reaching(greedy_rows, N36_SUCCESS, None))
            figures.update({f"{name}.greedy_final_success": last["greedy_success_rate"],
                            f"{name}.greedy_final_ratio": last["greedy_ratio_to_optimal"],
                            f"{name}.greedy_steps_to_target": greedy_reach})
        rows.append([name, last["env_steps"], last["success_rate"], last["ratio_to_optimal"], reach,
                     last.get("greedy_success_rate", nan), last.get("greedy_ratio_to_optimal", nan),
                     last.get("usage_entropy", 0.0)])
    for name in (n for n in curves if "n36" in n):
        before = untrained(plan[name])
        figures[f"{name}.untrained_success"] = before["success_rate"]
        figures[f"{name}.untrained_ratio"] = before["ratio_to_optimal"]
        print(f"{name}: untrained policy's success {before['success_rate']:.3f}, steps/opt "
              f"{before['ratio_to_optimal']:.2f}", flush=True)
    for name in (n for n in curves if n.startswith("trhpo")):
        usage = option_usage(folder / name)
        figures[f"{name}.min_option_usage"] = min(usage)
        print(f"{name}: option usage over the last 10 updates {' / '.join(f'{u:.3f}' for u in usage)}", flush=True)
    png = folder / "learning.png"
    plot_curves(png, curves, "four rooms, stochastic: TRPO vs TRHPO")
    print(f"plot: {png}")
    targets = []
    for s in range(args.seeds):
        if f"trhpo-s{s}" in curves:
            targets.append(target(f"trhpo-s{s}.steps_to_target", "<=", args.total_steps))
            # "with the default λ all k options stay in use" (and the default η)
            targets.append(target(f"trhpo-s{s}.min_option_usage", ">=", MIN_USAGE))
    if "trhpo-n36-s0" in curves:
        targets.append(target("trhpo-n36-s0.steps_to_target", "<=", 30_000_000))
    write("learning", figures, targets, rows,
          ["run", "env steps", "success", "steps/opt", "steps to target", "greedy success", "greedy steps/opt",
           "usage entropy"])


if __name__ == "__main__":
    main()

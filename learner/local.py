"""``python -m learner.local``: train TRPO or TRHPO in one process.

Writes to ``--out``: config.json, updates.jsonl (every update's figures:
surrogate gain, KL and line-search outcome of the gate and each option, Î,
Ĥ(O), Ĥ(O|X), option usage, value loss, entropies), curve.csv / curve.json
(one row per evaluation), curve.png and checkpoint.pt (atomic, after every
evaluation); ``--resume`` continues from that checkpoint. A run with
``--usage-task-below`` also saves switch.pt, the checkpoint at the evaluation
that switches it. ``--branch-from`` starts a new run from such a checkpoint with
other settings of what the switch brings (the ``*-after`` settings,
``learner.core.AFTER_SWITCH``):
none of its updates read them, so the branch trains what that command would
from the start, for the cost of the updates after the switch.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from plumbing import checkpoint
from plumbing.runtime import format_duration

from .cli import add_train_arguments, config_from, target_from
from .config import TrainConfig
from .curves import plot_curves, write_curve
from .stopping import Target, report
from .trainer import Trainer

SHOWN = ("mi", "usage_entropy", "gate.kl", "value_loss")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m learner.local", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_train_arguments(p)
    out = p.add_argument_group("output")
    out.add_argument("--out", type=Path, default=None, help="output folder (default runs/local-<algo>-<seed>)")
    start = out.add_mutually_exclusive_group()
    start.add_argument("--resume", action="store_true", help="continue from <out>/checkpoint.pt")
    start.add_argument("--branch-from", type=Path, default=None, metavar="CKPT",
                       help="start from another run's switch.pt, taken before its --usage-task-below switch; "
                            "this run may differ from it in the settings the switch brings in (--usage-after, "
                            "--mi-after, --gate-max-kl-after, --entropy-weight-after, --eigen-stop-after, "
                            "--eigen-start-after) and what --resume may change")
    return p


class Progress:
    """A one-line bar on a terminal, one line per update otherwise."""

    def __init__(self, total: int, stream=None):
        stream = stream or sys.stdout
        self.total, self.stream, self.start = total, stream, time.perf_counter()
        self.tty = stream.isatty()
        self.last_eval: dict = {}

    def show(self, stats: dict) -> None:
        done = stats["env_steps"] / self.total
        elapsed = max(time.perf_counter() - self.start, 1e-9)
        rate = stats["env_steps_run"] / elapsed
        bar = "#" * int(24 * min(done, 1)) + "-" * (24 - int(24 * min(done, 1)))
        ev = self.last_eval
        figures = " ".join(f"{k}={stats[k]:.3g}" for k in SHOWN if k in stats)
        evs = f"succ={ev['success_rate']:.2f} steps/opt={ev['ratio_to_optimal']:.2f} " if ev else ""
        if "greedy_success_rate" in ev:
            evs += f"greedy succ={ev['greedy_success_rate']:.2f} steps/opt={ev['greedy_ratio_to_optimal']:.2f} "
        eta = format_duration((self.total - stats["env_steps"]) / rate) if rate > 0 else "?"
        line = (f"[{bar}] {100 * done:5.1f}% {stats['env_steps']:,} steps {rate:,.0f}/s ETA<={eta} "
                f"upd {stats['update_index']} {evs}{figures}")
        self.stream.write(("\r" + line + " " * 4) if self.tty else line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")


def train(cfg: TrainConfig, out: Path, resume: bool = False, target: Target | None = None,
          stream=None, branch_from: Path | None = None) -> Trainer:
    """Train until ``target`` is reached (both bounds over two evaluations) or the step budget is spent.

    The curve starts with the untrained policy's evaluation (update 0), so every report can show it
    beside the final one. When to evaluate, stop and save is the Learner's (learner/core.py), as in
    the service."""
    stream = stream or sys.stdout
    target = target or Target()
    if cfg.eigenoptions == "learned" and cfg.spectral_weights is None:
        raise ValueError("eigenoptions=learned in one process reads its eigenfunctions from --spectral-weights "
                         "(a spectral worker's weights.bin); only the learner service follows weights/spectral")
    trainer = Trainer(cfg)
    ckpt = out / "checkpoint.pt"
    if resume:
        if not ckpt.exists():
            raise FileNotFoundError(f"--resume: no checkpoint at {ckpt}")
        trainer.load_state_dict(checkpoint.load(ckpt))
        print(f"resumed from {ckpt} at update {trainer.updates}, {trainer.env_steps:,} env steps", file=stream)
    out.mkdir(parents=True, exist_ok=True)
    if branch_from is not None:
        _branch(trainer, Path(branch_from), out)
        print(f"branched from {branch_from} at update {trainer.updates}, {trainer.env_steps:,} env steps",
              file=stream)
    (out / "config.json").write_text(json.dumps(cfg.to_dict(), indent=1) + "\n")
    learner = trainer.learner
    if not learner.curve:
        learner.start()
        write_curve(out, learner.curve)
    progress = Progress(cfg.total_steps, stream)
    progress.last_eval = learner.curve[-1]
    start_steps = learner.env_steps
    if resume:
        _keep_first_lines(out / "updates.jsonl", learner.updates)
    per_update = open(out / "updates.jsonl", "a" if resume or branch_from is not None else "w")
    while not learner.finished(target):
        switched = learner.usage_freed
        stats = trainer.train_update()
        per_update.write(json.dumps({k: v for k, v in stats.items() if math.isfinite(v)}) + "\n")
        per_update.flush()  # a run stopped by a signal keeps every update it finished
        stats["env_steps_run"] = learner.env_steps - start_steps
        row = learner.after_update(stats)
        if row is not None:
            progress.last_eval = row
            write_curve(out, learner.curve)
            if learner.usage_freed and not switched:  # where a --branch-from run starts
                checkpoint.save(out / "switch.pt", trainer.state_dict())
        if learner.checkpoint_due() or learner.finished(target):
            checkpoint.save(ckpt, trainer.state_dict())
        progress.show(stats)
    progress.close()
    per_update.close()
    plot_curves(out / "curve.png", {cfg.algo: learner.curve},
                f"{cfg.algo} on {cfg.layout} n={cfg.size} {cfg.mode} ({cfg.obs})")
    return trainer


def _branch(trainer: Trainer, ckpt: Path, out: Path) -> None:
    """Load ``ckpt`` as the branch's start; its run's first update lines and a note of the branch go to
    ``out``, so the new folder reads as the whole run."""
    if not ckpt.exists():
        raise FileNotFoundError(f"--branch-from: no checkpoint at {ckpt}")
    if ckpt.resolve().parent == out.resolve():
        raise ValueError(f"--branch-from: {ckpt} is in --out itself; use --resume to continue a run")
    trainer.load_state_dict(checkpoint.load(ckpt), branch=True)
    parent = ckpt.parent / "updates.jsonl"
    lines = parent.read_text().splitlines(keepends=True)[:trainer.updates] if parent.exists() else []
    if len(lines) < trainer.updates:
        raise FileNotFoundError(f"--branch-from: {parent} lacks the first {trainer.updates} updates")
    (out / "updates.jsonl").write_text("".join(lines))
    (out / "branch.json").write_text(json.dumps({"from": str(ckpt), "update": trainer.updates,
                                                 "env_steps": trainer.env_steps}) + "\n")


def _keep_first_lines(path: Path, n: int) -> None:
    """updates.jsonl has one line per update; a run stopped between two checkpoints wrote lines for
    updates that the resumed run does again, so only the checkpoint's first ``n`` are kept."""
    if path.exists():
        lines = path.read_text().splitlines(keepends=True)
        if len(lines) > n:
            path.write_text("".join(lines[:n]))


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = config_from(args)
        target = target_from(args)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = args.out or Path("runs") / f"local-{cfg.algo}-{cfg.seed}"
    t0 = time.perf_counter()
    try:
        trainer = train(cfg, out, args.resume, target, branch_from=args.branch_from)
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    final = trainer.curve[-1] if trainer.curve else {}
    print(json.dumps({"out": str(out), "updates": trainer.updates, "env_steps": trainer.env_steps,
                      "wall_s": round(time.perf_counter() - t0, 1), "target": target.describe(),
                      "target_reached": target.reached(trainer.curve),
                      **report(trainer.curve),
                      **{k: final[k] for k in ("success_rate", "ratio_to_optimal", "greedy_success_rate",
                                               "greedy_ratio_to_optimal", "mi", "usage_entropy") if k in final},
                      "acting_s": round(trainer.timers.acting, 2), "updating_s": round(trainer.timers.updating, 2)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``python -m learner.local``: train TRPO or TRHPO in one process.

Writes to ``--out``: config.json, updates.jsonl (every update's figures:
surrogate gain, KL and line-search outcome of the gate and each option, Î,
Ĥ(O), Ĥ(O|X), option usage, value loss, entropies), curve.csv / curve.json
(one row per evaluation), curve.png and checkpoint.pt (atomic, after every
evaluation); ``--resume`` continues from that checkpoint.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from actors.fourrooms import LAYOUTS, MODES, OBS_KINDS

from . import checkpoint
from .config import ALGOS, KL_BOUNDS, TrainConfig
from .curves import plot_curves, write_curve
from .trainer import Trainer

SHOWN = ("mi", "usage_entropy", "gate.kl", "value_loss")


def build_parser() -> argparse.ArgumentParser:
    d = TrainConfig()
    p = argparse.ArgumentParser(prog="python -m learner.local", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    env = p.add_argument_group("environment")
    env.add_argument("--size", type=int, default=d.size)
    env.add_argument("--mode", choices=MODES, default=d.mode)
    env.add_argument("--obs", choices=OBS_KINDS, default=d.obs)
    env.add_argument("--layout", choices=LAYOUTS, default=d.layout)
    env.add_argument("--max-steps", type=int, default=d.max_steps, help="episode step limit (default 10 x free cells)")
    alg = p.add_argument_group("algorithm")
    alg.add_argument("--algo", choices=ALGOS, default=d.algo)
    alg.add_argument("--options", type=int, default=d.options, help="k, number of options (TRHPO)")
    alg.add_argument("--option-duration", type=int, default=d.option_duration, help="tau, steps between gate decisions")
    alg.add_argument("--mi-weight", type=float, default=d.mi_weight, help="lambda, weight of the mutual information")
    alg.add_argument("--usage-weight", type=float, default=d.usage_weight,
                     help="eta, weight of KL(uniform || gate's mean option choice) subtracted from the gate's objective")
    alg.add_argument("--entropy-weight", type=float, default=d.entropy_weight,
                     help="beta, weight of the options' action entropy in their surrogates")
    alg.add_argument("--mi-over", choices=["state_action", "state"], default=d.mi_over,
                     help="X of the mutual information: (s, a) as in the thesis, or s alone (the gate's I(O; S))")
    alg.add_argument("--max-kl", type=float, default=d.max_kl, help="delta, KL bound of each option / TRPO's policy")
    alg.add_argument("--gate-max-kl", type=float, default=d.gate_max_kl, help="delta_g (default: --max-kl)")
    alg.add_argument("--kl-bound", choices=KL_BOUNDS, default=d.kl_bound)
    alg.add_argument("--gamma", type=float, default=d.gamma)
    alg.add_argument("--gae-lambda", type=float, default=d.gae_lambda)
    alg.add_argument("--damping", type=float, default=d.damping)
    alg.add_argument("--damped-step", action=argparse.BooleanOptionalAction, default=d.damped_step,
                     help="step length from the damped curvature s^T(F + damping I)s, as baselines' TRPO; "
                          "--no-damped-step: from s^T F s, the whole trust region")
    alg.add_argument("--fisher-subsample", type=int, default=d.fisher_subsample,
                     help="Fisher-vector products use every n-th sample")
    alg.add_argument("--value-lr", type=float, default=d.value_lr)
    alg.add_argument("--value-epochs", type=int, default=d.value_epochs)
    alg.add_argument("--hidden", type=int, nargs="+", default=list(d.hidden))
    alg.add_argument("--encoder", choices=("mlp", "cnn", "keypoints"), default=d.encoder,
                     help="observation encoder (default: mlp for coords, keypoints for onehot and rgb); keypoints "
                          "gives the MLP the positions of learned detectors (protocol/keypoints.py); mlp on onehot "
                          "flattens the planes; cnn on onehot reads them as a 2-channel image")
    run = p.add_argument_group("run")
    run.add_argument("--num-envs", type=int, default=d.num_envs)
    run.add_argument("--batch-steps", type=int, default=d.batch_steps, help="env steps per update")
    run.add_argument("--total-steps", type=int, default=d.total_steps)
    run.add_argument("--eval-every", type=int, default=d.eval_every, help="updates between evaluations")
    run.add_argument("--eval-episodes", type=int, default=d.eval_episodes)
    run.add_argument("--eval-greedy", action="store_true",
                     help="also evaluate the greedy policy (argmax of gate and options): greedy_* figures")
    run.add_argument("--seed", type=int, default=d.seed)
    run.add_argument("--threads", type=int, default=d.threads, help="torch threads")
    run.add_argument("--out", type=Path, default=None, help="output folder (default runs/local-<algo>-<seed>)")
    run.add_argument("--resume", action="store_true", help="continue from <out>/checkpoint.pt")
    run.add_argument("--target-success", type=float, default=None, help="stop once evaluation reaches this success rate")
    return p


def config_from(args: argparse.Namespace) -> TrainConfig:
    names = TrainConfig.__dataclass_fields__
    values = {k: v for k, v in vars(args).items() if k in names}
    values["hidden"] = tuple(values["hidden"])
    return TrainConfig(**values)


class Progress:
    """A one-line bar on a terminal, one line per update otherwise."""

    def __init__(self, total: int, stream=None):
        stream = stream or sys.stdout
        self.total, self.stream, self.start = total, stream, time.perf_counter()
        self.tty = stream.isatty()
        self.last_eval: dict = {}

    def show(self, stats: dict) -> None:
        done = stats["env_steps"] / self.total
        rate = stats["env_steps_run"] / max(time.perf_counter() - self.start, 1e-9)
        bar = "#" * int(24 * min(done, 1)) + "-" * (24 - int(24 * min(done, 1)))
        ev = self.last_eval
        figures = " ".join(f"{k}={stats[k]:.3g}" for k in SHOWN if k in stats)
        evs = f"succ={ev['success_rate']:.2f} steps/opt={ev['ratio_to_optimal']:.2f} " if ev else ""
        if "greedy_success_rate" in ev:
            evs += f"greedy succ={ev['greedy_success_rate']:.2f} steps/opt={ev['greedy_ratio_to_optimal']:.2f} "
        line = (f"[{bar}] {100 * done:5.1f}% {stats['env_steps']:,} steps {rate:,.0f}/s "
                f"upd {stats['update_index']} {evs}{figures}")
        self.stream.write(("\r" + line + " " * 4) if self.tty else line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")


def train(cfg: TrainConfig, out: Path, resume: bool = False, target_success: float | None = None,
          stream=None) -> Trainer:
    stream = stream or sys.stdout
    trainer = Trainer(cfg)
    ckpt = out / "checkpoint.pt"
    if resume:
        if not ckpt.exists():
            raise FileNotFoundError(f"--resume: no checkpoint at {ckpt}")
        trainer.load_state_dict(checkpoint.load(ckpt))
        print(f"resumed from {ckpt} at update {trainer.updates}, {trainer.env_steps:,} env steps", file=stream)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(cfg.to_dict(), indent=1) + "\n")
    progress = Progress(cfg.total_steps, stream)
    start_steps = trainer.env_steps
    if resume:
        _keep_first_lines(out / "updates.jsonl", trainer.updates)
    per_update = open(out / "updates.jsonl", "a" if resume else "w")
    while trainer.env_steps + cfg.batch_steps <= cfg.total_steps:
        stats = trainer.train_update()
        per_update.write(json.dumps({k: v for k, v in stats.items() if math.isfinite(v)}) + "\n")
        stats["env_steps_run"] = trainer.env_steps - start_steps
        last = trainer.env_steps + cfg.batch_steps > cfg.total_steps
        if trainer.updates % cfg.eval_every == 0 or last:
            row = {"update": trainer.updates, "env_steps": trainer.env_steps, **trainer.evaluate(),
                   **{k: stats[k] for k in ("mi", "h_o", "h_o_given_x", "usage_entropy", "value_loss",
                                            "kl_hier", "kl_hier_bound", "train_success") if k in stats}}
            trainer.curve.append(row)
            progress.last_eval = row
            write_curve(out, trainer.curve)
            checkpoint.save(ckpt, trainer.state_dict())
            if target_success is not None and row["success_rate"] >= target_success:
                progress.show(stats)
                break
        progress.show(stats)
    progress.close()
    per_update.close()
    if trainer.curve:
        plot_curves(out / "curve.png", {cfg.algo: trainer.curve},
                    f"{cfg.algo} on {cfg.layout} n={cfg.size} {cfg.mode} ({cfg.obs})")
    return trainer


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
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = args.out or Path("runs") / f"local-{cfg.algo}-{cfg.seed}"
    try:
        trainer = train(cfg, out, args.resume, args.target_success)
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    final = trainer.curve[-1] if trainer.curve else {}
    print(json.dumps({"out": str(out), "updates": trainer.updates, "env_steps": trainer.env_steps,
                      **{k: final[k] for k in ("success_rate", "ratio_to_optimal", "greedy_success_rate",
                                               "greedy_ratio_to_optimal", "mi", "usage_entropy") if k in final},
                      "acting_s": round(trainer.timers.acting, 2), "updating_s": round(trainer.timers.updating, 2)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

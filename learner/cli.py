"""The training flags both trainers take, declared once from :class:`TrainConfig`.

``python -m learner.local`` and ``python -m learner`` build their parsers
from :func:`add_train_arguments`, so every training setting has one flag, one
default (the dataclass field's) and one check (``TrainConfig.__post_init__``).
"""

from __future__ import annotations

import argparse

from actors.fourrooms import LAYOUTS, MODES, OBS_KINDS

from .config import ALGOS, KL_BOUNDS, TrainConfig
from .stopping import Target


def add_train_arguments(p: argparse.ArgumentParser, *, threads_help: str | None = None) -> None:
    d = TrainConfig()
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
                     help="eta, weight of KL(uniform || gate's mean option choice) subtracted from the gate's "
                          "objective")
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
                          "gives the MLP the positions of learned detectors (nets/keypoints.py); mlp on onehot "
                          "flattens the planes; cnn on onehot reads them as a 2-channel image")
    run = p.add_argument_group("training run")
    run.add_argument("--num-envs", type=int, default=d.num_envs)
    run.add_argument("--batch-steps", type=int, default=d.batch_steps, help="env steps per update")
    run.add_argument("--total-steps", type=int, default=d.total_steps, help="the step budget: stop after this many")
    run.add_argument("--eval-every", type=int, default=d.eval_every, help="updates between evaluations")
    run.add_argument("--eval-episodes", type=int, default=d.eval_episodes)
    run.add_argument("--eval-greedy", action="store_true",
                     help="also evaluate the greedy policy (argmax of gate and options): greedy_* figures")
    run.add_argument("--seed", type=int, default=d.seed)
    run.add_argument("--threads", type=int, default=d.threads, help=threads_help or "torch threads")
    stop = p.add_argument_group("stop rule (both bounds, over two consecutive evaluations)")
    stop.add_argument("--target-success", type=float, default=None,
                      help="stop once evaluation success reaches this (and --target-ratio holds)")
    stop.add_argument("--target-ratio", type=float, default=None,
                      help="stop once mean steps / optimal steps is at most this (and --target-success holds)")


def config_from(args: argparse.Namespace, **overrides) -> TrainConfig:
    """The TrainConfig the parsed flags give; ValueError naming any bad setting."""
    names = TrainConfig.__dataclass_fields__
    values = {k: v for k, v in vars(args).items() if k in names}
    values["hidden"] = tuple(values["hidden"])
    return TrainConfig(**{**values, **overrides})


def target_from(args: argparse.Namespace) -> Target:
    return Target(args.target_success, args.target_ratio)

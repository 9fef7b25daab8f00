"""``python -m learner.diagnose CHECKPOINT``: where a trained policy loses steps.

Over random (agent, goal) pairs of the checkpoint's room it reports, by BFS
distance to the goal:

- P(optimal): the probability that the next action shortens the path, with
  the option drawn from the gate at that state (what a fresh decision gives);
- best option: the same for the option that is best at that state, so the gap
  between the two columns is what the choice of option costs;
- the gate's largest probability and its entropy;

and, per option, its share of the gate and its mean action distribution. An
option that prefers one or two directions everywhere is a "compass" option:
with τ steps per decision it cannot stop at a goal that it passes.

With ``--traps N`` it also runs N evaluation episodes as ``learner.evaluate``
does (the policy as it acts) and reports where the steps above the optimum
go: the share of them that the longest episodes carry, and for each episode
that ran to the step limit the cells it kept to and the options that acted
over its last ``TRAP_WINDOW`` steps (an agent held against a wall by an
option, or sent back and forth between two options' ends).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from actors.fourrooms import make_layout
from actors.fourrooms.graph import ACTION_DELTAS, distances
from actors.fourrooms.observe import Observer, observation_space
from nets.policy import build_model
from plumbing import checkpoint

from .config import TrainConfig
from .core import load_model_state, spec_for
from .evaluate import evaluate

TRAP_WINDOW = 300  # steps at the end of an unfinished episode that the trap report describes
BUCKETS = ((1, 2), (2, 4), (4, 8), (8, 16), (16, 32), (32, 64), (64, 10**9))
ACTIONS = ("up", "down", "left", "right")


def optimal_actions(room, agent_ids: np.ndarray, goal_ids: np.ndarray) -> np.ndarray:
    """(B, 4) bool: which actions shorten the BFS distance from each agent cell to its goal cell (cell ids)."""
    dist = distances(room)
    n, free = room.size, room.free_flat
    index = np.full(n * n, -1, dtype=np.int64)
    index[free] = np.arange(free.size)
    here = free[agent_ids]
    out = np.zeros((agent_ids.size, len(ACTION_DELTAS)), dtype=bool)
    for a, (dr, dc) in enumerate(ACTION_DELTAS):
        nxt = here + dr * n + dc
        nxt = np.where(room.walls.ravel()[nxt], here, nxt)
        out[:, a] = dist[index[nxt], goal_ids] < dist[agent_ids, goal_ids]
    return out


def _restore(state: dict):
    cfg = TrainConfig(**{**state["config"], "hidden": tuple(state["config"]["hidden"])})
    room = make_layout(cfg.layout, cfg.size)
    model = build_model(spec_for(cfg, observation_space(cfg.obs, room, 1).shape, room.size))
    load_model_state(model, state["model"])
    return cfg, room, model


def _by_count(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct values and their counts, most frequent first."""
    distinct, counts = np.unique(values, return_counts=True)
    order = np.argsort(-counts, kind="stable")
    return distinct[order], counts[order]


def traps(state: dict, episodes: int = 1024, seed: int = 0, shown: int = 5) -> dict:
    """Where an evaluation's steps above the optimum go (module doc); ``shown``: unfinished episodes described."""
    cfg, room, model = _restore(state)
    trace: dict = {}
    result = evaluate(model, cfg.world.env_options, episodes, cfg.option_duration, seed, trace=trace)
    excess = trace["length"] - trace["optimal"]
    order = np.argsort(-excess, kind="stable")
    total = max(int(excess.sum()), 1)
    unfinished = np.flatnonzero(~trace["success"])
    described = []
    for e in unfinished[:shown]:
        end = int(trace["length"][e])
        window = slice(max(end - TRAP_WINDOW, 0), end)
        cells, opts = trace["agent"][window, e], trace["option"][window, e]
        top_cells, counts = _by_count(cells)
        top_opts, opt_counts = _by_count(opts)
        described.append({
            "episode": int(e), "steps": end,
            "cells": [[*map(int, divmod(int(c), room.size)), int(k)] for c, k in zip(top_cells[:4], counts[:4])],
            "distinct_cells": int(top_cells.size),
            "options": {int(o): float(k / opts.size) for o, k in zip(top_opts, opt_counts)}})
    return {"episodes": episodes, "seed": seed, "success_rate": result["success_rate"],
            "ratio_to_optimal": result["ratio_to_optimal"], "unfinished": int(unfinished.size),
            "over_3x": int((trace["length"] > 3 * trace["optimal"]).sum()),
            "excess_share_of_longest": {str(q): float(excess[order[:q]].sum() / total) for q in (1, 5, 10, 50)},
            "trapped": described}


def diagnose(state: dict, pairs: int = 20000, seed: int = 0) -> dict:
    cfg, room, model = _restore(state)
    rng = np.random.default_rng(seed)
    ids = rng.integers(room.num_free, size=(pairs, 2))
    ids = ids[ids[:, 0] != ids[:, 1]]
    agent, goal = ids[:, 0], ids[:, 1]
    best = optimal_actions(room, agent, goal)
    x = model.preprocess(Observer(cfg.obs, room)(room.free_flat[agent], room.free_flat[goal][:, None]))
    with torch.no_grad():
        gate = model.gate_logp(x).exp().double().numpy()  # (B, k)
        acts = model.option_logp(x).exp().double().numpy()  # (B, k, A)
    p_opt = (acts * best[:, None, :]).sum(-1)  # (B, k)
    drawn, best_option = (gate * p_opt).sum(-1), p_opt.max(-1)
    gate_entropy = -(gate * np.log(np.clip(gate, 1e-12, None))).sum(-1)
    d = distances(room)[agent, goal]
    rows = []
    for lo, hi in BUCKETS:
        s = (d >= lo) & (d < hi)
        if s.any():
            rows.append({"distance": [lo, hi], "pairs": int(s.sum()), "p_optimal": float(drawn[s].mean()),
                         "p_optimal_best_option": float(best_option[s].mean()),
                         "gate_max": float(gate[s].max(-1).mean()), "gate_entropy": float(gate_entropy[s].mean())})
    options = [{"option": o, "gate_share": float(gate[:, o].mean()),
                "actions": dict(zip(ACTIONS, map(float, acts[:, o].mean(0))))} for o in range(gate.shape[1])]
    return {"pairs": int(agent.size), "p_optimal": float(drawn.mean()),
            "p_optimal_best_option": float(best_option.mean()), "by_distance": rows, "options": options}


def print_report(r: dict) -> None:
    print(f"{r['pairs']} (agent, goal) pairs: P(optimal) {r['p_optimal']:.3f}, "
          f"with the best option {r['p_optimal_best_option']:.3f}")
    print(f"{'distance':>10} {'pairs':>6} {'P(opt)':>7} {'best o':>7} {'gate max':>8} {'gate H':>7}")
    for row in r["by_distance"]:
        lo, hi = row["distance"]
        print(f"{f'[{lo},{hi})' if hi < 10**9 else f'>={lo}':>10} {row['pairs']:>6} {row['p_optimal']:>7.3f} "
              f"{row['p_optimal_best_option']:>7.3f} {row['gate_max']:>8.3f} {row['gate_entropy']:>7.3f}")
    print("option  gate share  " + "  ".join(f"{a:>5}" for a in ACTIONS))
    for o in r["options"]:
        print(f"{o['option']:>6}  {o['gate_share']:>10.3f}  " + "  ".join(f"{v:>5.3f}" for v in o["actions"].values()))


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="python -m learner.diagnose", description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint", type=Path, help="a checkpoint.pt of python -m learner.local")
    p.add_argument("--pairs", type=int, default=20000, help="random (agent, goal) pairs to score")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--traps", type=int, default=0, metavar="N",
                   help="also run N evaluation episodes and report where their steps above the optimum go "
                        "(0: not)")
    p.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = p.parse_args(argv)
    if not args.checkpoint.is_file():
        p.error(f"no checkpoint at {args.checkpoint}")
    if args.traps < 0:
        p.error(f"--traps must be >= 0, got {args.traps}")
    state = checkpoint.load(args.checkpoint)
    report = diagnose(state, args.pairs, args.seed)
    print_report(report)
    if args.traps:
        report["traps"] = traps(state, args.traps, args.seed)
        print_traps(report["traps"])
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))


def print_traps(r: dict) -> None:
    print(f"{r['episodes']} episodes (seed {r['seed']}): success {r['success_rate']:.3f}, steps/optimal "
          f"{r['ratio_to_optimal']:.3f}, {r['over_3x']} over 3x their optimum, {r['unfinished']} unfinished")
    print("share of the steps above the optimum in the longest episodes: "
          + ", ".join(f"{q}: {v:.2f}" for q, v in r["excess_share_of_longest"].items()))
    for t in r["trapped"]:
        cells = ", ".join(f"({row},{col}) x{k}" for row, col, k in t["cells"])
        opts = ", ".join(f"{o}: {v:.2f}" for o, v in t["options"].items())
        print(f"  episode {t['episode']}: its last {TRAP_WINDOW} steps on {t['distinct_cells']} cells, most {cells}; "
              f"options {opts}")


if __name__ == "__main__":
    main()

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
from .core import spec_for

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


def diagnose(state: dict, pairs: int = 20000, seed: int = 0) -> dict:
    cfg = TrainConfig(**{**state["config"], "hidden": tuple(state["config"]["hidden"])})
    room = make_layout(cfg.layout, cfg.size)
    model = build_model(spec_for(cfg, observation_space(cfg.obs, room, 1).shape, room.size))
    model.load_state_dict(state["model"])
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
    p.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = p.parse_args(argv)
    if not args.checkpoint.is_file():
        p.error(f"no checkpoint at {args.checkpoint}")
    report = diagnose(checkpoint.load(args.checkpoint), args.pairs, args.seed)
    print_report(report)
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()

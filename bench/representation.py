"""What the policy's inputs let a small network represent: the optimal n=36 policy, learned supervised.

An MLP of the policy's shape (tanh layers, ``--hidden``) maps the features of an (agent cell, goal cell) pair
to 4 action logits and is trained by Adam to put its probability on the optimal actions (those that shorten
the BFS distance to the goal; the loss is −log of their total probability), on uniform random pairs of the
deterministic room. No RL: this isolates what the features and the width can express. Features:

    xy      the agent's and the goal's (row, col), scaled to [-1, 1] (what the keypoints encoder recovers)
    phi<m>  the same plus φ_1..φ_m of the combinatorial Laplacian at both cells, each scaled to unit variance
            (learner/eigenoptions.py ``exact_table``; ``--eigen-uses inputs`` in the learner)

It reports the share of held-out pairs whose argmax action is optimal, and the policy as it acts (actions
sampled) on 2,000 held-out pairs for up to 4,000 steps: success and steps over the optimal steps.

    python -m bench.representation                                   # (64, 64) and (128, 128), xy and phi2
    python -m bench.representation --hidden 64,64 --features xy,phi2,phi4 --iterations 6000
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from actors.fourrooms import make_layout
from actors.fourrooms.graph import distances
from bench.report import target, write
from learner.eigenoptions import _moves, exact_table

WALK_PAIRS, WALK_STEPS, BATCH = 2000, 4000, 4096


def features(room, kind: str) -> torch.Tensor:
    """(C, f) per free cell: scaled (row, col), then φ_1..φ_m for ``phi<m>``."""
    n, free = room.size, room.free_flat
    out = [np.stack([free // n, free % n], 1) / (n - 1) * 2 - 1]
    if kind.startswith("phi"):
        out.append(exact_table(room, int(kind[3:]))[free])
    elif kind != "xy":
        raise ValueError(f"features must be xy or phi<m>, got {kind!r}")
    return torch.tensor(np.concatenate(out, 1), dtype=torch.float32)


def run_one(room, kind: str, hidden: tuple[int, ...], iterations: int, seed: int) -> dict:
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    dist = distances(room).astype(np.int64)
    nxt = room.cell_id[_moves(room)]  # (C, 4) the cell id each action leads to
    f = features(room, kind)
    layers, width = [], 2 * f.shape[1]
    for h in hidden:
        layers += [torch.nn.Linear(width, h), torch.nn.Tanh()]
        width = h
    net = torch.nn.Sequential(*layers, torch.nn.Linear(width, 4))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)

    def pairs(count):
        s, g = rng.integers(room.num_free, size=(2, count))
        keep = s != g
        s, g = s[keep], g[keep]
        return s, g, dist[nxt[s], g[:, None]] < dist[s, g][:, None]  # (B, 4) the optimal actions

    t0 = time.perf_counter()
    for _ in range(iterations):
        s, g, good = pairs(BATCH)
        logp = torch.log_softmax(net(torch.cat([f[s], f[g]], 1)), 1)
        loss = -torch.logsumexp(logp.masked_fill(~torch.from_numpy(good), -torch.inf), 1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    train_s = time.perf_counter() - t0
    with torch.no_grad():
        s, g, good = pairs(20_000)
        accuracy = float(good[np.arange(len(s)), net(torch.cat([f[s], f[g]], 1)).argmax(1).numpy()].mean())
        s, g = s[:WALK_PAIRS], g[:WALK_PAIRS]
        at, steps, done = s.copy(), np.zeros(len(s)), s == g
        for _ in range(WALK_STEPS):
            probs = torch.softmax(net(torch.cat([f[at], f[g]], 1)), 1)
            act = torch.multinomial(probs, 1, generator=torch.Generator().manual_seed(int(steps.sum())))[:, 0]
            at = np.where(done, at, nxt[at, act.numpy()])
            steps += ~done
            done |= at == g
            if done.all():
                break
    return {"loss": loss.item(), "accuracy": accuracy, "success": float(done.mean()),
            "ratio": float(steps[done].sum() / dist[s, g][done].sum()), "train_s": train_s}


def main() -> None:
    p = argparse.ArgumentParser(prog="python -m bench.representation", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", type=int, default=36)
    p.add_argument("--hidden", default="64,64;128,128", help="semicolon-separated widths, e.g. '64,64;128,128'")
    p.add_argument("--features", default="xy,phi2", help="comma-separated, of xy and phi<m>")
    p.add_argument("--iterations", type=int, default=6000)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    torch.set_num_threads(1)
    room = make_layout("thesis", args.size)
    figures, rows = {}, []
    for hidden in [tuple(int(h) for h in part.split(",")) for part in args.hidden.split(";")]:
        for kind in args.features.split(","):
            r = run_one(room, kind, hidden, args.iterations, args.seed)
            name = f"{kind}.h{'x'.join(map(str, hidden))}"
            figures.update({f"{name}.{k}": v for k, v in r.items()})
            rows.append([name, r["accuracy"], r["success"], r["ratio"], r["train_s"]])
            print(f"{name}: argmax optimal {r['accuracy']:.3f}, acting: success {r['success']:.3f} at "
                  f"{r['ratio']:.2f}x optimal ({r['train_s']:.0f} s)", flush=True)
    small = "x".join(args.hidden.split(";")[0].split(","))
    targets = []
    if f"phi2.h{small}.ratio" in figures and f"xy.h{small}.ratio" in figures:
        figures[f"h{small}.phi2_over_xy_ratio"] = figures[f"phi2.h{small}.ratio"] / figures[f"xy.h{small}.ratio"]
        targets.append(target(f"phi2.h{small}.ratio", "<=", 1.5))  # the 1.5x, within reach of the inputs
    write("representation", figures, targets, rows,
          ["features.hidden", "argmax optimal", "acting success", "acting steps/opt", "train s"])


if __name__ == "__main__":
    main()

"""Proto-value functions: LSPI on state bases of the four rooms (Mahadevan's PVFs, the thesis' figure).

The thesis ("Proto-Value Functions and Spectral Clustering") takes the n=16
room with a fixed start and an absorbing goal, approximates V* by LSPI on the
5 smoothest eigenvectors of L_sym and on the full basis, and notes that 5
eigenvectors leave the greedy policy with absorbing states other than the
goal. This module reproduces that and measures it for several bases.

**The task** (``GoalTask``). The deterministic room: actions up, down, left,
right, a move into a wall stays put; reward 1 on entering the goal, which is
absorbing (terminal: its value is 0 and it gets no features); discount γ. The
start and goal default to the environment's deterministic ones, the first
free cell (top-left) and the last (bottom-right). V* and Q* come from value
iteration on the model (``value_iteration``); on this room V*(s) = γ^(d(s)-1)
with d the BFS distance to the goal, which the tests check.

**Features.** A basis of state functions F (cells × k) gives the state-action
features φ(s, a) = F(s) ⊗ e_a, so Q̂(s, a) = F(s) w_a. F is first restricted
to the non-goal cells and orthonormalised there (SVD; directions whose
singular value is below 1e-10 of the largest are dropped and the rank is
reported). That changes no result, since LSTD's fixed point depends only on
the span, but it keeps the solves well conditioned.

**LSPI** (``lspi``): LSTD-Q evaluates the current policy from a set of
transitions (s, a, r, s', terminal) with weights: A = Σ c φ(s,a)(φ(s,a) −
γ(1−t) φ(s', π(s')))ᵀ, b = Σ c φ(s,a) r, w = A⁺b (least squares); the policy
is then made greedy in Q̂, starting from w = 0 (every cell "up"). An action
replaces the current one only when its Q̂ is higher by more than 1e-9: Q*
has ties wherever two moves are equally short, and without the margin
round-off flips between them forever. It stops when the policy is stable, when it
comes back to a policy it had before (LSPI with a small basis can cycle; the
last iterate is reported) or after ``max_iterations``.

- *Exact* (``model_transitions``): every non-goal (state, action) once, from
  the room's model: LSTD-Q with the uniform state-action weighting.
- *Sampled* (``random_walk_transitions``): the batched environment
  (``FourRoomsVectorEnv``, deterministic mode) under uniformly random actions,
  as the actors step it; repeated transitions are merged into counts, so the
  weighting is the walk's visitation.

**Bases** (``BASES``):

- ``lsym``: eigenvectors of L_sym = I − D^-1/2 W D^-1/2, smoothest first (the thesis' basis);
- ``comb``: eigenvectors of the combinatorial L = D − W, the ones the spectral network learns;
- ``learned``: the outputs of a spectral network that learns L (uniform states, as the spectral
  worker), in order (its first is the constant); ``learned_lsym``: one that learns L_sym (states
  drawn by degree; its outputs times √d, ``learned_basis.py``). From a spectral worker's
  ``weights.bin`` frame or ``checkpoint.pt`` (``--learned``, for the basis of its Laplacian), the
  running worker's ``weights/spectral/now`` asked once (``--live``), or networks trained here on
  the room's exact graph, one per ``--learn-k`` (default 20, 64 and every non-goal cell), a size
  using the first outputs of the narrowest network that has them. A network wider than a size
  serves it better after the Ritz step: the error of a learned span sits in its last directions,
  which the step orders last, so size 50 is served by 64 outputs. ``learned_ritz`` and
  ``learned_lsym_ritz``: the same networks' outputs after the Rayleigh–Ritz step on the room's
  exact graph (ritz.py; uniform state weights for L, the degree for L_sym), each network on its
  own, so a size takes the first Ritz vectors of that network's span, ordered by Ritz value,
  rather than its first outputs, which may mix eigenvectors of near-equal eigenvalues. Trained
  here: the thesis method, full batch (every state and edge once an iteration), onehot agent
  planes read flat, the thesis-step settings that worked at d=50 (docs/results.md, "Spectral
  defaults"), seeded; each network is saved under ``--out`` (or ``--learn-dir``) and read back,
  not retrained, by a later run with the same settings;
- ``ggk``: geodesic Gaussian kernels (Sugiyama et al., 2008), K(s, c) = exp(−d(s, c)² / 2σ²) over
  the BFS distance d. Centres by farthest-point sampling on d, from the graph's centre (the cell
  of smallest eccentricity), so the first k of them are spread over the room whatever k is and
  no centre is placed by the task. σ defaults to n/4 cells (4 at n=16), about half a room's side,
  the best of 2, 4 and 8 on the n=16 table (docs/results.md, "Proto-value functions").

**Figures.** For each basis and size: the relative error ‖V̂ − V*‖ / ‖V*‖ over the non-goal
cells, with V̂(s) = Q̂(s, π(s)) for the greedy π; the share of non-goal cells from which π
reaches the goal; whether the fixed start does; and the false absorbing states, non-goal cells
whose greedy move runs into a wall, so that π never leaves them. For the learned bases also the
subspace similarity of the size's columns to the exact first eigenvectors of the Laplacian the
basis learns (mean squared cosine of the principal angles, over every cell): the measure
``bench.pvf_sensitivity`` tilts the exact basis by, so the two can be read side by side.

    python -m spectral_worker.pvf --out runs/pvf

prints the table, writes ``table.json``, ``values_<basis>.png`` (V*, V̂ on the smallest and the
full basis: the thesis' figure for ``lsym``), ``values_all.png`` (every basis and size) and,
unless ``--rerun off``, ``pvf.rrd`` under ``--out``. ``python -m bench.pvf`` runs the same and
checks the targets. Measured figures: docs/results.md, "Proto-value functions".
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from actors.fourrooms import ACTION_DELTAS, FourRoomsVectorEnv, Layout, RoomConfig, distances

from nets.spectral import RGB_ENCODERS
from protocol.keys import Keys
from protocol.session import add_session_arguments, run_id_from, settings_from

from . import learned_basis
from .spectrum import exact_spectrum, subspace_similarity

NUM_ACTIONS = len(ACTION_DELTAS)
# policy iteration on the learned 50-function bases needs several hundred steps (docs/results.md, PVF, stop 33)
MAX_ITERATIONS = 1000
BASES = ("lsym", "comb", "learned", "learned_lsym", "learned_ritz", "learned_lsym_ritz", "ggk")
BASIS_NAMES = {"lsym": "L_sym eigenvectors", "comb": "L eigenvectors", "learned": "spectral network of L",
               "learned_lsym": "spectral network of L_sym", "learned_ritz": "spectral network of L, Ritz step",
               "learned_lsym_ritz": "spectral network of L_sym, Ritz step", "ggk": "geodesic Gaussian kernels"}
# the exact basis each learned one approximates
LEARNS = {"learned": "comb", "learned_lsym": "lsym", "learned_ritz": "comb", "learned_lsym_ritz": "lsym"}
RITZ = {"learned_ritz": "learned", "learned_lsym_ritz": "learned_lsym"}  # a Ritz basis and the one it rotates
SOURCES = ("model", "samples")
TIE = 1e-9  # how much better an action's Q̂ must be to replace the current one
RANK_TOL = 1e-10
GAMMA = 0.9


# --------------------------------------------------------------------------- the task

def next_cells(room: Layout) -> np.ndarray:
    """(N, 4) cell id reached from each cell by each action; a move into a wall stays."""
    n = room.size
    moves = ACTION_DELTAS[:, 0] * n + ACTION_DELTAS[:, 1]
    reached = room.cell_id[room.free_flat[:, None] + moves[None, :]]
    return np.where(reached < 0, np.arange(room.num_free)[:, None], reached)


@dataclass(frozen=True, eq=False)
class GoalTask:
    """The deterministic room with one absorbing goal: reward 1 on entering it, discount ``gamma``."""

    room: Layout
    start: int  # cell id
    goal: int  # cell id
    gamma: float = GAMMA
    env_options: dict = field(default_factory=dict)  # the batched env's options for the same task

    def __post_init__(self) -> None:
        n = self.room.num_free
        if not (0 <= self.start < n and 0 <= self.goal < n) or self.start == self.goal:
            raise ValueError(f"start {self.start} and goal {self.goal} must be distinct cell ids in [0, {n})")
        if not 0 < self.gamma < 1:
            raise ValueError(f"gamma must lie in (0, 1), got {self.gamma!r}")
        object.__setattr__(self, "next", next_cells(self.room))

    @classmethod
    def of(cls, size: int | None = 16, layout: str = "thesis", start=None, goal=None, gamma: float = GAMMA):
        """The environment's deterministic task (``RoomConfig`` checks the cells): default start the
        first free cell, goal the last."""
        cfg = RoomConfig(size=size, mode="deterministic", obs="coords", layout=layout,
                         start=None if start is None else tuple(start),
                         goals=None if goal is None else (tuple(goal),))
        room = cfg.room()
        s, (g,) = cfg.fixed_cells()
        options = {"size": size, "layout": layout, "mode": "deterministic", "obs": "coords", "start": s, "goals": (g,)}
        return cls(room, int(room.cell_id[room.flat(*s)]), int(room.cell_id[room.flat(*g)]), gamma, options)

    @property
    def states(self) -> np.ndarray:
        """The non-goal cell ids: the states LSPI values (the goal is terminal)."""
        return np.flatnonzero(np.arange(self.room.num_free) != self.goal)


def value_iteration(task: GoalTask, tol: float = 1e-14, max_sweeps: int = 100_000) -> np.ndarray:
    """Q* (N, 4) of the task by value iteration on its model; the goal's row is 0 (terminal)."""
    nxt = task.next
    enters = nxt == task.goal
    reward = enters.astype(np.float64)
    q = np.zeros(nxt.shape)
    for _ in range(max_sweeps):
        v = q.max(axis=1)
        v[task.goal] = 0.0
        new = reward + task.gamma * np.where(enters, 0.0, v[nxt])
        new[task.goal] = 0.0
        if np.abs(new - q).max() < tol:
            return new
        q = new
    raise RuntimeError(f"value iteration did not converge to {tol} in {max_sweeps} sweeps")


# --------------------------------------------------------------------------- transitions

@dataclass(frozen=True)
class Transitions:
    """Distinct transitions and how often each was seen (the LSTD-Q weights)."""

    s: np.ndarray
    a: np.ndarray
    r: np.ndarray
    s2: np.ndarray
    terminal: np.ndarray
    count: np.ndarray

    @classmethod
    def merged(cls, s, a, r, s2, terminal) -> Transitions:
        rows = np.stack([np.asarray(x, dtype=np.float64) for x in (s, a, r, s2, terminal)], axis=1)
        rows, count = np.unique(rows, axis=0, return_counts=True)
        ints = rows[:, [0, 1, 3]].astype(np.int64)
        return cls(ints[:, 0], ints[:, 1], rows[:, 2], ints[:, 2], rows[:, 4] > 0, count.astype(np.float64))

    def coverage(self, task: GoalTask) -> float:
        """Share of the non-goal (state, action) pairs seen at least once."""
        seen = np.unique(self.s * NUM_ACTIONS + self.a).size
        return seen / (task.states.size * NUM_ACTIONS)


def model_transitions(task: GoalTask) -> Transitions:
    """Every non-goal (state, action) once, from the model."""
    s = np.repeat(task.states, NUM_ACTIONS)
    a = np.tile(np.arange(NUM_ACTIONS), task.states.size)
    s2 = task.next[s, a]
    return Transitions.merged(s, a, (s2 == task.goal).astype(np.float64), s2, s2 == task.goal)


def random_walk_transitions(task: GoalTask, steps: int, walkers: int = 16, seed: int = 0) -> Transitions:
    """``steps`` transitions of ``walkers`` batched envs under uniformly random actions, from the fixed
    start, episodes ending at the goal or the env's step limit (a truncated step is not terminal)."""
    if not task.env_options:
        raise ValueError("this task has no environment options (build it with GoalTask.of) to walk in")
    if steps < walkers:
        raise ValueError(f"steps ({steps}) must be at least walkers ({walkers})")
    env = FourRoomsVectorEnv(num_envs=walkers, render_mode=None, **task.env_options)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    cid, parts = task.room.cell_id, []
    for _ in range(steps // walkers):
        before = env.agent
        actions = rng.integers(NUM_ACTIONS, size=walkers)
        _, reward, terminated, _, info = env.step(actions)
        after = env.agent
        if "_final_agent" in info:  # a finished episode's last cell, not the next one's start
            after = np.where(info["_final_agent"], info["final_agent"], after)
        parts.append((cid[before], actions, reward, cid[after], terminated))
    env.close()
    return Transitions.merged(*(np.concatenate(x) for x in zip(*parts)))


# --------------------------------------------------------------------------- LSPI

def orthonormal_features(task: GoalTask, basis: np.ndarray) -> np.ndarray:
    """(N, r): the basis restricted to the non-goal cells, orthonormalised there, 0 at the goal."""
    basis = np.asarray(basis, dtype=np.float64)
    if basis.ndim != 2 or basis.shape[0] != task.room.num_free:
        raise ValueError(f"a basis must be (cells={task.room.num_free}, k), got shape {basis.shape}")
    if not np.isfinite(basis).all():
        raise ValueError("the basis has non-finite values")
    u, sv, _ = np.linalg.svd(basis[task.states], full_matrices=False)
    rank = int((sv > RANK_TOL * sv[0]).sum()) if sv.size and sv[0] > 0 else 0
    if rank == 0:
        raise ValueError("the basis is zero on the non-goal cells")
    out = np.zeros((task.room.num_free, rank))
    out[task.states] = u[:, :rank]
    return out


def state_action_features(f: np.ndarray, cells: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """φ(s, a) = f(s) ⊗ e_a as rows (len, 4k): block a holds f(s)."""
    k = f.shape[1]
    out = np.zeros((cells.size, NUM_ACTIONS * k))
    for a in range(NUM_ACTIONS):
        rows = actions == a
        out[rows, a * k:(a + 1) * k] = f[cells[rows]]
    return out


def lstdq(f: np.ndarray, data: Transitions, policy: np.ndarray, gamma: float) -> np.ndarray:
    """Q̂ (N, 4) of ``policy`` by LSTD-Q on the features ``f`` (N, k) from ``data``."""
    phi = state_action_features(f, data.s, data.a)
    nxt = state_action_features(f, data.s2, policy[data.s2]) * ~data.terminal[:, None]
    weighted = phi * data.count[:, None]
    w = np.linalg.lstsq(weighted.T @ (phi - gamma * nxt), weighted.T @ data.r, rcond=None)[0]
    return f @ w.reshape(NUM_ACTIONS, -1).T


def improve(q: np.ndarray, policy: np.ndarray) -> np.ndarray:
    """Greedy in ``q``, keeping the current action unless another beats it by more than ``TIE``."""
    rows = np.arange(q.shape[0])
    best = q.argmax(axis=1)
    return np.where(q[rows, best] > q[rows, policy] + TIE, best, policy)


@dataclass
class LspiResult:
    q: np.ndarray  # (N, 4) Q̂ of the last policy evaluated
    policy: np.ndarray  # (N,) greedy in q
    iterations: int
    outcome: str  # "converged", "cycle" (came back to an earlier policy) or "max" (ran out of iterations)


def lspi(task: GoalTask, f: np.ndarray, data: Transitions, max_iterations: int = MAX_ITERATIONS) -> LspiResult:
    """Policy iteration with LSTD-Q on the orthonormal features ``f`` (``orthonormal_features``)."""
    policy = np.zeros(task.room.num_free, dtype=np.int64)  # greedy in w = 0: every cell "up"
    seen = {policy.tobytes()}
    for it in range(1, max_iterations + 1):
        q = lstdq(f, data, policy, task.gamma)
        new = improve(q, policy)
        if np.array_equal(new, policy):
            return LspiResult(q, new, it, "converged")
        if new.tobytes() in seen:
            return LspiResult(q, new, it, "cycle")
        seen.add(new.tobytes())
        policy = new
    return LspiResult(q, new, max_iterations, "max")


# --------------------------------------------------------------------------- what the policy does

def reaches_goal(task: GoalTask, policy: np.ndarray) -> np.ndarray:
    """(N,) bool: following ``policy`` from each cell reaches the goal (the goal itself: True)."""
    cur = np.arange(task.room.num_free)
    for _ in range(task.room.num_free):  # a path that reaches the goal does so within N moves
        cur = np.where(cur == task.goal, cur, task.next[cur, policy[cur]])
    return cur == task.goal


def false_absorbing(task: GoalTask, policy: np.ndarray) -> np.ndarray:
    """Non-goal cell ids whose greedy move runs into a wall: ``policy`` never leaves them."""
    s = task.states
    return s[task.next[s, policy[s]] == s]


def assess(task: GoalTask, q_hat: np.ndarray, policy: np.ndarray, v_star: np.ndarray) -> dict:
    s = task.states
    v_hat = q_hat[np.arange(q_hat.shape[0]), policy]
    reached = reaches_goal(task, policy)
    return {"rel_error": float(np.linalg.norm(v_hat[s] - v_star[s]) / np.linalg.norm(v_star[s])),
            "success": float(reached[s].mean()), "start_success": bool(reached[task.start]),
            "false_absorbing": int(false_absorbing(task, policy).size)}


# --------------------------------------------------------------------------- bases

def laplacian_basis(room: Layout, normalized: bool) -> np.ndarray:
    """(N, N) eigenvectors of L_sym (``normalized``) or L, smoothest first."""
    return exact_spectrum(room, normalized).vectors


def kernel_centres(room: Layout) -> np.ndarray:
    """Every cell id, in farthest-point order on the BFS distance from the cell of smallest eccentricity."""
    d = distances(room)
    order = [int(np.argmin(d.max(axis=1)))]
    nearest = d[order[0]].astype(np.int64)
    for _ in range(room.num_free - 1):
        nearest[order] = -1  # never pick a centre twice
        order.append(int(np.argmax(nearest)))
        nearest = np.minimum(nearest, d[order[-1]])
    return np.array(order)


def geodesic_kernels(room: Layout, width: float | None = None) -> np.ndarray:
    """(N, N): column j is exp(-d(., c_j)² / 2σ²) at the j-th centre of ``kernel_centres``; σ = ``width``
    cells, default n/4."""
    sigma = room.size / 4 if width is None else float(width)
    if not sigma > 0:
        raise ValueError(f"kernel width must be positive, got {width!r}")
    d = distances(room)[:, kernel_centres(room)].astype(np.float64)
    return np.exp(-d ** 2 / (2 * sigma ** 2))


# --------------------------------------------------------------------------- the sweep

@dataclass
class Row:
    basis: str
    source: str  # model or samples
    size: int
    rank: int
    iterations: int
    outcome: str
    rel_error: float
    success: float
    start_success: bool
    false_absorbing: int
    # learned bases: the subspace similarity of these columns to the first ``size`` exact eigenvectors of the
    # Laplacian they learn (the measure bench.pvf_sensitivity tilts by), None for the others
    subspace: float | None = None


def parse_sizes(text: str, full: int) -> list[int]:
    """``5,10,full`` → [5, 10, full]: basis sizes, ``full`` being the non-goal cells."""
    sizes = []
    for item in (t.strip() for t in text.split(",") if t.strip()):
        size = full if item == "full" else int(item) if item.isdigit() else -1
        if not 1 <= size <= full:
            raise ValueError(f"--sizes: {item!r} is not a size in 1..{full} or 'full'")
        sizes.append(size)
    if not sizes:
        raise ValueError("--sizes is empty")
    return sorted(set(sizes))


def first_columns(basis, size: int) -> np.ndarray | None:
    """The first ``size`` columns of ``basis``, or of the narrowest of a list of bases (networks of several
    k) that has that many; None if none has."""
    for b in sorted(basis if isinstance(basis, list) else [basis], key=lambda b: b.shape[1]):
        if b.shape[1] >= size:
            return b[:, :size]
    return None


def sweep(task: GoalTask, bases: dict, sizes, sources: dict[str, Transitions],
          max_iterations: int = MAX_ITERATIONS) -> tuple[list[Row], dict]:
    """LSPI for every basis (an (N, k) array or a list of them), size and transition source; the rows and
    each run's (Q̂, policy)."""
    q_star = value_iteration(task)
    v_star = q_star.max(axis=1)
    learns = {LEARNS[n] for n in bases if n in LEARNS}
    exact = {lap: laplacian_basis(task.room, normalized=lap == "lsym") for lap in learns}
    rows, runs = [], {}
    for name, basis in bases.items():
        for size in sizes:
            columns = first_columns(basis, size)
            if columns is None:
                continue  # e.g. a network with fewer outputs
            f = orthonormal_features(task, columns)
            subspace = subspace_similarity(columns, exact[LEARNS[name]][:, :size]) if name in LEARNS else None
            for source, data in sources.items():
                res = lspi(task, f, data, max_iterations)
                rows.append(Row(name, source, size, f.shape[1], res.iterations, res.outcome,
                                **assess(task, res.q, res.policy, v_star), subspace=subspace))
                runs[name, source, size] = res
    return rows, runs


def smallest_succeeding(rows: list[Row]) -> dict[str, int | None]:
    """Per basis and source, the smallest size whose greedy policy reaches the goal from every cell."""
    out: dict[str, int | None] = {}
    for r in rows:
        key = f"{r.basis}/{r.source}"
        out.setdefault(key, None)
        if r.success == 1.0 and (out[key] is None or r.size < out[key]):
            out[key] = r.size
    return out


def format_table(rows: list[Row]) -> str:
    header = ["basis", "LSTD", "size", "rank", "PI iters", "rel error", "success", "start", "false absorbing",
              "subspace"]
    body = [[r.basis, r.source, r.size, r.rank, f"{r.iterations} {r.outcome}", f"{r.rel_error:.3g}",
             f"{r.success:.3f}", "yes" if r.start_success else "no", r.false_absorbing,
             "-" if r.subspace is None else f"{r.subspace:.6f}"] for r in rows]
    widths = [max(len(str(h)), *(len(str(b[i])) for b in body)) for i, h in enumerate(header)]
    lines = ["| " + " | ".join(str(h).ljust(w) for h, w in zip(header, widths)) + " |",
             "| " + " | ".join("-" * w for w in widths) + " |"]
    lines += ["| " + " | ".join(str(v).ljust(w) for v, w in zip(b, widths)) + " |" for b in body]
    return "\n".join(lines)


# --------------------------------------------------------------------------- figures

def plot_values(room: Layout, panels, path, goal: int, vmax: float, title: str | None = None) -> Path:
    """A PNG of value heatmaps side by side, one shared scale [0, vmax], walls grey.

    ``panels``: rows of (label, values (N,), false absorbing cell ids); the goal is a star and a
    false absorbing cell an x."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .heatmaps import to_grid, value_cmap

    rows = [list(r) for r in panels]
    cols = max(len(r) for r in rows)
    fig = Figure(figsize=(2.2 * cols + 0.8, 2.2 * len(rows) + 0.4), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(rows), cols, squeeze=False)
    image = None
    cells = room.free_cells
    for i, row in enumerate(rows):
        for j in range(cols):
            ax = axes[i, j]
            ax.set_xticks([])
            ax.set_yticks([])
            if j >= len(row):
                ax.set_axis_off()
                continue
            label, values, absorbing = row[j]
            image = ax.imshow(np.ma.masked_invalid(to_grid(room, values)), cmap=value_cmap(), vmin=0.0, vmax=vmax,
                              interpolation="nearest")
            ax.plot(cells[goal, 1], cells[goal, 0], marker="*", color="red", markersize=9, linestyle="none")
            if len(absorbing):
                ax.plot(cells[absorbing, 1], cells[absorbing, 0], marker="x", color="black", markersize=5,
                        linestyle="none")
            ax.set_title(label, fontsize=8)
    if image is not None:
        fig.colorbar(image, ax=axes.ravel().tolist(), shrink=0.8)
    if title:
        fig.suptitle(title, fontsize=9)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", dpi=100)
    return path


def write_figures(task: GoalTask, rows: list[Row], runs: dict, out: Path, telemetry=None) -> list[Path]:
    """values_<basis>.png (V*, V̂ on the smallest and the largest size run, model LSTD), values_all.png,
    and the same heatmaps and the table's figures in Rerun (timeline ``update`` = basis size)."""
    from .heatmaps import render_rgb, to_grid, value_cmap

    v_star = value_iteration(task).max(axis=1)
    vmax = float(v_star.max())
    star = ("V*", v_star, np.empty(0, dtype=np.int64))

    def panel(name, source, size):
        res = runs[name, source, size]
        v = res.q[np.arange(res.q.shape[0]), res.policy]
        v[task.goal] = 0.0
        return (f"{name} {source}, {size}", v, false_absorbing(task, res.policy))

    names = list(dict.fromkeys(r.basis for r in rows))
    paths = []
    for name in names:
        sizes = sorted({r.size for r in rows if r.basis == name and r.source == "model"})
        if not sizes:
            continue
        ends = sorted({sizes[0], sizes[-1]})
        paths.append(plot_values(task.room, [[star, *(panel(name, "model", s) for s in ends)]],
                                 out / f"values_{name}.png", task.goal, vmax,
                                 title=f"{BASIS_NAMES[name]}: V* and LSPI's V̂ (x: false absorbing)"))
    grid = [[star] + [panel(r.basis, r.source, r.size) for r in rows if r.basis == name and r.source == source]
            for name in names for source in SOURCES if any(r.basis == name and r.source == source for r in rows)]
    paths.append(plot_values(task.room, grid, out / "values_all.png", task.goal, vmax,
                             title=f"V* and V̂ for every basis and size, γ={task.gamma}"))
    if telemetry is not None and telemetry.enabled:
        def rgb(values):
            return render_rgb(to_grid(task.room, values), vmax, cmap=value_cmap(), vmin=0.0)

        telemetry.image("values/v_star", rgb(v_star))
        for r in rows:
            _, v, _ = panel(r.basis, r.source, r.size)
            telemetry.image(f"values/{r.basis}/{r.source}/{r.size}", rgb(v), update=r.size)
            telemetry.scalars({f"{r.basis}/{r.source}/{k}": float(getattr(r, k))
                               for k in ("rel_error", "success", "false_absorbing")}, update=r.size)
    return paths


# --------------------------------------------------------------------------- CLI

def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m spectral_worker.pvf", description=__doc__.split("\n\n")[0])
    d = " (default %(default)s)"
    p.add_argument("--size", type=int, default=16, help="grid side n of the thesis room (177 free cells at 16)" + d)
    p.add_argument("--layout", default="thesis", choices=("thesis", "classic"), help="the room" + d)
    p.add_argument("--start", default=None, help="start cell ROW,COL (default: the first free cell, top-left)")
    p.add_argument("--goal", default=None, help="absorbing goal cell ROW,COL (default: the last free cell)")
    p.add_argument("--gamma", type=float, default=GAMMA, help="discount" + d)
    p.add_argument("--sizes", default="5,10,20,50,full",
                   help="basis sizes; full = every non-goal cell (176 at n=16)" + d)
    p.add_argument("--bases", default=",".join(BASES), help="comma-separated basis names" + d)
    p.add_argument("--kernel-width", type=float, default=None, help="ggk: sigma in cells (default: n/4)")
    p.add_argument("--samples", type=int, default=50_000,
                   help="random-walk transitions for the sampled LSTD rows (0: model rows only)" + d)
    p.add_argument("--walkers", type=int, default=16, help="batched envs of the random walk" + d)
    p.add_argument("--max-iterations", type=int, default=MAX_ITERATIONS, help="policy-iteration steps at most" + d)
    p.add_argument("--learned", default=None,
                   help="a spectral worker's weights.bin or checkpoint.pt: the network of the learned basis of its "
                        "Laplacian (a worker's learns L: learned), instead of networks trained here")
    p.add_argument("--live", action="store_true",
                   help="ask the running spectral worker once (weights/spectral/now of --run-id, through the Zenoh "
                        "session below) and use its network as the learned basis of its Laplacian (L)")
    p.add_argument("--live-timeout", type=float, default=5.0, help="--live: seconds to wait for the reply" + d)
    p.add_argument("--learn-k", default="20,64,full",
                   help="outputs of the networks trained here, one network each (full: every non-goal cell); size s "
                        "uses the first s outputs of the narrowest network with k >= s" + d)
    p.add_argument("--learn-iterations", default="12000,3000,300",
                   help="their training iterations: one for all, or one per --learn-k" + d)
    p.add_argument("--learn-batch", default="full",
                   help="states and edges per training iteration; full: every state (learned_lsym: every edge end, "
                        "so each state as often as its degree) and every edge once" + d)
    p.add_argument("--learn-obs", default="onehot", choices=("coords", "onehot", "rgb"),
                   help="the observations the networks read (the agent alone)" + d)
    p.add_argument("--learn-encoder", default="flatten", choices=RGB_ENCODERS,
                   help="onehot and rgb: flatten the raw input, or keypoints (positions)" + d)
    p.add_argument("--learn-hidden", default=None,
                   help="MLP widths, comma-separated (default: three layers of max(128, k), so k outputs can be "
                        "independent)")
    p.add_argument("--learn-dir", default=None,
                   help="folder of the saved networks (default: --out), e.g. another run's, to share them")
    p.add_argument("--learn-curve", type=int, default=0,
                   help="while training: every N iterations, the mean score and LSPI (model LSTD) on the network's "
                        "basis at the table's sizes, into table.json (0: none)" + d)
    p.add_argument("--seed", type=int, default=0, help="seeds the random walk and the network trained here" + d)
    p.add_argument("--rerun", default="save", help="save (<out>/pvf.rrd), off or connect=<url>" + d)
    p.add_argument("--threads", type=int, default=1, help="torch and BLAS threads" + d)
    p.add_argument("--out", default="runs/pvf",
                   help="folder for table.json, the PNGs, pvf.rrd and, unless --learn-dir, the networks trained "
                        "here (learned_<settings>.bin, weights frames, and .json): a network whose settings and "
                        "seed match a saved one is read from it, not trained again" + d)
    add_session_arguments(p)
    return p


def parse_cell(text: str | None, flag: str):
    if text is None:
        return None
    try:
        row, col = (int(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"{flag} must be ROW,COL, got {text!r}") from None
    return row, col


def parse_counts(text: str, flag: str, full: int | None = None, low: int = 0) -> list[int]:
    """``50,full`` → [50, full]: positive counts (``full`` allowed where ``full`` is given)."""
    out = []
    for item in (t.strip() for t in text.split(",")):
        value = full if item == "full" and full is not None else int(item) if item.isdigit() else -1
        if value < low:
            raise ValueError(f"{flag}: {item!r} is not a count >= {low}" + (" or 'full'" if full else ""))
        out.append(value)
    return out


@dataclass(frozen=True)
class LearnPlan:
    """The networks each learned basis trains here (one per k) and their shared settings."""

    ks: list[int]
    iterations: list[int]
    batch: int | None
    hidden: tuple[int, ...] | None

    @classmethod
    def of(cls, args, full: int) -> LearnPlan:
        ks = parse_counts(args.learn_k, "--learn-k", full, low=2)
        iterations = parse_counts(args.learn_iterations, "--learn-iterations")
        if len(iterations) not in (1, len(ks)):
            raise ValueError(f"--learn-iterations: give one count or one per --learn-k ({len(ks)}), "
                             f"got {len(iterations)}")
        batch = None if args.learn_batch == "full" else parse_counts(args.learn_batch, "--learn-batch", low=2)[0]
        hidden = tuple(parse_counts(args.learn_hidden, "--learn-hidden", low=1)) if args.learn_hidden else None
        iterations = iterations * len(ks) if len(iterations) == 1 else iterations
        # a room smaller than a network (n=8 under the default 64 outputs): that network is the full one
        kept = {}
        for k, it in zip(ks, iterations):
            kept.setdefault(min(k, full), it)
        return cls(list(kept), list(kept.values()), batch, hidden)


def check_args(args) -> list[str]:
    bases = [b.strip() for b in args.bases.split(",") if b.strip()]
    unknown = [b for b in bases if b not in BASES]
    if unknown or not bases:
        raise ValueError(f"--bases: unknown {', '.join(unknown) or '(none given)'}; choose from {', '.join(BASES)}")
    for name, ok in {"--samples": args.samples >= 0, "--walkers": args.walkers >= 1,
                     "--max-iterations": args.max_iterations >= 1, "--learn-curve": args.learn_curve >= 0,
                     "--live-timeout": args.live_timeout > 0,
                     "--threads": args.threads >= 1}.items():
        if not ok:
            raise ValueError(f"{name}: {getattr(args, name[2:].replace('-', '_'))!r} is out of range")
    if args.live and args.learned:
        raise ValueError("--live and --learned both name the learned network; give one")
    return bases


def curve_probe(task: GoalTask, laplacian: str, sizes) -> Callable:
    """What ``--learn-curve`` measures of a network's basis while it trains: per table size, the subspace
    similarity to the exact eigenvectors it learns, and LSPI's figures from the model."""
    data = model_transitions(task)
    v_star = value_iteration(task).max(axis=1)
    exact = laplacian_basis(task.room, normalized=laplacian == "lsym")

    def probe(iteration: int, y: np.ndarray) -> dict:
        out = {}
        for size in (s for s in sizes if s <= y.shape[1]):
            res = lspi(task, orthonormal_features(task, y[:, :size]), data)
            out[str(size)] = {"subspace": subspace_similarity(y[:, :size], exact[:, :size]),
                              **assess(task, res.q, res.policy, v_star), "pi": f"{res.iterations} {res.outcome}"}
        return {"sizes": out}
    return probe


def learned_networks(task: GoalTask, name: str, args, out: Path, sizes) -> tuple[list[np.ndarray], dict]:
    """The bases of the networks ``name`` trains here (or reads from ``out``), narrowest first."""
    plan = LearnPlan.of(args, task.states.size)
    laplacian = LEARNS[name]
    probe = curve_probe(task, laplacian, sizes) if args.learn_curve else None
    nets, infos = [], []
    for k, iterations in sorted(zip(plan.ks, plan.iterations)):
        t = learned_basis.Training(laplacian, k, iterations, plan.batch, args.learn_obs, args.learn_encoder,
                                   plan.hidden, seed=args.seed)
        y, info = learned_basis.cached(task.room, t, Path(args.learn_dir or out), probe, args.learn_curve)
        nets.append(y)
        infos.append({"k": k, **info})
    return nets, {"learns": laplacian, "networks": infos}


def build_bases(task: GoalTask, names, args, out: Path, sizes) -> tuple[dict, dict]:
    bases, info = {}, {}
    given = None
    if args.learned:
        given = learned_basis.read_file(Path(args.learned), task.room)
    elif args.live and any(n in LEARNS for n in names):
        given = learned_basis.ask_live(settings_from(args), Keys(run_id_from(args)).weights_now("spectral"),
                                       task.room, args.live_timeout)
    for name in names:
        if name == "lsym":
            bases[name] = laplacian_basis(task.room, normalized=True)
        elif name == "comb":
            bases[name] = laplacian_basis(task.room, normalized=False)
        elif name == "ggk":
            bases[name] = geodesic_kernels(task.room, args.kernel_width)
            info["ggk"] = {"width": task.room.size / 4 if args.kernel_width is None else args.kernel_width,
                           "centres": "farthest-point from the cell of smallest eccentricity"}
        elif name in RITZ:
            base = RITZ[name]
            if base not in bases:
                built, got = build_bases(task, [base], args, out, sizes)
                bases[base], info[base] = built[base], got[base]
            bases[name] = [learned_basis.ritz_basis(y, task.room, LEARNS[name]) for y in bases[base]]
            info[name] = {**info[base], "ritz": "the room's exact graph, each network on its own"}
        elif given is not None and given[1]["laplacian"] == LEARNS[name]:
            bases[name], info[name] = [given[0]], {"learns": LEARNS[name], "networks": [given[1]]}
        else:
            bases[name], info[name] = learned_networks(task, name, args, out, sizes)
    return bases, {n: info[n] for n in names if n in info}


def run(args) -> dict:
    """Everything the command does; returns what ``table.json`` holds (``bench.pvf`` reads it)."""
    names = check_args(args)
    task = GoalTask.of(args.size if args.layout == "thesis" else None, args.layout,
                       parse_cell(args.start, "--start"), parse_cell(args.goal, "--goal"), args.gamma)
    sizes = parse_sizes(args.sizes, task.states.size)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    bases, info = build_bases(task, names, args, out, sizes)
    sources = {"model": model_transitions(task)}
    if args.samples:
        sources["samples"] = random_walk_transitions(task, args.samples, args.walkers, args.seed)
        info["samples"] = {"transitions": args.samples // args.walkers * args.walkers, "walkers": args.walkers,
                           "coverage": sources["samples"].coverage(task)}
    rows, runs = sweep(task, bases, sizes, sources, args.max_iterations)
    cells = task.room.free_cells
    result = {"room": task.room.name, "cells": task.room.num_free, "gamma": task.gamma,
              "start": cells[task.start].tolist(), "goal": cells[task.goal].tolist(), "sizes": sizes,
              "bases": info, "rows": [asdict(r) for r in rows], "smallest_succeeding": smallest_succeeding(rows),
              "seconds": round(time.perf_counter() - t0, 1)}
    telemetry = None
    if args.rerun != "off":
        from plumbing.telemetry import Telemetry

        telemetry = Telemetry(f"pvf-{task.room.name}-{args.seed}", "pvf", "pvf", sink=args.rerun, run_dir=out)
    paths = write_figures(task, rows, runs, out, telemetry)
    if telemetry is not None:
        telemetry.close()
        if telemetry.path is not None:
            paths.append(telemetry.path)
    result["files"] = [str(p) for p in paths]
    (out / "table.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


NETWORK_SHOWN = ("k", "iterations", "mean_score", "seconds", "version", "obs", "cached", "source")


def report(result: dict) -> str:
    lines = [f"{result['room']} ({result['cells']} cells), start {result['start']}, absorbing goal {result['goal']}, "
             f"gamma {result['gamma']}"]
    for name, info in result["bases"].items():
        if "networks" not in info:
            lines.append(f"{name}: " + ", ".join(f"{k} {v}" for k, v in info.items()))
            continue
        lines.append(f"{name} (learns {info['learns']}):")
        for net in info["networks"]:
            lines.append("  " + ", ".join(f"{k} {net[k]}" for k in NETWORK_SHOWN if k in net))
            lines += [f"    iteration {c['iteration']} ({c['seconds']} s): score {c['mean_score']:.4f}; " + "; ".join(
                f"{size}: subspace {v['subspace']:.6f} error {v['rel_error']:.3g} success {v['success']:.3f}"
                for size, v in c["sizes"].items()) for c in net.get("curve", [])]
    lines.append(format_table([Row(**r) for r in result["rows"]]))
    lines.append("smallest size succeeding from every cell: " + ", ".join(
        f"{k} {v if v is not None else '-'}" for k, v in result["smallest_succeeding"].items()))
    lines += result["files"]
    return "\n".join(lines)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(args.threads)
    try:
        with threadpool_limits(args.threads):
            result = run(args)
    except ValueError as exc:
        raise SystemExit(f"python -m spectral_worker.pvf: {exc}") from None
    print(report(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

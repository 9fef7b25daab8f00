"""Eigenoptions: options whose reward is the change of a Laplacian eigenfunction.

After Machado, Bellemare and Bowling (2017): for each of the m smoothest
non-constant eigenfunctions φ_i of the room's state graph there are two
eigenoptions, with intrinsic rewards r = +(φ_i(s') − φ_i(s)) and
r = −(φ_i(s') − φ_i(s)); they lead to the two ends of the room that φ_i
separates. φ is a function of the agent's cell alone, the goal-free part of
the state, as the spectral worker learns it.

The choices this module makes, and why:

- **Termination: a fixed duration, by default.** An eigenoption runs for τ
  steps, like every option of TRHPO: the gate decides again every τ steps.
  Machado et al. end an eigenoption where no action raises its return; with
  a gate that re-decides anyway, τ is the simpler rule and needs no learned
  values. Its steps on a peak of its φ (:func:`peaks`: no step raises it)
  are left out of its trust-region step: an option that got there early
  spends the rest of its τ steps there, where every action that stays is as
  good as another, and those arbitrary steps taught the cells beside the
  peak to stay too (on n=8, "up" at the top-left maximum spread to the cell
  to its right, whose only climbing step is "left").
- **Or at the first step that does not climb** (``--eigen-stop no-raise``):
  the actor also ends an eigenoption after its first step that does not
  raise its φ (a bump into a wall, a step down or along a plateau: Machado et
  al.'s end in the form a sampled step can check), and the gate decides at
  the next step. With τ alone every learned-φ run on n=36 fell at about 3.9M
  env steps: the gate sent agents into an eigenoption that bumped the wall
  between two rooms for the rest of its τ steps and chose it again, and the
  envs stuck so filled the batch. Ending at the bump hands the state back to
  the gate at once, and gives the bump a return of its own reward with
  nothing after it: it loses to a climb by the climb's whole return, not by
  (1 − γ_e) of it. On n=36 no run fell with it, but on n=8 its eigenoptions
  get fewer steps and learn less in the same updates, and the walk down to a
  higher peak is cut at its first step (docs/results.md, "Eigenoptions").
  The actors read φ from the model's ``phi_options`` buffer, which travels
  with the weights, and the tabulated evaluation ends eigenoptions where
  they do.
- **A commitment of their own** (``--eigen-duration τ_e``; 0, the default,
  is the gate's τ). An eigenoption then runs τ_e steps before the gate
  decides again, and under ``no-raise`` τ_e is the most it runs. Before the
  first task reward the gate has nothing to prefer and stays uniform, so
  how far an agent explores depends on how long each option it picks runs:
  a short τ cuts every climb into pieces that point in random directions,
  while a long τ_e lets an eigenoption that has learned to climb carry the
  agent to the end of the room its φ leads to in one execution. That is
  what the sparse corner-to-corner task needs (docs/results.md,
  "Eigenoptions", stop 39). The model's ``option_limits`` gives each option's
  τ to the actors, the evaluation and the pictures alike.
- **Where one may start: anywhere, by default, or only where it can climb**
  (``--eigen-start climbing``). Machado et al. start an eigenoption in every
  state where it would not end at once: everywhere but the peaks of its
  signed φ. With ``climbing`` the gate gives it probability 0 on its peaks
  (:func:`peaks`; the model's ``peak_cells`` buffer, which travels with the
  weights). Started there, it has nothing to climb: its step is one that
  learning leaves out, it ends after it under ``no-raise``, and a gate that
  prefers it there sends the agent round its peak until it picks another
  option.
- **Or τ and anywhere first, then no-raise and climbing** (``--eigen-stop-after
  no-raise``, ``--eigen-start-after climbing``, at the switch of
  ``--usage-task-below`` or of their own ``--eigen-rules-below``). τ found
  the sparse task's goal sooner and was faster early on n=36, and no-raise
  kept the runs from falling later. Both rules are in the model's spec from
  the start, held back by its ``rules_in_force`` buffer, which the learner
  sets after its first update past the switch and which travels with the
  weights. Until then the run acts, bit for bit, as the τ run. Measured on
  n=36: 15 updates of τ were enough to bring the fall back, and with the
  rules from the first evaluation at 95% success (``--eigen-rules-below
  150``, after 5–10 updates) no run fell (docs/results.md, stop 35).
- **On-option learning, over one execution.** An eigenoption learns from
  the steps on which it was active, with the same trust-region step as the
  task options and its own value head (regressed on intrinsic returns). Its
  return at a step is the rise of its φ over the rest of that execution (up
  to τ steps): nothing is bootstrapped beyond the point where it ends, so
  its advantages never run into another option's steps and need no
  importance weights. Bootstrapping instead over an unending discounted
  return makes the telescoping rewards cancel: an action's advantage is
  then about (1 − γ) times the φ it reaches, and on n=8 greedy walks of
  such options oscillated between two cells short of the maximum.
- **Or also in envs of their own** (``--eigen-explore S``, 0.0625 by default; 0 turns it off).
  The gate stops running an eigenoption where it does not help the task,
  next to the eigenoption's own peak above all, and there its greedy steps,
  no longer trained, drift with the updates from its other cells. With a
  share S of each actor's envs (its last ones) set apart, a uniform draw
  over the eigenoptions the gate may start stands in for the gate's choice
  there, so every eigenoption keeps acting all over the room. Those envs'
  steps train the eigenoptions' policies and values alone: the gate's step,
  its Î and usage terms, its values and the task options leave them out,
  since the gate did not choose there. Their env steps count in the run's
  budget like any other. While the eigenoptions are closed (learned φ
  below its score threshold) those envs act with the gate, and their steps
  go unused.
- **Its own discount, γ_e = ``eigen_gamma`` (0.8).** Within an execution the
  rewards telescope too: a step that waits (bumps a wall) and climbs later
  loses only (1 − γ_e) times the rise it puts off. φ is flattest next to its
  maximum, so there the last climbing step is the smallest of the room, and
  with γ_e = γ its edge over waiting was lost in the noise of the
  advantages. A lower γ_e widens it, down to where the eigenpurpose's
  optimal policy turns myopic and stops on local maxima; 0.8 is the lowest
  tried at which that policy still reaches the maximum from every cell of
  the n=8, 16 and 36 rooms (docs/results.md, "Eigenoptions").
- **Its own entropy weight, ``eigen_entropy_weight`` (0.3).** Where an
  option's field, learned smooth over the room, bumps a wall (on n=8 "left"
  into the small room's west wall), a deterministic option never tries the
  step that climbs: its value there falls to that of the bump, and the
  climbing step, never drawn, gets no advantage. The entropy term keeps
  trying it. With 0.01, as up to stop 42, the bumps left some eigenoption
  below 0.9 ``raises`` on n=8 and n=16. But the greedy step in a cell is
  only as firm as the option's margin there, and the gate stops running an
  eigenoption where it no longer helps the task, near its own peak above
  all. In the cells it no longer visits the updates from its other cells
  flip a margin that 0.3 keeps small: on n=36 its ``raises`` fell as the
  task was learned, where with 0.01 the saturated fields held. So
  ``bench.eigenoptions`` runs n=36 with 0.01 (docs/results.md, "Option
  quality").
- **What an eigenoption reads** (``--eigen-view``): ``full``, the default,
  the whole observation, as a task option; or ``agent``, the agent's part
  alone. Its reward is the change of φ at the agent's cell, which does not
  depend on the goal, so with ``agent`` what it learns in a cell under one
  goal holds under every goal. The goal's inputs are masked out of its
  networks (nets/policy.py, ``EnsembleNet.blind_goal``): the goal's
  coordinates, its onehot plane, and the goal's half of the φ inputs. An rgb
  frame draws the goal among the walls, with no input of its own to mask.
- **Their keypoints statistics** (``--eigen-calibration``): the keypoints
  encoders standardise their positions by running statistics that every
  update's batch moves (nets/keypoints.py). An eigenoption's purpose does not
  change as the task is learned, but the batch's states do: they narrow to
  the paths to the goals, and the standardisation moves the inputs of an
  eigenoption in the cells it no longer visits: on n=36 an eigenoption held
  still lost ``raises`` by that drift alone. With ``first``, the default
  since stop 42, the eigenoptions keep the statistics of the first batch;
  ``running``, as every run before, moves them as the other networks'.
  Statistics set once from every free cell of the room, then held, did far
  worse than ``running`` on the sparse task (docs/results.md, "Option
  quality", stop 44), so there is no such setting.
- **Or no learning at all** (``--eigen-learning off``, an ablation; or
  ``--eigen-learning-after off``, from the switch of ``--usage-task-below``
  on): the eigenoptions take no trust-region step, and their keypoints
  statistics stay as they are.
- **No Î term in an eigenoption's step.** The intrinsic reward already makes
  each eigenoption act differently from the others; the gate's objective
  (task reward, Î, usage) covers all k + 2m options.
- **Task options may end at a bump too** (``--task-stop bump``; the default
  ``tau`` runs them their τ steps). The longest evaluation episodes of
  learned-φ runs on n=36 sat beside a doorway while the gate chose, again and
  again, the task option that pressed into the wall there. Ending a task
  option after a step that leaves the agent in its cell hands the state back
  to the gate at the next step, so a stuck pair wastes one step per decision
  instead of τ, and the gate's segment that bumped is scored as what it is,
  one step for nothing.
- **Directions of a degenerate plane** (``--eigen-directions D``, off by
  default). On n=36 λ_2 = λ_3: every rotation of the first two
  non-constant eigenfunctions (the table's φ_1, φ_2) is an eigenbasis,
  and a learned pair is one of them by chance. The eigenoptions
  of the exact pair climb to the four corners; those of the pair turned by
  45° climb to the middles of the outer walls. :func:`plane_directions`
  replaces the pair by D unit directions of its plane, so that some
  eigenoption points within 90/D degrees of every direction, whatever the
  rotation (docs/results.md, "Eigenoptions", stop 37).
- **Or the most peaked rotation of that plane** (``--eigen-rotation
  varimax``, off by default): :func:`varimax_pair` turns the pair to the
  rotation that maximises the sum of their fourth powers over the cells,
  a criterion that reads φ alone. On n=36 it is the corner pair, and it
  turned all three learned frames to within 0.1° of it (docs/results.md,
  "Eigenoptions", stop 38). Where λ_2 and λ_3 differ it mixes two
  eigenfunctions: leave it off there.
- **Scale and sign.** Each φ_i is scaled to unit variance over the free
  cells, so the intrinsic rewards of all eigenoptions are comparable, and
  its sign is fixed by making it positive at the first free cell (the
  top-left corner), or the first after it where it is clearly non-zero; a
  flipped sign would swap two eigenoptions. Each new φ version a learner
  takes (the service following the live worker) is then matched to the
  one before (:func:`follow`: columns reordered and signed by their
  correlation), so that versions whose signs or order differ do not swap
  the eigenoptions under their policies.

Two more uses of the same φ (``--eigen-uses``, ``--shaping-weight``):

- **As inputs** (``inputs``, or ``both`` with the eigenoptions): every network (gate, options, values) also
  reads φ_1..φ_m of the agent's cell and of the goal's, beside its encoder's features
  (``nets/policy.py``, ``phi_inputs``). φ_2 and φ_3 tell the rooms apart, which coordinates do only through
  sharp, learned boundaries; which doorway leads to the goal is then a simple function of the input. The
  table is a buffer of the model, so it travels with the weights to the actors.
- **As a shaping potential** (:func:`shaping_rewards`): Φ(s, g) = −κ‖φ(s) − φ(g)‖ added to the task reward
  as γΦ(s') − Φ(s), which leaves the optimal policies as they are (Ng et al. 1999).

Option quality, at every evaluation (``learner.evaluate.eigenoption_quality``,
over 4 fixed goals): ``eigen<j>.raises``, the share of an eigenoption's cells
where its greedy step raises its intrinsic return (:func:`raising_shares`;
the issue's measure, target ≥ 0.9 with exact φ), and ``eigen<j>.optimal``,
the share where its greedy action is optimal for its discounted eigenpurpose
(:func:`optimal_shares`).

Sources of φ (``--eigenoptions``): ``exact``, the eigenvectors of the
room's combinatorial Laplacian, which isolates what eigenoptions do from
how well φ is learned; ``learned``, the spectral worker's network, from the
weights file it publishes (``--spectral-weights``) or, in the learner
service without that file, live from ``weights/spectral`` once the worker's
own score reaches ``--eigen-score`` (learner/service.py); ``none``, plain
TRHPO.
"""

from __future__ import annotations

import numpy as np

from actors.fourrooms import Layout, laplacian
from actors.fourrooms.observe import AGENT, GOAL

ROTATIONS = ("none", "varimax")  # of φ_1, φ_2 in their plane (:func:`arrange`)

def normalise_columns(phi_free: np.ndarray) -> np.ndarray:
    """(free cells, m) functions scaled to unit variance over the cells, positive at the first cell where they
    are clearly non-zero (above 1e-6 of their unit scale).

    Not simply at the first cell: that cell can lie on a nodal line, where the value is rounding noise (on
    n=36 the exact φ_3 is antisymmetric about the diagonal and about 1e-13 at the top-left corner, and its
    sign there changed with the BLAS thread count), and a flipped sign swaps two eigenoptions."""
    centred = phi_free - phi_free.mean(axis=0)
    scaled = centred / np.maximum(centred.std(axis=0), 1e-12)
    first = (np.abs(scaled) > 1e-6).argmax(axis=0)
    sign = np.where(scaled[first, np.arange(scaled.shape[1])] < 0, -1.0, 1.0)
    return scaled * sign


def exact_table(room: Layout, m: int) -> np.ndarray:
    """(n*n, m) float32: φ_1..φ_m of the combinatorial Laplacian at every flat cell (0 at walls)."""
    if not 1 <= m < room.num_free:
        raise ValueError(f"eigenfunctions must lie in [1, {room.num_free - 1}], got {m}")
    _, vectors = np.linalg.eigh(laplacian(room).toarray())
    table = np.zeros((room.size ** 2, m), dtype=np.float32)
    table[room.free_flat] = normalise_columns(vectors[:, 1:m + 1])
    return table


def learned_table(frame: bytes, room: Layout, kind: str, m: int) -> tuple[np.ndarray, int]:
    """(n*n, m) float32 φ_1..φ_m from a spectral worker's weights frame, evaluated on the agent's goal-free
    view of every free cell and normalised as the exact ones; and the frame's version.

    The network's first output is its constant column, so φ_i is output i."""
    import torch

    from actors.fourrooms.observe import Observer
    from nets.spectral import build_spectral
    from protocol import Weights, decode
    from protocol.models import load_weights

    weights = decode(frame, expect=Weights)
    modules = build_spectral(weights.model)
    load_weights(modules, weights)
    k = int(weights.model.params["k"])
    if not 1 <= m < k:
        raise ValueError(f"eigenfunctions must lie in [1, {k - 1}]: the spectral network has k={k} outputs, the "
                         f"constant included; got {m}")
    net = modules["net"]
    with torch.no_grad():
        y = modules["chol"](net(net.preprocess(Observer(kind, room).agent(room.free_flat)))).double().numpy()
    if not np.isfinite(y).all():
        raise ValueError(f"spectral weights version {weights.version} give non-finite outputs")
    table = np.zeros((room.size ** 2, m), dtype=np.float32)
    table[room.free_flat] = normalise_columns(y[:, 1:m + 1])
    return table, int(weights.version)


def varimax_pair(table: np.ndarray, room: Layout) -> np.ndarray:
    """(n*n, m): ``table`` with φ_1, φ_2 replaced by the rotation of their plane that maximises
    Σ_cells φ_1⁴ + φ_2⁴ over the free cells (varimax), each normalised as ``normalise_columns`` does;
    φ_3..φ_m as they are.

    Why: where λ_2 = λ_3 any rotation of the pair is an eigenbasis, and a network learns one by chance. The
    fourth-power sum is largest for the rotation whose functions are most peaked, and on the n=36 room that
    is the pair whose eigenoptions climb to the four corners, the one ``eigh`` returns; it is smallest at
    45° from it, where they climb to the middles of the walls (docs/results.md, stop 38). The criterion reads
    φ alone. For a point (x, y) = r(cos α, sin α) of the plane, the rotated pair's fourth powers add up to
    r⁴(3 + cos 4(α − θ))/4, so the best θ is a quarter of the angle of Σ (x + iy)⁴, in closed form. The
    pair is first made orthonormal symmetrically (Löwdin), so that neither function is preferred."""
    if table.shape[1] < 2:
        raise ValueError(f"varimax_pair needs two eigenfunctions; got m={table.shape[1]}")
    free = room.free_flat
    pair = table[free, :2].astype(np.float64)
    pair = pair - pair.mean(axis=0)
    w, v = np.linalg.eigh(pair.T @ pair)
    pair = pair @ (v / np.sqrt(np.maximum(w, 1e-300))) @ v.T
    theta = np.angle(np.sum((pair[:, 0] + 1j * pair[:, 1]) ** 4)) / 4
    c, s = np.cos(theta), np.sin(theta)
    out = table.astype(np.float32, copy=True)
    out[free, :2] = normalise_columns(pair @ np.array([[c, -s], [s, c]]))
    return out


def arrange(table: np.ndarray, room: Layout, rotation: str, d: int) -> np.ndarray:
    """The table the eigenoptions and inputs read: φ_1, φ_2 turned by ``rotation`` (none or varimax,
    :func:`varimax_pair`), then replaced by ``d`` directions of their plane (:func:`plane_directions`)."""
    if rotation not in ROTATIONS:
        raise ValueError(f"rotation must be one of {', '.join(ROTATIONS)}; got {rotation!r}")
    return plane_directions(varimax_pair(table, room) if rotation == "varimax" else table, room, d)


def follow(table: np.ndarray, previous: np.ndarray | None, room: Layout) -> np.ndarray:
    """``table``'s columns reordered and signed to continue ``previous`` (both (n*n, m), as ``arrange`` gives),
    so that each eigenoption keeps the purpose its policy learned when a new φ version arrives.

    Why: each version fixes its signs and order on its own (``normalise_columns``: positive at the first
    free cell; eigenvalue order), and a learned φ that is small at that cell, or a pair of close eigenvalues,
    flips or swaps columns between versions. The service following the live worker on n=16 lost the climb of
    +φ_2 and −φ_2 at two versions this way (docs/results.md, stop 40). The match is the signed permutation
    that maximises the summed |correlation| over the free cells (an assignment problem). With no previous
    table, or one of another shape, ``table`` is returned as it is."""
    if previous is None or previous.shape != table.shape:
        return table
    from scipy.optimize import linear_sum_assignment

    free = room.free_flat
    corr = table[free].astype(np.float64).T @ previous[free].astype(np.float64)  # (new column, old column)
    new_of, old_of = linear_sum_assignment(-np.abs(corr))
    out = np.empty_like(table)
    for i, j in zip(new_of, old_of):
        out[:, j] = table[:, i] if corr[i, j] >= 0 else -table[:, i]
    return out


def plane_directions(table: np.ndarray, room: Layout, d: int) -> np.ndarray:
    """(n*n, d + m − 2): φ_1 and φ_2 of ``table`` (n*n, m) replaced by the d unit directions
    cos θ_j φ_1 + sin θ_j φ_2, θ_j = πj/d, each normalised as ``normalise_columns`` does; φ_3..φ_m follow.
    d = 0 returns the table as it is. With both signs the eigenoptions point 180/d degrees apart round the plane.

    Why: where λ_2 = λ_3 (the n=36 room is symmetric about its diagonal) any rotation of the pair is an
    eigenbasis, and a network learns one of them by chance; its ±φ_1, ±φ_2 then lead to four ends of the
    room that depend on that rotation, at 45° from the corners in the worst case. With d ≥ 4 some direction
    lies within 180/(2d) degrees of any rotation's."""
    if d == 0:
        return table
    if d < 2 or table.shape[1] < 2:
        raise ValueError(f"plane_directions needs d >= 2 and two eigenfunctions; got d={d}, m={table.shape[1]}")
    theta = np.pi * np.arange(d) / d
    plane = table[:, :2].astype(np.float64) @ np.stack([np.cos(theta), np.sin(theta)])  # (n*n, d)
    out = np.zeros((table.shape[0], d + table.shape[1] - 2), dtype=np.float32)
    out[room.free_flat, :d] = normalise_columns(plane[room.free_flat])
    out[:, d:] = table[:, 2:]
    return out


def cells(obs: np.ndarray, kind: str, size: int, which: str = "agent") -> np.ndarray:
    """Flat cell of the agent (or of the first goal) in each observation of a batch (B, *obs_shape)."""
    obs = np.asarray(obs)
    b = obs.shape[0]
    if kind == "coords":
        rc = obs[:, :2] if which == "agent" else obs[:, 2:4]
        return (rc[:, 0] * size + rc[:, 1]).astype(np.int64)
    if kind == "onehot":
        plane = obs[:, 0 if which == "agent" else 1].reshape(b, -1)
        return plane.argmax(axis=1).astype(np.int64)
    colour = AGENT if which == "agent" else GOAL
    hit = (obs.reshape(b, -1, 3) == colour).all(axis=2)
    return hit.argmax(axis=1).astype(np.int64)


def agent_cells(rollout, kind: str, size: int) -> np.ndarray:
    """(T, B) the agent's flat cell at every step of a rollout."""
    t_len, b = rollout.actions.shape
    return cells(rollout.obs.reshape(t_len * b, *rollout.obs.shape[2:]), kind, size).reshape(t_len, b)


def step_cells(rollout, kind: str, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(T, B) flat cells of every step of a rollout: the agent's, the one it moved to, and the goal's.

    The cell moved to is the next step's, or the bootstrap observation's after the last step; an episode that
    ended at the goal moved onto the goal's cell. Where the step limit cut an episode the cell moved to is the
    new episode's (its own last cell is not in the rollout): callers give those steps 0."""
    t_len, b = rollout.actions.shape
    flat = rollout.obs.reshape(t_len * b, *rollout.obs.shape[2:])
    now = agent_cells(rollout, kind, size)
    after = np.concatenate([now[1:], cells(rollout.bootstrap_obs, kind, size)[None]], axis=0)
    goal = cells(flat, kind, size, which="goal").reshape(t_len, b)
    return now, np.where(rollout.terminated, goal, after), goal


def intrinsic_rewards(rollout, table: np.ndarray, kind: str, size: int) -> np.ndarray:
    """(T, B, m) φ(s') − φ(s) of every step of a rollout (:func:`step_cells`); 0 where the step limit cut an
    episode."""
    now, after, _ = step_cells(rollout, kind, size)
    r = table[after] - table[now]
    return np.where(rollout.truncated[..., None], 0.0, r).astype(np.float32)


def shaping_rewards(rollout, table: np.ndarray, kind: str, size: int, gamma: float, weight: float) -> np.ndarray:
    """(T, B) potential-based shaping F = γ Φ(s') − Φ(s) of every step, Φ(s, g) = −weight · ‖φ(s) − φ(g)‖.

    Ng, Harada and Russell (1999): a shaping term of this form leaves the optimal policies unchanged. Φ is 0
    on the goal's cell, so the step that ends an episode there gets −Φ(s) and the telescoping sum of an
    episode is −Φ(s_0). A step cut by the step limit gets 0 (:func:`step_cells`)."""
    now, after, goal = step_cells(rollout, kind, size)
    potential = lambda at: -weight * np.linalg.norm(table[at] - table[goal], axis=-1)
    f = gamma * potential(after) - potential(now)
    return np.where(rollout.truncated, 0.0, f).astype(np.float32)


def signed_rewards(r: np.ndarray) -> np.ndarray:
    """(…, m) rewards of the m eigenfunctions → (…, 2m): +φ_i's then −φ_i's, the eigenoptions' order."""
    return np.concatenate([r, -r], axis=-1)


def on_option_gae(rewards: np.ndarray, values: np.ndarray, bootstrap: np.ndarray, options: np.ndarray,
                  decisions: np.ndarray, bootstrap_decision: np.ndarray, done: np.ndarray, gamma: float,
                  lam: float) -> tuple[np.ndarray, np.ndarray]:
    """GAE of each eigenoption step over the rest of its segment, the τ steps of its one execution.

    rewards, values: (T, B, E) the eigenoptions' rewards and intrinsic values at s_t; bootstrap (B, E)
    their values after the last step; options (T, B) the active option's column in 0..E-1, or -1 for a
    task option; decisions (T, B) where the gate chose (a segment starts), bootstrap_decision (B,) whether
    it chooses after the last step; done (T, B) episode ends. A segment ends where the gate chooses next
    or the episode ends, and nothing is bootstrapped beyond it: the option's return is the rise of its φ
    over what is left of its execution. Returns the advantage and the return target (T, B) of the active
    eigenoption (0 at task-option steps)."""
    t_len, b, _ = rewards.shape
    adv, ret = np.zeros((t_len, b)), np.zeros((t_len, b))
    rows = np.arange(b)
    col = np.maximum(options, 0)
    running = np.zeros(b)
    for t in range(t_len - 1, -1, -1):
        last = t + 1 == t_len
        ends = done[t] | (bootstrap_decision if last else decisions[t + 1])
        v_next = bootstrap[rows, col[t]] if last else values[t + 1, rows, col[t]]
        v_now = values[t, rows, col[t]]
        delta = rewards[t, rows, col[t]] + gamma * np.where(ends, 0.0, v_next) - v_now
        running = delta + gamma * lam * np.where(ends, 0.0, running)
        mine = options[t] >= 0
        adv[t] = np.where(mine, running, 0.0)
        ret[t] = np.where(mine, running + v_now, 0.0)
        running = np.where(mine, running, 0.0)
    return adv, ret


def fixed_goals(room: Layout, count: int = 4) -> np.ndarray:
    """``count`` goal cells spread over the room (evenly spaced in the free cells' order), for per-cell maps."""
    free = room.free_flat
    return free[np.linspace(0, free.size - 1, count).round().astype(int)]


def _moves(room: Layout) -> np.ndarray:
    """(C, 4) the flat cell each action leads to from each free cell (a wall leaves the agent in place)."""
    from actors.fourrooms import ACTION_DELTAS

    n, free = room.size, room.free_flat
    nxt = free[:, None] + (ACTION_DELTAS[:, 0] * n + ACTION_DELTAS[:, 1])[None, :]
    return np.where(room.walls.ravel()[nxt], free[:, None], nxt)


def eigenpurpose_q(phi_e: np.ndarray, room: Layout, gamma: float, iters: int = 2000) -> np.ndarray:
    """(C, 4) optimal action values of one eigenpurpose, reward φ_e(s') − φ_e(s), in the deterministic room
    (value iteration; phi_e (n*n,) is the signed eigenfunction)."""
    nxt = _moves(room)
    row = room.cell_id  # flat cell -> index among the free cells
    reward = phi_e[nxt] - phi_e[room.free_flat][:, None]
    v = np.zeros(room.free_flat.size)
    for _ in range(iters):
        q = reward + gamma * v[row[nxt]]
        v_new = q.max(axis=1)
        if np.abs(v_new - v).max() < 1e-10:
            break
        v = v_new
    return reward + gamma * v[row[nxt]]


def optimum_reach(phi: np.ndarray, room: Layout, gamma: float) -> np.ndarray:
    """(2m,) per eigenoption (+φ_1..+φ_m, then −φ_1..−φ_m), the share of the free cells from which the greedy
    walk of its eigenpurpose's exact optimal policy at discount ``gamma`` reaches the eigenoption's maximum
    within 4·C steps. Below 1 the optimum itself stops on a local maximum of the discounted climb, which no
    training of the option can leave: an eigenfunction mixed or bent by learning can have such maxima where
    the exact one has none (docs/results.md, "Eigenoptions")."""
    signed = signed_rewards(phi)
    out = np.zeros(signed.shape[1])
    for j, top in enumerate(maxima(phi, room)):
        greedy = eigenpurpose_q(signed[:, j], room, gamma).argmax(1)
        out[j] = (greedy_walk(greedy, room, 4 * room.free_flat.size) == top).any(axis=0).mean()
    return out


def maxima(phi: np.ndarray, room: Layout) -> np.ndarray:
    """(2m,) the flat cell where each eigenoption's signed φ (phi (n*n, m)) is highest: where it leads."""
    free = room.free_flat
    return free[np.argmax(signed_rewards(phi)[free], axis=0)]


def optimal_shares(greedy: np.ndarray, phi: np.ndarray, room: Layout, gamma: float) -> np.ndarray:
    """Per eigenoption, the share of its cells where its greedy action is optimal for its eigenpurpose
    (within 1e-6 of the best value).

    greedy (E, G, C): each eigenoption's greedy action at every free cell (C, the room's order) for G goals;
    phi (n*n, m). Its cells are those where some action has a positive optimal value (Machado et al.'s
    initiation set: elsewhere the option would end)."""
    signed = signed_rewards(phi)
    shares = []
    for e in range(greedy.shape[0]):
        q = eigenpurpose_q(signed[:, e], room, gamma)
        best = q.max(axis=1)
        live = best > 1e-9
        taken = np.take_along_axis(q[None].repeat(greedy.shape[1], 0), greedy[e][..., None], axis=2)[..., 0]
        optimal = taken >= best[None] - 1e-6 * np.abs(best).max()
        shares.append(float(optimal[:, live].mean()) if live.any() else float("nan"))
    return np.array(shares)


def peaks(phi: np.ndarray, room: Layout) -> np.ndarray:
    """(n*n, 2m) bool: the free cells where no step raises each eigenoption's signed φ (phi (n*n, m)), its local
    maxima; walls are False. There an eigenoption has reached what its reward asks for: Machado et al. end it
    there, and learning leaves its steps there out (module docstring)."""
    signed = signed_rewards(phi)
    nxt, free = _moves(room), room.free_flat
    scale = 1e-6 * max(float(np.abs(signed).max()), 1e-12)
    out = np.zeros(signed.shape, dtype=bool)
    out[free] = (signed[nxt] - signed[free][:, None]).max(axis=1) <= scale  # (C, 4, 2m) rewards of each step
    return out


def raising_shares(greedy: np.ndarray, phi: np.ndarray, room: Layout) -> np.ndarray:
    """Per eigenoption, the share of its cells where its greedy step raises its intrinsic return: the cell the
    greedy action leads to (its intended move; a wall leaves the agent in place, which raises nothing) has a
    higher φ of the option's sign, r = ±(φ_i(s') − φ_i(s)) > 0.

    greedy (E, G, C) and phi (n*n, m) as in :func:`optimal_shares`. Its cells are those with a neighbour of
    higher signed φ: at a local maximum no single step raises the return, and the share leaves it out. Unlike
    ``optimal_shares`` this needs no discounting: it asks only that each step climbs, which the optimal policy
    of the eigenpurpose does everywhere except where it steps down to reach a higher peak."""
    signed = signed_rewards(phi)
    nxt, free = _moves(room), room.free_flat
    scale = 1e-6 * max(float(np.abs(signed).max()), 1e-12)
    top = peaks(phi, room)[free]
    shares = []
    for e in range(greedy.shape[0]):
        gain = signed[nxt, e] - signed[free, e][:, None]  # (C, 4): each action's reward
        live = ~top[:, e]
        taken = np.take_along_axis(gain[None].repeat(greedy.shape[1], 0), greedy[e][..., None], axis=2)[..., 0]
        shares.append(float((taken[:, live] > scale).mean()) if live.any() else float("nan"))
    return np.array(shares)


def greedy_walk(greedy: np.ndarray, room: Layout, steps: int) -> np.ndarray:
    """(steps + 1, C) the flat cells visited from each free cell by ``steps`` greedy steps; greedy (C,) the
    action at each free cell."""
    nxt = _moves(room)
    row = room.cell_id  # flat cell -> index among the free cells
    at = np.arange(room.free_flat.size)
    path = [at]
    for _ in range(steps):
        at = row[nxt[at, greedy[at]]]
        path.append(at)
    return room.free_flat[np.stack(path)]


def hitting_steps(probs: np.ndarray, room: Layout, target: int) -> np.ndarray:
    """(C,) the expected number of steps from each free cell to the flat cell ``target``, each action drawn
    from probs (C, A), the policy at each free cell, as an actor draws them. Exact, from the absorbing
    chain's linear system; a softmax policy gives every action some probability, so every cell reaches it."""
    nxt, row = _moves(room), room.cell_id
    c = room.free_flat.size
    moves = np.zeros((c, c))
    np.add.at(moves, (np.repeat(np.arange(c), nxt.shape[1]), row[nxt].ravel()), probs.ravel())
    keep = np.arange(c) != row[target]
    out = np.zeros(c)
    out[keep] = np.linalg.solve(np.eye(keep.sum()) - moves[np.ix_(keep, keep)], np.ones(keep.sum()))
    return out

"""Evaluation against the exact optimum: success rate and steps / optimal steps.

The policy's distributions depend on the observation alone, and an
observation on the agent's cell and the episode's goals alone. So the
evaluation first tabulates the gate and the options at every free cell for
each goal set its episodes drew (one batched forward pass), then steps the
episodes with table look-ups. Stepping the network instead costs a forward
pass per env step, and the few episodes that run to the step limit made
that most of an evaluation's time (docs/results.md, "Evaluation"). The draws
are those of :class:`actors.rollout.HierarchicalActor` acting on the same
envs: the same RNG, the same order.
"""

from __future__ import annotations

import numpy as np
import torch

from actors.fourrooms import FourRoomsVectorEnv
from actors.rollout import sample_probs

CHUNK = 4096  # table rows per forward pass: bounds the observations held at once


def _argmax_logp(logp: torch.Tensor) -> torch.Tensor:
    """log-probabilities of the one-hot distribution on each row's most likely entry (0 there, -inf elsewhere)."""
    best = torch.nn.functional.one_hot(logp.argmax(dim=-1), logp.shape[-1]).bool()
    return torch.zeros_like(logp).masked_fill(~best, float("-inf"))


class PolicyTable:
    """The gate's and the options' probabilities at every (goal set, free cell) of ``env``'s current episodes.

    ``greedy``: the one-hot distributions on the argmax instead.
    """

    @torch.no_grad()
    def __init__(self, model, env: FourRoomsVectorEnv, greedy: bool = False):
        room = env.room
        goal_sets, self.goal_set_of_env = np.unique(env.goals, axis=0, return_inverse=True)
        self.goal_set_of_env = self.goal_set_of_env.reshape(-1)
        cells = room.free_flat
        self.cells = cells.size
        self.row_of_cell = room.cell_id
        agent = np.tile(cells, len(goal_sets))
        goals = np.repeat(goal_sets, cells.size, axis=0)
        mode = _argmax_logp if greedy else (lambda logp: logp)
        gate, options = [], []
        for s in range(0, agent.size, CHUNK):
            x = model.preprocess(env._observe(agent[s:s + CHUNK], goals[s:s + CHUNK]))
            gate.append(mode(model.gate_logp(x)).exp().double())
            options.append(mode(model.option_logp(x)).exp().double())
        self.gate = torch.cat(gate).numpy()  # (rows, k)
        self.options = torch.cat(options).numpy()  # (rows, k, A)

    def rows(self, envs: np.ndarray, agent: np.ndarray) -> np.ndarray:
        """Table rows of envs ``envs`` with their agents on the flat cells ``agent``."""
        return self.goal_set_of_env[envs] * self.cells + self.row_of_cell[agent]


def evaluate(model, env_options: dict, episodes: int, option_duration: int, seed: int, greedy: bool = False,
             trace: dict | None = None) -> dict:
    """Run ``episodes`` episodes (one per env, all in one batch) with the policy as it acts.

    ``greedy``: act with the argmax of the gate and of the options instead
    (the usual deterministic evaluation; a greedy policy that loops never
    reaches the goal, so it can score worse than the stochastic one).

    ``ratio_to_optimal`` is mean steps / mean optimal steps, both over all
    episodes (an unfinished episode counts its step limit); the optimum is the
    BFS distance from each start to its nearest goal.

    ``trace``: a dict to fill with each episode's steps (``agent``, (T, episodes) flat cells before each
    step, and ``option``, the option acting), its ``length``, ``success`` and ``optimal`` steps; the
    episodes are the same with it as without (learner.diagnose's trap report reads it).
    """
    if option_duration < 1:
        raise ValueError(f"option_duration must be >= 1, got {option_duration}")
    env = FourRoomsVectorEnv(num_envs=episodes, **env_options)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    table = PolicyTable(model, env, greedy)
    first_opt = env._opt.copy()
    option = np.zeros(episodes, dtype=np.int64)
    age = np.zeros(episodes, dtype=np.int64)  # steps since the last decision
    done = np.zeros(episodes, dtype=bool)
    success = np.zeros(episodes, dtype=bool)
    length = np.zeros(episodes, dtype=np.int64)
    actions = np.zeros(episodes, dtype=np.int64)
    stops = model.ends_early
    limits = model.option_limits(option_duration)  # (k,) each option's τ, as the actor's
    steps = []  # (agent cells, options) before each step, kept for ``trace``
    for t in range(env.config.step_limit):
        live = np.flatnonzero(~done)
        rows = table.rows(live, env._agent[live])
        decide = (age[live] >= limits[option[live]]) | (t == 0)
        if decide.any():
            option[live[decide]] = sample_probs(rng, table.gate[rows[decide]])
            age[live[decide]] = 0
        actions[:] = 0
        actions[live] = sample_probs(rng, table.options[rows, option[live]])
        before = env.agent[live] if stops else None
        if trace is not None:
            steps.append((env.agent.astype(np.int32), option.astype(np.int16)))
        _, _, _, _, info = env.step(actions)
        age += 1
        if stops:  # as the actor: an eigenoption that did not climb ends (an ended episode's cell is the next
            # one's, but it is done and decides no more)
            age[live[model.stalled_cells(before, env.agent[live], option[live])]] = limits.max()
        if "episode" in info:
            new = info["_episode"] & ~done
            success[new] = info["episode"]["r"][new] > 0
            length[new] = info["episode"]["l"][new]
            done |= new
            if done.all():
                break
    if trace is not None:
        trace.update(agent=np.stack([a for a, _ in steps]), option=np.stack([o for _, o in steps]),
                     length=length.copy(), success=success.copy(), optimal=first_opt.copy())
    return {
        "success_rate": float(success.mean()),
        "mean_steps": float(length.mean()),
        "mean_optimal_steps": float(first_opt.mean()),
        "ratio_to_optimal": float(length.mean() / first_opt.mean()),
        "ratio_to_optimal_successes": (float(length[success].mean() / first_opt[success].mean())
                                       if success.any() else float("nan")),
    }


@torch.no_grad()
def cell_inputs(model, env_options: dict, goals: np.ndarray):
    """The room and the model's inputs with the agent at every free cell, for each goal of ``goals`` (flat
    cells; goal-major: row g * C + c is goal g, cell c, the room's order of free cells)."""
    from actors.fourrooms.observe import Observer

    room = FourRoomsVectorEnv(num_envs=1, **env_options).room
    cells = room.free_flat
    agent = np.tile(cells, goals.size)
    goal = np.repeat(goals, cells.size)[:, None].repeat(env_options.get("num_goals", 1), axis=1)
    return room, model.preprocess(Observer(env_options["obs"], room)(agent, goal))


@torch.no_grad()
def eigenoption_greedy(model, env_options: dict, goals: np.ndarray) -> np.ndarray:
    """(E, G, C) each eigenoption's greedy action at every free cell, for each of the G ``goals``."""
    room, x = cell_inputs(model, env_options, goals)
    greedy = model.option_logp(x).argmax(-1).numpy()  # (G*C, k): task options, then eigenoptions
    return greedy[:, model.k - model.eigenoptions:].T.reshape(-1, goals.size, room.num_free)


def eigenoption_quality(model, env_options: dict, phi: np.ndarray, gamma: float) -> dict:
    """Per eigenoption j, over 4 fixed goals (learner/eigenoptions.py): ``eigen<j>.optimal``, the share of its
    cells where its greedy action is optimal for its eigenpurpose (``optimal_shares``), and
    ``eigen<j>.raises``, the share where its greedy step raises its intrinsic reward (``raising_shares``)."""
    from .eigenoptions import fixed_goals, optimal_shares, raising_shares

    room = FourRoomsVectorEnv(num_envs=1, **env_options).room
    greedy = eigenoption_greedy(model, env_options, fixed_goals(room))
    out = {f"eigen{j}.optimal": float(share) for j, share in enumerate(optimal_shares(greedy, phi, room, gamma))}
    out.update({f"eigen{j}.raises": float(share) for j, share in enumerate(raising_shares(greedy, phi, room))})
    return out

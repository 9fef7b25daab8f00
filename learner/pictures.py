"""The learner's pictures for Rerun: the option map and an evaluation episode.

- :func:`option_map`: the gate's most likely option at every free cell, for
  the 4 fixed goals of ``learner.eigenoptions.fixed_goals`` (one forward
  pass over 4 × cells observations), drawn one room per goal: each cell in
  its option's colour (``plumbing.images.palette``: tab10's blue, orange,
  green, red, ... for options 0, 1, 2, 3, ...), walls grey, the goal white.
- :func:`eigenoption_field_image`: each eigenoption's greedy action at
  every free cell, for the first of those goals, one room per eigenoption:
  up blue, down orange, left green, right red, the top of its signed φ
  white (one more forward pass over the cells).
- :func:`episode_strip`: one episode of the policy as it acts (sampling the
  gate every τ steps and the options, with the same table look-ups as
  ``learner.evaluate``), from the same start and goal every time (a fixed
  seed), one frame per step, the agent drawn in the colour of the option
  acting. A long episode shows its first frames and its last.

:func:`log_pictures` logs the map at every evaluation and the strip every
``episode_every`` evaluations, and the eigenoptions' action fields at every
evaluation of a run whose eigenoptions have a φ.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from actors.fourrooms import FourRoomsVectorEnv
from actors.fourrooms.observe import AGENT, Observer
from actors.rollout import sample_probs
from plumbing.images import WALL, palette, tile

from .eigenoptions import fixed_goals, signed_rewards
from .evaluate import PolicyTable, cell_inputs, eigenoption_greedy

EPISODE_SEED = 12345  # the episode strip's start and goal: the same at every evaluation of a run
MAX_FRAMES = 40
FRAMES_PER_ROW = 10


@torch.no_grad()
def option_map(model, env_options: dict) -> tuple[np.ndarray, np.ndarray]:
    """(goals (G,) flat cells, chosen (G, C) the gate's argmax option at each free cell for each goal)."""
    room = FourRoomsVectorEnv(num_envs=1, **env_options).room
    goals = fixed_goals(room)
    _, x = cell_inputs(model, env_options, goals)
    return goals, model.gate_logp(x).argmax(-1).numpy().reshape(goals.size, room.num_free)


def option_map_image(model, env_options: dict) -> np.ndarray:
    """The option map as one (n, G·n + G − 1, 3) picture: the rooms side by side."""
    room = FourRoomsVectorEnv(num_envs=1, **env_options).room
    goals, chosen = option_map(model, env_options)
    colours = palette(model.k)
    # the goal white: red is an option's colour here
    return tile([_room_picture(room, colours[options], g) for g, options in zip(goals, chosen)])


def eigenoption_field_image(model, env_options: dict, phi: np.ndarray) -> np.ndarray:
    """Each eigenoption's greedy action at every free cell, for the first fixed goal, one room per eigenoption
    side by side (+φ_1, ..., +φ_m, −φ_1, ..., −φ_m): each cell in its action's colour (``palette(4)`` in the
    order of ``actors.fourrooms.ACTION_DELTAS``: up blue, down orange, left green, right red), walls grey,
    and the cell where the option's signed φ is highest, where it should lead, white."""
    room = FourRoomsVectorEnv(num_envs=1, **env_options).room
    greedy = eigenoption_greedy(model, env_options, fixed_goals(room)[:1])[:, 0]  # (E, C)
    signed, colours = signed_rewards(phi), palette(4)
    return tile([_room_picture(room, colours[actions], room.free_flat[np.argmax(signed[room.free_flat, e])])
                 for e, actions in enumerate(greedy)])


def _room_picture(room, free_colours: np.ndarray, marked: int) -> np.ndarray:
    """(n, n, 3): the free cells in ``free_colours`` (C, 3), the walls grey, the flat cell ``marked`` white."""
    flat = np.empty((room.size * room.size, 3), dtype=np.uint8)
    flat[:] = WALL
    flat[room.free_flat] = free_colours
    flat[marked] = AGENT
    return flat.reshape(room.size, room.size, 3)


def episode(model, env_options: dict, option_duration: int, seed: int = EPISODE_SEED):
    """One episode as it acts: (agent cells (T + 1,), options (T,), goals, success)."""
    env = FourRoomsVectorEnv(num_envs=1, **env_options)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    table = PolicyTable(model, env)
    goals = env.goals[0].copy()
    cells, options = [int(env.agent[0])], []
    limits = model.option_limits(option_duration)  # (k,) each option's τ, as the actor's
    option, age, success = 0, int(limits.max()), False
    for _ in range(env.config.step_limit):
        row = table.rows(np.zeros(1, dtype=np.int64), env.agent)
        if age >= limits[option]:
            option, age = int(sample_probs(rng, table.gate[row])[0]), 0
        action = sample_probs(rng, table.options[row, [option]])
        before = env.agent
        _, reward, terminated, truncated, info = env.step(action)
        options.append(option)
        age += 1
        if terminated[0] or truncated[0]:
            cells.append(int(info["final_agent"][0]))
            success = bool(reward[0] > 0)
            break
        cells.append(int(env.agent[0]))
        if model.stalled_cells(before, env.agent, np.array([option]))[0]:
            age = int(limits.max())  # as the actor: an option that stalled ends (eigen_stop, task_stop)
    return np.array(cells), np.array(options), goals, success


def episode_strip(model, env_options: dict, option_duration: int, seed: int = EPISODE_SEED) -> np.ndarray:
    """The episode's frames in rows of :data:`FRAMES_PER_ROW`, at most :data:`MAX_FRAMES` (the first ones and
    the last); the agent in the colour of the option acting (the last option on the final frame)."""
    room = FourRoomsVectorEnv(num_envs=1, **env_options).room
    cells, options, goals, _ = episode(model, env_options, option_duration, seed)
    shown = np.arange(cells.size)
    if shown.size > MAX_FRAMES:
        shown = np.concatenate([shown[:MAX_FRAMES - 1], shown[-1:]])
    frames = Observer("rgb", room)(cells[shown], np.repeat(goals[None], shown.size, axis=0))
    colours = palette(model.k)
    acting = options[np.minimum(shown, options.size - 1)] if options.size else np.zeros(shown.size, int)
    rows, cols = np.divmod(cells[shown], room.size)
    frames[np.arange(shown.size), rows, cols] = colours[acting]
    return tile(frames, FRAMES_PER_ROW)


def log_pictures(telemetry, learner, evaluation: int, episode_every: int) -> float:
    """Log the option map, the eigenoptions' action fields (when they have a φ), and every
    ``episode_every``-th evaluation (0: never) the episode strip; returns the seconds it took."""
    if not telemetry.enabled:
        return 0.0
    t0 = time.perf_counter()
    stamp = {"update": learner.updates, "env_steps": learner.env_steps}
    telemetry.image("images/option_map", option_map_image(learner.model, learner.env_options), **stamp)
    if learner.model.eigenoptions and learner.phi is not None:
        telemetry.image("images/eigenoptions", eigenoption_field_image(learner.model, learner.env_options,
                                                                       learner.phi), **stamp)
    if episode_every and evaluation % episode_every == 0:
        strip = episode_strip(learner.model, learner.env_options, learner.cfg.option_duration,
                              EPISODE_SEED + learner.cfg.seed)
        telemetry.image("images/episode", strip, **stamp)
    return time.perf_counter() - t0

"""One four-room environment as a ``gymnasium.Env``.

Actions: 0 up, 1 down, 2 left, 3 right; moving into a wall leaves the agent in
place. Reward +1 when the agent steps onto a goal, which terminates the
episode; reaching ``max_steps`` truncates it. The batched twin in
:mod:`actors.fourrooms.vector` follows exactly the same rules.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .config import RoomConfig
from .graph import ACTION_DELTAS, optimal_steps
from .observe import Observer, observation_space


class FourRoomsEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: str | None = "rgb_array", **options: Any):
        self.config = RoomConfig(**options)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.room = self.config.room()
        g = self.config.num_goals
        self.observation_space = observation_space(self.config.obs, self.room, g)
        self.action_space = spaces.Discrete(4)
        self._observe = Observer(self.config.obs, self.room)
        self._render = Observer("rgb", self.room)
        n = self.room.size
        self._moves = [int(dr * n + dc) for dr, dc in ACTION_DELTAS]
        self._free = (~self.room.walls.ravel()).tolist()
        self._limit = self.config.step_limit
        self._agent = -1
        self._goals: tuple[int, ...] = ()

    # state ---------------------------------------------------------------
    @property
    def agent_cell(self) -> tuple[int, int]:
        return divmod(self._agent, self.room.size)

    @property
    def goal_cells(self) -> tuple[tuple[int, int], ...]:
        return tuple(divmod(g, self.room.size) for g in self._goals)

    def _obs(self) -> np.ndarray:
        return self._observe(np.array([self._agent]), np.array([self._goals]))[0]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self.config.mode == "deterministic":
            start, goals = self.config.fixed_cells()
            self._agent = self.room.flat(*start)
            self._goals = tuple(self.room.flat(*c) for c in goals)
        else:
            ids = self.np_random.choice(self.room.num_free, size=self.config.num_goals + 1, replace=False)
            flat = self.room.free_flat[ids]
            self._agent, self._goals = int(flat[0]), tuple(int(v) for v in flat[1:])
        self._t = 0
        self._opt = int(optimal_steps(self.room, np.array([self._agent]), np.array([self._goals]))[0])
        return self._obs(), {"optimal_steps": self._opt}

    def step(self, action):
        if self._agent < 0:
            raise RuntimeError("call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"action must be an int in [0, 4), got {action!r}")
        new = self._agent + self._moves[int(action)]
        if self._free[new]:
            self._agent = new
        self._t += 1
        terminated = self._agent in self._goals
        truncated = not terminated and self._t >= self._limit
        reward = 1.0 if terminated else 0.0
        info: dict[str, Any] = {}
        if terminated or truncated:
            info["episode"] = {"r": reward, "l": self._t, "optimal_steps": self._opt}
        return self._obs(), reward, terminated, truncated, info

    def render(self) -> np.ndarray:
        """The rgb frame (n×n×3 uint8) of the current state."""
        return self._render(np.array([self._agent]), np.array([self._goals]))[0]

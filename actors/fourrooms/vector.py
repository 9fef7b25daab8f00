"""B four-room environments stepped together with numpy.

This is what the actors run. It implements gymnasium's ``VectorEnv`` API with
same-step autoreset: when an episode ends, ``step`` already returns the first
observation of the next episode, the last observation of the finished one is in
``infos["final_obs"]`` (rows masked by ``infos["_final_obs"]``), and its
statistics in ``infos["episode"]`` (``r`` return, ``l`` length,
``optimal_steps`` the BFS distance from its start to its nearest goal), and
the hash of its last state in ``infos["final_state_hash"]`` and its last agent
cell (flat index) in ``infos["final_agent"]`` (rows masked by ``_final_agent``).

Agent view, for the spectral worker's state-graph edges: ``agent`` is each
env's agent cell (read it before and after ``step``; for a finished env the
cell after is ``infos["final_agent"]``, not the new episode's start), and
``agent_edges(before, after)`` turns such cells into the distinct edges, with
``agent_hash`` hashes and goal-free ``Observer.agent`` observations (of
``single_agent_observation_space``). The goal never changes within an
episode, so edges between full states would split the graph into one copy of
the room per goal; between agent cells they make one room.

The state is two integer arrays of flat cell indices (agent (B,), goals
(B, G)), so a step is a handful of vectorised array operations whatever B is.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .config import RoomConfig
from .graph import ACTION_DELTAS, agent_hash, optimal_steps, state_hash
from .observe import Observer, agent_observation_space, observation_space


class FourRoomsVectorEnv(VectorEnv):
    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"]}

    def __init__(self, num_envs: int = 1, render_mode: str | None = "rgb_array", **options: Any):
        if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.config = RoomConfig(**options)
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.room = room = self.config.room()
        g = self.config.num_goals
        self.single_observation_space = observation_space(self.config.obs, room, g)
        self.single_agent_observation_space = agent_observation_space(self.config.obs, room)
        self.single_action_space = spaces.Discrete(4)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._observe = Observer(self.config.obs, room)
        self._render = Observer("rgb", room)
        n = room.size
        self._moves = (ACTION_DELTAS[:, 0] * n + ACTION_DELTAS[:, 1]).astype(np.int64)
        self._free = ~room.walls.ravel()
        self._limit = self.config.step_limit
        self._agent = np.full(num_envs, -1, dtype=np.int64)
        self._goals = np.full((num_envs, g), -1, dtype=np.int64)
        self._t = np.zeros(num_envs, dtype=np.int64)
        self._opt = np.zeros(num_envs, dtype=np.int64)
        self._np_random, self._np_random_seed = seeding.np_random(None)
        if self.config.mode == "deterministic":
            start, goals = self.config.fixed_cells()
            self._fixed = (room.flat(*start), np.array([room.flat(*c) for c in goals], dtype=np.int64))

    # state, read-only views for the actor ------------------------------------
    @property
    def agent(self) -> np.ndarray:
        """(B,) flat cell index of each agent."""
        return self._agent.copy()

    @property
    def goals(self) -> np.ndarray:
        """(B, G) flat cell indices of each env's goals."""
        return self._goals.copy()

    def state_hashes(self) -> np.ndarray:
        """(B,) stable uint64 hash of each env's current state."""
        return state_hash(self.room.size, self._agent, self._goals)

    def agent_edges(self, before, after) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The distinct agent-cell transitions among ``before[i] -> after[i]`` (flat cells, any shape).

        Returns (hash_s, hash_next, obs, next_obs): ``agent_hash`` hashes and agent-view
        observations of each distinct (cell, next cell) pair, in order of first occurrence.
        """
        a0 = np.asarray(before, dtype=np.int64).reshape(-1)
        a1 = np.asarray(after, dtype=np.int64).reshape(-1)
        if a0.shape != a1.shape:
            raise ValueError(f"before and after must have the same size, got {a0.size} and {a1.size}")
        _, first = np.unique(a0 * self.room.size ** 2 + a1, return_index=True)
        first.sort()
        a0, a1, n = a0[first], a1[first], self.room.size
        return agent_hash(n, a0), agent_hash(n, a1), self._observe.agent(a0), self._observe.agent(a1)

    # episodes ----------------------------------------------------------------
    def _begin(self, idx: np.ndarray) -> None:
        """Start new episodes in the envs ``idx``."""
        if self.config.mode == "deterministic":
            self._agent[idx], self._goals[idx] = self._fixed
        else:
            flat = self.room.free_flat[self._draw_distinct(idx.size, self.config.num_goals + 1)]
            self._agent[idx], self._goals[idx] = flat[:, 0], flat[:, 1:]
        self._t[idx] = 0
        self._opt[idx] = optimal_steps(self.room, self._agent[idx], self._goals[idx])

    def _draw_distinct(self, count: int, k: int) -> np.ndarray:
        """(count, k) cell ids, distinct within each row, uniform over such rows."""
        n, rng = self.room.num_free, self._np_random
        ids = rng.integers(n, size=(count, k))
        bad = np.arange(count)
        while bad.size:
            rows = np.sort(ids[bad], axis=1)
            bad = bad[(rows[:, 1:] == rows[:, :-1]).any(axis=1)]
            ids[bad] = rng.integers(n, size=(bad.size, k))
        return ids

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        self._begin(np.arange(self.num_envs))
        obs = self._observe(self._agent, self._goals)
        return obs, {"optimal_steps": self._opt.copy(), "_optimal_steps": np.ones(self.num_envs, bool)}

    def step(self, actions):
        if self._agent[0] < 0:
            raise RuntimeError("call reset() before step()")
        a = self._check_actions(actions)
        new = self._agent + self._moves[a]
        np.copyto(self._agent, new, where=self._free[new])
        self._t += 1
        if self._goals.shape[1] == 1:
            terminated = self._agent == self._goals[:, 0]
        else:
            terminated = (self._goals == self._agent[:, None]).any(axis=1)
        truncated = (self._t >= self._limit) & ~terminated
        rewards = terminated.astype(np.float32)
        done = terminated | truncated
        infos: dict[str, Any] = {}
        if done.any():
            infos = self._finish(np.flatnonzero(done), done, rewards)
        return self._observe(self._agent, self._goals), rewards, terminated, truncated, infos

    def _finish(self, idx: np.ndarray, done: np.ndarray, rewards: np.ndarray) -> dict[str, Any]:
        final = np.zeros((self.num_envs, *self.single_observation_space.shape), self.single_observation_space.dtype)
        final[idx] = self._observe(self._agent[idx], self._goals[idx])
        final_hash = np.zeros(self.num_envs, dtype=np.uint64)
        final_hash[idx] = state_hash(self.room.size, self._agent[idx], self._goals[idx])
        final_agent = np.where(done, self._agent, -1)
        zero = np.zeros(self.num_envs, dtype=np.int64)
        episode = {
            "r": np.where(done, rewards, 0).astype(np.float32),
            "l": np.where(done, self._t, zero),
            "optimal_steps": np.where(done, self._opt, zero),
        }
        self._begin(idx)
        return {"final_obs": final, "_final_obs": done, "final_state_hash": final_hash, "_final_state_hash": done,
                "final_agent": final_agent, "_final_agent": done, "episode": episode, "_episode": done}

    def _check_actions(self, actions) -> np.ndarray:
        a = np.asarray(actions)
        if a.shape != (self.num_envs,):
            raise ValueError(f"actions must have shape ({self.num_envs},), got {a.shape}")
        if a.dtype.kind not in "iu":
            raise ValueError(f"actions must be integers, got dtype {a.dtype}")
        if a.min() < 0 or a.max() > 3:
            raise ValueError(f"actions must lie in [0, 4), got values in [{a.min()}, {a.max()}]")
        return a

    def render(self) -> np.ndarray:
        """(B, n, n, 3) uint8 rgb frames of all envs."""
        return self._render(self._agent, self._goals)

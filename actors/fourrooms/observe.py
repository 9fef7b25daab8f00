"""Observation spaces and builders for the three observation kinds.

Builders take flat cell indices, so the same code serves one env (B=1) and the
batched env. Colours follow the thesis' screens: black floor, grey walls, the
agent a white square, goals red squares.

The agent view (``agent_observation_space``, ``Observer.agent``) is the same
observation without the goals: ``coords`` the agent's (row, col), ``onehot``
the agent plane alone, ``rgb`` the frame with no red squares. It is what the
actors send the spectral worker, whose graph is over agent cells (see
``actors/service.py``).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from .layout import Layout

WALL = np.array([128, 128, 128], dtype=np.uint8)
AGENT = np.array([255, 255, 255], dtype=np.uint8)
GOAL = np.array([255, 0, 0], dtype=np.uint8)


def observation_space(kind: str, room: Layout, num_goals: int) -> spaces.Space:
    n = room.size
    if kind == "coords":
        return spaces.Box(0, n - 1, shape=(2 + 2 * num_goals,), dtype=np.int64)
    if kind == "onehot":
        return spaces.Box(0, 1, shape=(2, n, n), dtype=np.uint8)
    if kind == "rgb":
        return spaces.Box(0, 255, shape=(n, n, 3), dtype=np.uint8)
    raise ValueError(f"unknown observation kind {kind!r}")


def agent_observation_space(kind: str, room: Layout) -> spaces.Space:
    """The space of the goal-free agent view: (2,) int64, (1, n, n) uint8 or (n, n, 3) uint8."""
    n = room.size
    if kind == "coords":
        return spaces.Box(0, n - 1, shape=(2,), dtype=np.int64)
    if kind == "onehot":
        return spaces.Box(0, 1, shape=(1, n, n), dtype=np.uint8)
    if kind == "rgb":
        return spaces.Box(0, 255, shape=(n, n, 3), dtype=np.uint8)
    raise ValueError(f"unknown observation kind {kind!r}")


class Observer:
    """Turns (agent, goals) flat indices into observations of one kind."""

    def __init__(self, kind: str, room: Layout):
        self.kind = kind
        n = room.size
        self._n = n
        self._coords = np.stack([np.arange(n * n) // n, np.arange(n * n) % n], axis=1)
        self._background = np.where(room.walls[..., None], WALL, np.zeros(3, np.uint8))
        self._build = {"coords": self._coords_obs, "onehot": self._onehot_obs, "rgb": self._rgb_obs}[kind]

    def __call__(self, agent: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """agent: (B,) int; goals: (B, G) int; returns (B, *obs_shape)."""
        return self._build(agent, goals)

    def agent(self, agent: np.ndarray) -> np.ndarray:
        """The agent view, without goals: agent (B,) int; returns (B, *agent_observation_space.shape)."""
        agent = np.asarray(agent, dtype=np.int64).reshape(-1)
        b, n = agent.size, self._n
        if self.kind == "coords":
            return self._coords[agent]
        if self.kind == "onehot":
            out = np.zeros((b, n * n), dtype=np.uint8)
            out[np.arange(b), agent] = 1
            return out.reshape(b, 1, n, n)
        out = np.empty((b, n * n, 3), dtype=np.uint8)
        out[:] = self._background.reshape(1, n * n, 3)
        out[np.arange(b), agent] = AGENT
        return out.reshape(b, n, n, 3)

    def _coords_obs(self, agent, goals):
        b, g = goals.shape
        out = np.empty((b, 2 + 2 * g), dtype=np.int64)
        out[:, :2] = self._coords[agent]
        out[:, 2:] = self._coords[goals].reshape(b, 2 * g)
        return out

    def _onehot_obs(self, agent, goals):
        b, nn = agent.shape[0], self._n * self._n
        out = np.zeros((b, 2 * nn), dtype=np.uint8)
        rows = np.arange(b)
        out[rows, agent] = 1
        out[rows[:, None], nn + goals] = 1
        return out.reshape(b, 2, self._n, self._n)

    def _rgb_obs(self, agent, goals):
        b, nn = agent.shape[0], self._n * self._n
        out = np.empty((b, nn, 3), dtype=np.uint8)
        out[:] = self._background.reshape(1, nn, 3)
        rows = np.arange(b)
        out[rows[:, None], goals] = GOAL
        out[rows, agent] = AGENT
        return out.reshape(b, self._n, self._n, 3)

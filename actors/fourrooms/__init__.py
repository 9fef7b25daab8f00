"""The four-room world of the thesis: layouts, exact graph, single and batched envs."""

from .config import MODES, OBS_KINDS, RoomConfig, WorldConfig
from .env import FourRoomsEnv
from .graph import ACTION_DELTAS, adjacency, agent_hash, distances, laplacian, optimal_steps, state_hash
from .layout import LAYOUTS, Layout, make_layout
from .vector import FourRoomsVectorEnv

__all__ = [
    "ACTION_DELTAS", "LAYOUTS", "MODES", "OBS_KINDS", "FourRoomsEnv", "FourRoomsVectorEnv", "Layout",
    "RoomConfig", "WorldConfig", "adjacency", "agent_hash", "distances", "laplacian", "make_layout", "optimal_steps",
    "state_hash",
]

"""The one set of environment options, shared by the single and batched envs."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from plumbing.flags import setting

from .layout import LAYOUTS, Layout, make_layout

MODES = ("stochastic", "deterministic")
OBS_KINDS = ("coords", "onehot", "rgb")


@dataclass(frozen=True)
class RoomConfig:
    """Validated options of a four-room environment.

    size: grid side including the outer walls (even, >= 8; 13 for ``classic``;
        None picks 16 for ``thesis`` and 13 for ``classic``).
    mode: ``stochastic`` draws agent and goal(s) uniformly over distinct free
        cells at every reset; ``deterministic`` always uses ``start``/``goals``.
    obs: ``coords`` (agent row, col, then each goal's row, col; int64),
        ``onehot`` (2×n×n uint8 planes: agent, goals) or ``rgb`` (n×n×3 uint8).
    num_goals: number of goal cells; reaching any one ends the episode.
    max_steps: step limit of an episode (truncation); None means 10 × free cells,
        enough for a random walk to explore the room.
    start, goals: fixed (row, col) cells for deterministic mode; default the
        first free cell (top-left room) and the last free cells (bottom-right).
    rotate180: use the room turned by 180 degrees.
    """

    size: int | None = None
    mode: str = "stochastic"
    obs: str = "coords"
    layout: str = "thesis"
    num_goals: int = 1
    max_steps: int | None = None
    start: tuple[int, int] | None = None
    goals: tuple[tuple[int, int], ...] | None = None
    rotate180: bool = False

    def __post_init__(self) -> None:
        _choice("mode", self.mode, MODES)
        _choice("obs", self.obs, OBS_KINDS)
        _choice("layout", self.layout, LAYOUTS)
        room = self.room()  # validates size
        if not isinstance(self.num_goals, int) or not 1 <= self.num_goals < room.num_free:
            raise ValueError(f"num_goals must be an int in [1, {room.num_free - 1}], got {self.num_goals!r}")
        if self.max_steps is not None and (not isinstance(self.max_steps, int) or self.max_steps < 1):
            raise ValueError(f"max_steps must be a positive int or None, got {self.max_steps!r}")
        if self.mode == "stochastic" and (self.start is not None or self.goals is not None):
            raise ValueError("start/goals are fixed cells for mode='deterministic'; stochastic mode draws them")
        if self.mode == "deterministic":
            start, goals = self.fixed_cells()
            for label, cell in [("start", start), *[("goal", g) for g in goals]]:
                if not room.is_free(*cell):
                    raise ValueError(f"{label} cell {cell} is a wall or outside the {room.size}x{room.size} grid")
            if len(set(goals)) != len(goals) or start in goals:
                raise ValueError(f"start {start} and goals {goals} must be distinct cells")
            if len(goals) != self.num_goals:
                raise ValueError(f"got {len(goals)} goals but num_goals={self.num_goals}")

    def room(self) -> Layout:
        return make_layout(self.layout, self.size, self.rotate180)

    @property
    def step_limit(self) -> int:
        return self.max_steps if self.max_steps is not None else 10 * self.room().num_free

    def fixed_cells(self) -> tuple[tuple[int, int], tuple[tuple[int, int], ...]]:
        """Deterministic mode's start and goal cells, defaults filled in."""
        cells = [tuple(int(v) for v in c) for c in self.room().free_cells]
        start = tuple(self.start) if self.start is not None else cells[0]
        if self.goals is not None:
            goals = tuple(tuple(g) for g in self.goals)
        else:
            goals = tuple(c for c in reversed(cells) if c != start)[: self.num_goals]
        return start, goals


def _choice(name: str, value: object, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(allowed)}; got {value!r}")


@dataclass(frozen=True)
class WorldConfig:
    """The world every process of a run shares: the actors step it, the learner evaluates in it, and the
    spectral worker scores against its exact graph. Its flags (``--size``, ``--mode``, ``--obs``,
    ``--layout``, ``--max-steps``) and their ``EIGENHRL_<FLAG>`` variables are the same in each process."""

    size: int | None = setting(16, "grid side including the outer walls (even, >= 8; 13 for classic; "
                                   "none: 16 for thesis, 13 for classic)")
    mode: str = setting("stochastic", "stochastic: agent and goal drawn at every reset; deterministic: fixed",
                        choices=MODES)
    obs: str = setting("onehot", "observation: coords, onehot planes (agent, goal) or an rgb frame",
                       choices=OBS_KINDS)
    layout: str = setting("thesis", "thesis: the thesis' rooms of any even size; classic: Sutton et al.'s 13x13",
                          choices=LAYOUTS)
    max_steps: int | None = setting(None, "episode step limit (default: 10 x free cells)")
    train_max_steps: int | None = setting(None, "step limit of the training envs' episodes, the actors' (cut "
                                                "episodes are bootstrapped); evaluation keeps --max-steps. An env "
                                                "whose policy is stuck holds its batch share until the limit "
                                                "frees it (default: --max-steps)")

    def __post_init__(self) -> None:
        self.room_config()  # the room's own checks, with its messages
        if self.train_max_steps is not None and (not isinstance(self.train_max_steps, int)
                                                 or self.train_max_steps < 1):
            raise ValueError(f"train_max_steps must be a positive int or None, got {self.train_max_steps!r}")

    def room_config(self) -> RoomConfig:
        return RoomConfig(**self.env_options)

    @property
    def env_options(self) -> dict:
        """Keyword options of the single and batched envs, as evaluation runs them."""
        options = asdict(self)
        del options["train_max_steps"]
        return options

    @property
    def train_env_options(self) -> dict:
        """``env_options`` with the training envs' step limit."""
        options = self.env_options
        if self.train_max_steps is not None:
            options["max_steps"] = self.train_max_steps
        return options

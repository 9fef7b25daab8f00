"""Four-room grid layouts: which cells are walls.

A layout is an n×n boolean wall map that includes the outer walls. States are
cells, addressed either as (row, col) or as the flat index ``row * n + col``;
the free cells, in row-major order, are also numbered 0..N-1 ("cell ids"),
which is the node order of the exact graph in :mod:`actors.fourrooms.graph`.

``thesis`` is the room of the thesis: one horizontal and one vertical inner
wall crossing at row/column n//2, with a two-cell doorway in the middle of each
of the four wall arms (the doorway of an arm spanning cells lo..hi starts at
``lo + (hi - lo - 1) // 2``). This rule gives 177 free cells for n=16 and 1097
for n=36, and reproduces the Laplacian spectrum the thesis reports (for n=16,
λ2=0.02314, λ3=0.02355, λ9=0.302; for n=36, λ2=λ3=0.00288), which is how the
doorway positions were chosen.

``classic`` is the 13×13 four rooms of Sutton, Precup and Singh (1999), 104
free cells.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

LAYOUTS = ("thesis", "classic")

# Sutton, Precup & Singh (1999), "Between MDPs and semi-MDPs", figure 2.
_CLASSIC_MAP = """\
wwwwwwwwwwwww
w     w     w
w     w     w
w           w
w     w     w
w     w     w
ww wwww     w
w     www www
w     w     w
w     w     w
w           w
w     w     w
wwwwwwwwwwwww
"""


@dataclass(frozen=True, eq=False)
class Layout:
    """An immutable wall map plus the index tables every consumer needs."""

    name: str
    walls: np.ndarray  # (n, n) bool, True where a wall is

    def __post_init__(self) -> None:
        walls = np.array(self.walls, dtype=bool, copy=True)
        if walls.ndim != 2 or walls.shape[0] != walls.shape[1]:
            raise ValueError(f"layout {self.name!r}: wall map must be square, got shape {walls.shape}")
        if not (walls[0].all() and walls[-1].all() and walls[:, 0].all() and walls[:, -1].all()):
            raise ValueError(f"layout {self.name!r}: the outer border must be walls")
        walls.setflags(write=False)
        object.__setattr__(self, "walls", walls)
        free_flat = np.flatnonzero(~walls.ravel())
        cell_id = np.full(walls.size, -1, dtype=np.int64)
        cell_id[free_flat] = np.arange(free_flat.size)
        for arr in (free_flat, cell_id):
            arr.setflags(write=False)
        object.__setattr__(self, "free_flat", free_flat)
        object.__setattr__(self, "cell_id", cell_id)

    @property
    def size(self) -> int:
        return int(self.walls.shape[0])

    @property
    def num_free(self) -> int:
        return int(self.free_flat.size)

    @property
    def free_cells(self) -> np.ndarray:
        """(N, 2) int64 array of the free cells' (row, col), row-major."""
        n = self.size
        return np.stack([self.free_flat // n, self.free_flat % n], axis=1)

    def is_free(self, row: int, col: int) -> bool:
        n = self.size
        return 0 <= row < n and 0 <= col < n and not self.walls[row, col]

    def flat(self, row: int, col: int) -> int:
        return int(row) * self.size + int(col)

    def rotate180(self) -> Layout:
        """The same room turned by 180 degrees (cell (r, c) goes to (n-1-r, n-1-c))."""
        name = self.name[: -len("-rot180")] if self.name.endswith("-rot180") else self.name + "-rot180"
        return Layout(name, self.walls[::-1, ::-1])

    def to_text(self) -> str:
        return "".join("".join("w" if w else " " for w in row) + "\n" for row in self.walls)

    @classmethod
    def from_text(cls, name: str, text: str) -> Layout:
        rows = [line for line in text.splitlines() if line.strip()]
        width = max(len(r) for r in rows)
        walls = np.array([[ch == "w" for ch in r.ljust(width)] for r in rows], dtype=bool)
        return cls(name, walls)


def thesis_walls(n: int) -> np.ndarray:
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool):
        raise TypeError(f"size must be an int, got {type(n).__name__}")
    if n < 8 or n % 2:
        raise ValueError(f"size must be an even integer >= 8 for the thesis layout, got {n}")
    walls = np.zeros((n, n), dtype=bool)
    walls[[0, -1], :] = True
    walls[:, [0, -1]] = True
    w = n // 2
    walls[w, :] = True
    walls[:, w] = True
    for lo, hi in ((1, w - 1), (w + 1, n - 2)):
        door = lo + (hi - lo - 1) // 2
        walls[door : door + 2, w] = False  # doorway in the vertical wall
        walls[w, door : door + 2] = False  # doorway in the horizontal wall
    return walls


@lru_cache(maxsize=32)
def make_layout(layout: str = "thesis", size: int | None = 16, rotate180: bool = False) -> Layout:
    """Build (and cache: layouts are immutable) a named layout.

    ``classic`` only exists at 13×13, so its ``size`` must be 13 or None.
    """
    if layout == "thesis":
        size = 16 if size is None else size
        room = Layout(f"thesis{size}", thesis_walls(size))
    elif layout == "classic":
        if size not in (None, 13):
            raise ValueError(f"the classic layout is 13x13; got size={size} (pass size=13 or None)")
        room = Layout.from_text("classic13", _CLASSIC_MAP)
    else:
        raise ValueError(f"unknown layout {layout!r}; expected one of {', '.join(LAYOUTS)}")
    return room.rotate180() if rotate180 else room

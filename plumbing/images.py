"""Small RGB pictures for the telemetry: a categorical palette and tiling.

Pictures stay at one pixel per grid cell (a 16×16 room is a 16×16 image);
the viewer enlarges them with sharp pixels (``Telemetry.image``), so they
cost little to make, to log and to store.
"""

from __future__ import annotations

import numpy as np

WALL = (128, 128, 128)  # the rooms' grey (actors/fourrooms/observe.py)
GAP = (255, 255, 255)  # between tiles


def palette(count: int) -> np.ndarray:
    """(count, 3) uint8 distinct colours, the same for the same index in every picture
    (matplotlib's tab10, then tab20b and tab20c for more than ten)."""
    import matplotlib

    colours = [*matplotlib.colormaps["tab10"].colors, *matplotlib.colormaps["tab20b"].colors,
               *matplotlib.colormaps["tab20c"].colors]
    if count > len(colours):
        raise ValueError(f"at most {len(colours)} distinct colours, {count} asked")
    return (np.asarray(colours[:count]) * 255).round().astype(np.uint8)


def tile(images, columns: int | None = None, gap: int = 1, fill=GAP) -> np.ndarray:
    """Equal-sized (h, w, 3) images in a grid of ``columns`` (default: one row), ``gap`` pixels apart."""
    images = [np.asarray(i, dtype=np.uint8) for i in images]
    if not images:
        raise ValueError("nothing to tile")
    h, w, c = images[0].shape
    if any(i.shape != (h, w, c) for i in images):
        raise ValueError(f"images to tile must share one shape; got {sorted({i.shape for i in images})}")
    columns = len(images) if columns is None else max(1, min(columns, len(images)))
    rows = -(-len(images) // columns)
    out = np.empty((rows * h + (rows - 1) * gap, columns * w + (columns - 1) * gap, c), dtype=np.uint8)
    out[:] = np.asarray(fill, dtype=np.uint8)[:c]
    for k, image in enumerate(images):
        r, q = divmod(k, columns)
        out[r * (h + gap):r * (h + gap) + h, q * (w + gap):q * (w + gap) + w] = image
    return out

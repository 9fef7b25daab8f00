"""Heatmaps of learned against exact Laplacian eigenvectors over a room's grid.

The thesis shows its eigenfunctions as heatmaps over the four rooms (notably
the 3rd and 5th, for the room and for the room turned by 180 degrees). This
module provides the pieces:

- :func:`to_grid` / :func:`from_grid`: a vector over the free cells (cell-id
  order, row-major) to the n×n grid with walls as NaN, and back.
- :func:`align`: puts learned vectors in the exact eigenvectors' frame for
  display. A learned eigenvector is only defined up to sign, and inside a
  group of (near-)equal eigenvalues (``Spectrum.groups``) up to any rotation,
  so a raw side-by-side would show spurious differences. Each learned column
  is scaled to unit norm, then, for each group of the exact spectrum, the
  learned columns of that group are rotated onto the exact ones by the
  orthogonal Procrustes solution R = U Vᵀ of Fᵀ E = U S Vᵀ (for a group of
  one this is just the sign flip that makes the cosine positive). Only
  orthogonal maps inside a group are applied, so no information from the
  exact vectors leaks into what the learned span contains.
- :func:`plot_eigenvectors`: a PNG figure, rows = eigenvectors, two columns
  (exact, learned) per room, each row on one symmetric colour scale set by
  the exact vector; walls grey.
- :func:`log_heatmaps`: the same heatmaps, rendered to RGB with the same
  colour map, logged as ``rr.Image`` to a ``plumbing.telemetry.Telemetry``
  under ``<telemetry entity>/<entity>/<room>/v<j>/{exact,learned}``.

CLI (trains on the exact sampler of the deterministic room and of its
rotation, writes PNGs and, unless ``--rerun off``, ``<out>/heatmaps.rrd``):

    python -m spectral_worker.heatmaps --size 16 --iterations 200 --out runs/heatmaps

The scores it gave: docs/results.md, "Heatmaps".
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from actors.fourrooms import Layout

WALL_RGB = (0.5, 0.5, 0.5)
CMAP = "RdBu_r"
VALUE_CMAP = "viridis"  # values (spectral_worker/pvf.py) are not signed: a sequential map
THESIS_VECTORS = (3, 5)  # 1-based: the eigenvectors the thesis shows


# --------------------------------------------------------------------------- grid mapping

def to_grid(room: Layout, values) -> np.ndarray:
    """(N,) values over the free cells, or (N, d), to an (n, n) or (d, n, n) float grid, walls NaN."""
    v = np.asarray(values, dtype=np.float64)
    if v.shape[0] != room.num_free:
        raise ValueError(f"expected {room.num_free} values (the free cells of {room.name}), got {v.shape[0]}")
    n = room.size
    flat = np.full((n * n,) + v.shape[1:], np.nan)
    flat[room.free_flat] = v
    grid = flat.reshape((n, n) + v.shape[1:])
    return grid if v.ndim == 1 else np.moveaxis(grid, -1, 0)


def from_grid(room: Layout, grid) -> np.ndarray:
    """The inverse of :func:`to_grid` for one vector: (n, n) → (N,) in cell-id order."""
    g = np.asarray(grid, dtype=np.float64)
    if g.shape != (room.size, room.size):
        raise ValueError(f"expected a {room.size}x{room.size} grid, got {g.shape}")
    return g.ravel()[room.free_flat]


# --------------------------------------------------------------------------- alignment

def align(learned: np.ndarray, exact: np.ndarray, groups) -> np.ndarray:
    """Learned columns (N, d) turned onto the exact ones (N, ≥d): sign, or Procrustes within each group.

    ``groups`` are consecutive index ranges of near-equal eigenvalues
    (``Spectrum.groups``); a group that runs past d is cut at d. Columns are
    returned with unit norm, like the exact eigenvectors.
    """
    f = np.asarray(learned, dtype=np.float64)
    d = f.shape[1]
    e = np.asarray(exact, dtype=np.float64)[:, :d]
    f = f / np.maximum(np.linalg.norm(f, axis=0, keepdims=True), 1e-12)
    out = f.copy()
    covered = np.zeros(d, dtype=bool)
    for g in groups:
        idx = [j for j in g if j < d]
        if not idx:
            continue
        covered[idx] = True
        u, _, vt = np.linalg.svd(f[:, idx].T @ e[:, idx])
        out[:, idx] = f[:, idx] @ (u @ vt)
    for j in np.flatnonzero(~covered):  # not in any group given: sign only
        out[:, j] *= 1.0 if f[:, j] @ e[:, j] >= 0 else -1.0
    return out


# --------------------------------------------------------------------------- rendering

def _cmap(name: str = CMAP):
    import matplotlib

    return matplotlib.colormaps[name].with_extremes(bad=WALL_RGB)


def value_cmap():
    """The colour map of value heatmaps, walls grey."""
    return _cmap(VALUE_CMAP)


def _scale(v: np.ndarray) -> float:
    m = float(np.nanmax(np.abs(v))) if np.isfinite(v).any() else 1.0
    return m if m > 0 else 1.0


def render_rgb(grid: np.ndarray, vmax: float | None = None, cmap=None, vmin: float | None = None) -> np.ndarray:
    """(n, n) grid (NaN = wall) → (n, n, 3) uint8 through the heatmaps' colour map, symmetric around 0;
    or through ``cmap`` on [vmin, vmax] when ``vmin`` is given (values outside are clipped)."""
    vmax = _scale(grid) if vmax is None else vmax
    lo = -vmax if vmin is None else vmin
    scaled = np.clip((grid - lo) / max(vmax - lo, 1e-12), 0.0, 1.0)
    rgba = (cmap or _cmap())(np.ma.masked_invalid(scaled))
    return (np.asarray(rgba)[..., :3] * 255).round().astype(np.uint8)


def plot_eigenvectors(panels, indices, path, title: str | None = None) -> Path:
    """Write a PNG: one row per eigenvector in ``indices`` (0-based), columns exact | learned per panel.

    ``panels``: a sequence of (label, room, exact (N, ≥d), learned aligned (N, ≥d)).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    indices = list(indices)
    cols = 2 * len(panels)
    fig = Figure(figsize=(1.9 * cols + 0.6, 1.9 * len(indices) + 0.6))
    FigureCanvasAgg(fig)  # Agg, without touching pyplot's global backend
    axes = fig.subplots(len(indices), cols, squeeze=False)
    cmap = _cmap()
    for c, (label, room, exact, learned) in enumerate(panels):
        for r, j in enumerate(indices):
            ge, gl = to_grid(room, exact[:, j]), to_grid(room, learned[:, j])
            vmax = _scale(ge)
            for k, (kind, g) in enumerate((("exact", ge), ("learned", gl))):
                ax = axes[r, 2 * c + k]
                ax.imshow(np.ma.masked_invalid(g), cmap=cmap, vmin=-vmax, vmax=vmax, interpolation="nearest")
                ax.set_xticks([])
                ax.set_yticks([])
                if r == 0:
                    ax.set_title(f"{label}\n{kind}", fontsize=8)
                if c == 0 and k == 0:
                    mark = " *" if j + 1 in THESIS_VECTORS else ""
                    ax.set_ylabel(f"v{j + 1}{mark}", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", dpi=100)
    return path


def eigenfunction_image(room: Layout, spectrum, learned: np.ndarray) -> np.ndarray:
    """Exact eigenvectors 2..k in the top row, the learned ones (whitened, then :func:`align`-ed) below, one
    room each, one pixel per cell; each column on the symmetric colour scale of its exact vector."""
    from plumbing.images import tile

    from .spectrum import whiten

    f = np.asarray(learned, dtype=np.float64)
    try:
        f = whiten(f)
    except np.linalg.LinAlgError:  # rank-deficient outputs: shown as they are
        pass
    aligned = align(f, spectrum.vectors, spectrum.groups)
    exact, shown = [], []
    for j in range(1, f.shape[1]):  # the first is the constant
        ge = to_grid(room, spectrum.vectors[:, j])
        vmax = _scale(ge)
        exact.append(render_rgb(ge, vmax))
        shown.append(render_rgb(to_grid(room, aligned[:, j]), vmax))
    return tile(exact + shown, columns=len(exact))


def log_eigenfunctions(telemetry, evaluation, **timelines) -> float:
    """Log the heatmaps of an ``ExactEvaluation``'s last outputs as ``images/eigenfunctions``; returns the
    seconds it took (0 with telemetry off or outputs not finite)."""
    f = evaluation.outputs
    if not telemetry.enabled or f is None or not np.isfinite(f).all():
        return 0.0
    t0 = time.perf_counter()
    telemetry.image("images/eigenfunctions", eigenfunction_image(evaluation.room, evaluation.spectrum, f),
                    **timelines)
    return time.perf_counter() - t0


def log_heatmaps(telemetry, label: str, room: Layout, exact: np.ndarray, learned: np.ndarray, indices,
                 entity: str = "heatmaps", update: int | None = None) -> int:
    """Log exact and learned heatmaps as RGB images; returns how many were handed to telemetry.

    Through ``Telemetry.image``, on the same timelines as its scalars; like
    all telemetry it never raises (failures are counted in ``telemetry.failures``).
    """
    if not telemetry.enabled:
        return 0
    logged = 0
    for j in indices:
        ge = to_grid(room, exact[:, j])
        vmax = _scale(ge)
        for kind, values in (("exact", exact[:, j]), ("learned", learned[:, j])):
            name = f"{entity}/{label}/v{j + 1}/{kind}"
            rgb = render_rgb(to_grid(room, values), vmax)
            telemetry.image(name, rgb, update=update)  # never raises: failures are counted there
            logged += 1
    return logged


# --------------------------------------------------------------------------- training + CLI

def learn_room(room: Layout, iterations: int, k: int, method: str = "thesis", seed: int = 0, obs: str = "coords",
               log_every: int = 0, batch: int | None = None, hidden=None):
    """Train on the room's exact sampler; return (spectrum, learned whitened (N, k), aligned (N, k), score)."""
    from .cluster import spectral_config
    from .spectrum import exact_spectrum, score, whiten
    from .train import ExactSampler, SpectralTrainer

    sampler = ExactSampler(room, obs)
    trainer = SpectralTrainer(obs, sampler.obs.shape[1:], room.size, spectral_config(
        method, k=k, seed=seed, state_batch=batch, edge_batch=batch, hidden=tuple(hidden) if hidden else None))
    for i in range(iterations):
        info = trainer.step(sampler)
        if log_every and (i + 1) % log_every == 0:
            print(f"  [{room.name}] {i + 1}/{iterations} loss {info['loss']:.4f}", flush=True)
    spectrum = exact_spectrum(room)
    learned = whiten(trainer.evaluate_on(sampler.obs))
    return spectrum, learned, align(learned, spectrum.vectors, spectrum.groups), score(learned, spectrum)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m spectral_worker.heatmaps", description=__doc__.split("\n\n")[0])
    p.add_argument("--size", type=int, default=16, help="grid size n of the thesis room")
    p.add_argument("--layout", default="thesis", choices=("thesis", "classic"))
    p.add_argument("--iterations", type=int, default=200)
    p.add_argument("--k", type=int, default=8, help="eigenvectors learned (the constant included)")
    p.add_argument("--vectors", default=None,
                   help="1-based eigenvectors to show, comma-separated (default 2..k; the thesis shows 3 and 5)")
    p.add_argument("--method", default="thesis", help="thesis, spectralnet, allo or adam")
    p.add_argument("--obs", default="coords", choices=("coords", "onehot", "rgb"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--batch", type=int, default=512, help="state and edge batch")
    p.add_argument("--hidden", default="128,128,128", help="hidden widths (tanh MLP)")
    p.add_argument("--rerun", default="save", help="save (<out>/heatmaps.rrd) or off")
    p.add_argument("--log-every", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", default="runs/heatmaps")
    args = p.parse_args(argv)

    import torch

    from actors.fourrooms import make_layout

    torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    vectors = [int(v) for v in args.vectors.split(",")] if args.vectors else list(range(2, args.k + 1))
    if any(v < 1 or v > args.k for v in vectors):
        raise SystemExit(f"--vectors must lie in 1..{args.k}")
    indices = [v - 1 for v in vectors]
    size = args.size if args.layout == "thesis" else None
    telemetry = None
    if args.rerun != "off":
        from plumbing.telemetry import Telemetry

        # its own recording, not a run's: no run layout, and a second call overwrites the first
        telemetry = Telemetry(f"heatmaps-{args.layout}{args.size}-{args.seed}", "heatmaps", "spectral",
                              sink=args.rerun, run_dir=out, blueprint="none", restarts=False)
    panels, paths = [], []
    for rotate in (False, True):
        room = make_layout(args.layout, size, rotate180=rotate)
        t0 = time.perf_counter()
        spectrum, _, aligned, sc = learn_room(room, args.iterations, args.k, args.method, args.seed, args.obs,
                                              args.log_every, args.batch,
                                              [int(h) for h in args.hidden.split(",")] if args.hidden else None)
        label = room.name
        print(f"{label}: {args.iterations} iterations in {time.perf_counter() - t0:.1f}s, mean score "
              f"{sc['mean_score']:.3f}, per vector " + " ".join(f"{s:.2f}" for s in sc["per_vector"]))
        panels.append((label, room, spectrum.vectors, aligned))
        paths.append(plot_eigenvectors([panels[-1]], indices, out / f"eigenvectors_{label}.png",
                                       title=f"{label}, {args.method}, {args.iterations} iterations"))
        if telemetry is not None:
            log_heatmaps(telemetry, label, room, spectrum.vectors, aligned, indices, update=args.iterations)
    paths.append(plot_eigenvectors(panels, indices, out / f"eigenvectors_{panels[0][0]}_both.png",
                                   title=f"room and 180° rotation, {args.method}, {args.iterations} iterations "
                                         f"(* = shown in the thesis)"))
    if telemetry is not None:
        telemetry.close()
        if telemetry.path is not None:
            paths.append(telemetry.path)
    for path in paths:
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

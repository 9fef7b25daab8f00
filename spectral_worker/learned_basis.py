"""The spectral network's functions as a state basis (for ``pvf.py``): read from a file, or trained here.

A network learns the eigenvectors of one of two Laplacians, depending on how its state batches are drawn:

- ``comb``: uniform states, as the spectral worker draws them: the covariance is FᵀF and the network
  learns the combinatorial L's eigenvectors, its first output the constant;
- ``lsym``: states in proportion to their degree (``ExactSampler(states="degree")``): the covariance is
  FᵀDF, the network learns the generalised eigenvectors L f = λ D f, which are D^-1/2 times L_sym's,
  and the basis is √d · F, which spans L_sym's first k eigenvectors when F is right.

A network trained here is saved as a weights frame under the output folder, named for everything that
shapes it (``cache_name``), beside a JSON file of how it was trained; a later run with the same settings
reads that frame instead of training again. Same settings and seed give the same weights (one torch
thread).
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from actors.fourrooms import Layout, adjacency

LAPLACIANS = ("comb", "lsym")
STATE_DRAWS = {"comb": "uniform", "lsym": "degree"}  # how each Laplacian's network draws its states


def degree_scale(room: Layout) -> np.ndarray:
    """(N,) √d of every cell: what turns the generalised eigenvectors into L_sym's."""
    return np.sqrt(np.asarray(adjacency(room).sum(axis=1)).ravel())


def ritz_basis(basis: np.ndarray, room: Layout, laplacian: str) -> np.ndarray:
    """A network's basis (``basis_of``) after the Rayleigh–Ritz step on the room's exact graph (ritz.py):
    ``comb``: its outputs, states weighted uniformly; ``lsym``: the outputs under the basis' √d, weighted
    by the degree (L f = λ D f), and √d back on the Ritz vectors. ValueError naming the problem where the
    step cannot be formed (non-finite or linearly dependent outputs)."""
    from .ritz import ritz

    if laplacian not in LAPLACIANS:
        raise ValueError(f"laplacian must be one of {', '.join(LAPLACIANS)}, got {laplacian!r}")
    w = adjacency(room).tocoo()
    keep = w.row < w.col
    scale = degree_scale(room)[:, None] if laplacian == "lsym" else np.ones((room.num_free, 1))
    r = ritz(basis / scale, w.row[keep], w.col[keep], weights=scale[:, 0] ** 2, edge_weights=w.data[keep])
    return basis @ r.rotation


def network_outputs(modules, obs) -> np.ndarray:
    """(N, k) float64 outputs of a spectral ``net`` and its Cholesky layer at the observations."""
    import torch

    net = modules["net"]
    with torch.no_grad():
        y = modules["chol"](net(net.preprocess(obs))).double().numpy()
    if not np.isfinite(y).all():
        raise ValueError("the spectral network gives non-finite outputs")
    return y


def basis_of(modules, params: dict, room: Layout) -> np.ndarray:
    """The network's basis at every cell's goal-free view: its outputs, times √d where its states were
    drawn by degree (``params["states"]``)."""
    from actors.fourrooms.observe import Observer

    if int(params["size"]) != room.size:
        raise ValueError(f"the network is for n={params['size']}, the room is n={room.size}")
    y = network_outputs(modules, Observer(params["obs"], room).agent(room.free_flat))
    return degree_scale(room)[:, None] * y if params.get("states") == "degree" else y


def from_frame(data: bytes, room: Layout) -> tuple[np.ndarray, dict]:
    """The basis of a weights frame (``EHRL`` bytes: the worker's ``weights.bin``, its ``now`` reply)."""
    from nets.spectral import build_spectral
    from protocol import Weights, decode
    from protocol.models import load_weights

    weights = decode(data, expect=Weights)
    params = weights.model.params
    modules = build_spectral(weights.model)
    load_weights(modules, weights)
    return basis_of(modules, params, room), {"version": int(weights.version), "k": int(params["k"]),
                                             "obs": params["obs"],
                                             "laplacian": "lsym" if params.get("states") == "degree" else "comb"}


def read_file(path: Path, room: Layout) -> tuple[np.ndarray, dict]:
    """The basis of the spectral network in ``path``: a weights frame (the worker's ``weights.bin``) or the
    worker's ``checkpoint.pt``; and what was read."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"--learned {path}: no such file (a spectral worker's weights.bin or checkpoint.pt)")
    data = path.read_bytes()
    try:
        if data[:4] == b"EHRL":
            y, info = from_frame(data, room)
            return y, {"source": str(path), **info}
        from torch import nn

        from plumbing import checkpoint

        try:
            state = checkpoint.load(path)
            trainer, params = state["trainer"], state["spec"]
        except Exception as exc:
            raise ValueError(f"neither a weights frame nor a spectral checkpoint ({type(exc).__name__}: {exc})") \
                from exc
        modules = nn.ModuleDict({"net": trainer.net, "chol": trainer.chol})
        return basis_of(modules, params, room), {"source": str(path), "version": int(trainer.iterations),
                                                 "k": int(params["k"]), "obs": params["obs"], "laplacian": "comb"}
    except ValueError as exc:
        if str(exc).startswith("--learned"):
            raise
        raise ValueError(f"--learned {path}: {exc}") from None


@dataclass(frozen=True)
class Training:
    """How a network is trained here: the thesis method on the room's exact graph, goal-free views."""

    laplacian: str = "comb"
    k: int = 50
    iterations: int = 3000
    batch: int | None = None  # states and edges per iteration; None: every state (pool) and edge once
    obs: str = "onehot"
    encoder: str = "flatten"
    hidden: tuple[int, ...] | None = None  # None: three layers of max(128, k)
    decay: float = 0.97
    decay_test: str = "reference"
    damping: float = 1e-2
    seed: int = 0

    def __post_init__(self) -> None:
        if self.laplacian not in LAPLACIANS:
            raise ValueError(f"laplacian must be one of {', '.join(LAPLACIANS)}, got {self.laplacian!r}")
        if self.k < 2 or self.iterations < 0 or (self.batch is not None and self.batch < 2):
            raise ValueError(f"bad training: k={self.k} (>= 2), iterations={self.iterations} (>= 0), "
                             f"batch={self.batch} (>= 2 or full)")

    @property
    def widths(self) -> tuple[int, ...]:
        # the outputs are a linear map of the last hidden layer: k of them need k - 1 widths and the constant
        return tuple(self.hidden) if self.hidden else (max(128, self.k),) * 3

    def cache_name(self) -> str:
        batch = "full" if self.batch is None else str(self.batch)
        hidden = "x".join(map(str, self.widths))
        return (f"learned_{self.laplacian}_k{self.k}_{self.obs}-{self.encoder}_h{hidden}_b{batch}_i{self.iterations}"
                f"_d{self.decay:g}{self.decay_test[0]}_e{self.damping:g}_s{self.seed}")


def train(room: Layout, t: Training, probe: Callable | None = None, probe_every: int = 0):
    """Train a network as ``t`` says; its modules, spec and what was measured. ``probe(iteration, basis)``
    (a dict) is called every ``probe_every`` iterations and at the end, with the basis at every cell."""
    from torch import nn

    from protocol.models import spectral_spec

    from .spectrum import exact_spectrum, score
    from .train import ExactSampler, SpectralConfig, SpectralTrainer

    sampler = ExactSampler(room, t.obs, agent_only=True, shuffled=t.batch is None, states=STATE_DRAWS[t.laplacian])
    states, edges = (sampler.state_pool_size, sampler.src.size) if t.batch is None else (t.batch, t.batch)
    cfg = SpectralConfig(k=t.k, state_batch=states, edge_batch=edges, hidden=t.widths, encoder=t.encoder,
                         decay=t.decay, decay_test=t.decay_test, damping=t.damping, seed=t.seed)
    trainer = SpectralTrainer(t.obs, sampler.obs.shape[1:], room.size, cfg)
    modules = nn.ModuleDict({"net": trainer.net, "chol": trainer.chol})
    spec = spectral_spec(t.obs, sampler.obs.shape[1:], room.size, t.k, t.widths, encoder=t.encoder)
    spec.params["states"] = STATE_DRAWS[t.laplacian]
    spectrum = exact_spectrum(room, normalized=t.laplacian == "lsym")
    curve, seconds = [], 0.0
    for i in range(1, t.iterations + 1):
        t0 = time.perf_counter()
        trainer.step(sampler)
        seconds += time.perf_counter() - t0
        if probe is not None and probe_every and (i % probe_every == 0 or i == t.iterations):
            y = basis_of(modules, spec.params, room)
            curve.append({"iteration": i, "seconds": round(seconds, 1),
                          "mean_score": float(score(y, spectrum)["mean_score"]), **probe(i, y)})
            print(f"network of {t.laplacian}, k={t.k}: iteration {i}/{t.iterations} ({seconds:.0f} s), mean score "
                  f"{curve[-1]['mean_score']:.4f}", file=sys.stderr, flush=True)
    y = basis_of(modules, spec.params, room)
    info = {"iterations": t.iterations, "seconds": round(seconds, 1),
            "mean_score": float(score(y, spectrum)["mean_score"]), "curve": curve}
    return modules, spec, info


def cached(room: Layout, t: Training, folder: Path, probe: Callable | None = None, probe_every: int = 0):
    """The basis of the network ``t`` describes and what is known of it: read from ``folder`` when a run
    with the same settings saved it there, else trained here and saved (the frame and a JSON file)."""
    from plumbing import checkpoint
    from protocol import encode
    from protocol.models import to_weights

    frame_path = Path(folder) / (t.cache_name() + ".bin")
    info_path = frame_path.with_suffix(".json")
    if frame_path.is_file() and info_path.is_file():
        y, _ = from_frame(frame_path.read_bytes(), room)
        return y, {**json.loads(info_path.read_text()), "source": str(frame_path), "cached": True}
    modules, spec, info = train(room, t, probe, probe_every)
    checkpoint.write_bytes(frame_path, encode(to_weights(modules, spec, t.iterations)))
    info = {"training": {**asdict(t), "hidden": list(t.widths)}, **info}
    checkpoint.write_bytes(info_path, (json.dumps(info, indent=1) + "\n").encode())
    return basis_of(modules, spec.params, room), {**info, "source": str(frame_path), "cached": False}


def ask_live(settings, key: str, room: Layout, timeout: float = 5.0) -> tuple[np.ndarray, dict]:
    """The basis of the network a running spectral worker serves on ``key`` (its ``weights/spectral/now``),
    asked once through a Zenoh session with ``settings`` (a ``ZenohSettings``)."""
    from plumbing.responder import Latest, ask_latest

    latest = Latest()
    try:
        session = settings.open()
    except Exception as exc:  # zenoh's own error type: no router to connect to, a bad endpoint
        raise ValueError(f"--live: cannot open a Zenoh session ({type(exc).__name__}: {exc})") from None
    try:
        ask_latest(session, key, latest, timeout)
    finally:
        session.close()
    frame = latest.take()
    if frame is None:
        raise ValueError(f"--live: no reply on {key} within {timeout:g} s (is a spectral worker running?)")
    try:
        y, info = from_frame(frame, room)
    except ValueError as exc:
        raise ValueError(f"--live: the reply on {key}: {exc}") from None
    return y, {"source": key, **info}

"""Accuracy of the learned Laplacian eigenvectors against the exact ones.

For each room (n=16 and n=36 thesis rooms with d=8, the 104-state classic
four rooms with d=50, from onehot planes read flat unless --encoder is given),
observation (coords, rgb), method (the thesis update,
SpectralNet, ALLO) and seed, a network is trained from uniform state and
edge batches of the deterministic room's exact graph, every method with the
same batches and iteration count (the same sample budget), then scored
(spectral_worker.spectrum.score): the block-aware mean |cos| over the first
d vectors, the strict score (only equal eigenvalues grouped: what an
eigenoption, which follows one vector, needs), the subspace similarity,
orthonormality error and eigenvalue error. Method ``limit`` is the thesis
update trained full batch on the exact graph; with it and ``thesis`` in the
same run, the thesis method's strict score is reported over the limit's.
``whitened`` scores the same outputs after an exact Gram-Schmidt over all
states, which separates the representation from the Cholesky layer's lag.
``ritz`` and ``ritz_strict`` score them after the Rayleigh–Ritz step on the
room's graph (spectral_worker/ritz.py, what the worker publishes), for every
method, the limit too; with thesis and limit in the run the thesis method's
Ritz strict score is also reported over the limit's Ritz strict score.
``--guard P`` trains P outputs more than the room's d, passes all of them to
the Ritz step and scores the first d (guard vectors; they did not help on
n=16, docs/results.md).

    python -m bench.spectral_accuracy                       # the full matrix (long: hours on 2 cores)
    python -m bench.spectral_accuracy --rooms n16 --obs coords --seeds 1
    python -m bench.spectral_accuracy --rooms n36 --obs rgb --workers 2   # seeds and methods in 2 processes
    python -m bench.spectral_accuracy --rooms n16 --obs coords --methods thesis,limit --seeds 1
"""

from __future__ import annotations

import argparse
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import torch

from actors.fourrooms import laplacian, make_layout
from bench.report import target, write
from nets.spectral import RGB_ENCODERS
from spectral_worker import ritz
from spectral_worker.spectrum import exact_spectrum, score, whiten
from spectral_worker.train import ExactSampler, SpectralConfig, SpectralTrainer

# name: (layout, size, d, iterations, batch, target). The n=36 room's smooth, nearly
# repeated first eigenvectors need larger batches to be told apart.
ROOMS = {
    "n16": ("thesis", 16, 8, 1500, 1024, 0.99),
    "n36": ("thesis", 36, 8, 1500, 4096, 0.97),
    "classic": ("classic", None, 50, 3000, 2048, 0.90),
}
# Per-room settings (flags override them). With d=50 the span is found early and what
# remains is rotating the columns inside it, which is slow: at decay 0.8 the rates fell too
# soon and the score froze, and a slower decay, the reference test and damping 1e-2 each
# raised it (docs/results.md, "Spectral defaults"). The classic room's onehot planes are
# read flat: the keypoints encoder reduces them to the agent's two coordinates, which brings
# back the degenerate start below (the limit froze at score 0.21; "Spectral accuracy").
# The classic room also runs each distinct state and edge of a batch once (2,048 draws of 104 states: 10x faster).
ROOM_SETTINGS = {"classic": {"decay": 0.97, "decay_test": "reference", "damping": 1e-2, "encoder": "flatten",
                             "distinct": True}}
# The classic room is scored with onehot inputs whatever --obs says: from two
# coordinates a freshly initialised MLP spans only a handful of independent
# functions (docs/results.md, "Spectral accuracy"), so 50 columns start degenerate;
# onehot planes give every state its own direction.
OBS_OVERRIDE = {"classic": "onehot"}
METHODS = ("thesis", "spectralnet", "allo")
# The thesis method trained full batch on the exact graph (every state and edge once per iteration): the
# limit that sampled batches are measured against, as their strict score over its strict score.
LIMIT = "limit"
STRICT_OF_LIMIT = 0.95


def room_settings(room_name: str, args) -> dict:
    """decay, decay_test, damping, encoder and distinct: the flag where given, else the room's setting, else
    SpectralConfig's."""
    room = ROOM_SETTINGS.get(room_name, {})
    return {name: room.get(name, getattr(SpectralConfig, name)) if getattr(args, name) is None else getattr(args, name)
            for name in ("decay", "decay_test", "damping", "encoder", "distinct")}


def run_one(room_name: str, obs: str, method: str, seed: int, args) -> dict:
    layout, size, d, iterations, batch, _ = ROOMS[room_name]
    batch = args.batch or batch
    room = make_layout(layout, size)
    spectrum = exact_spectrum(room)
    full = method == LIMIT  # every state and every edge once per iteration, in shuffled passes
    sampler = ExactSampler(room, obs, shuffled=full or args.sampling == "shuffled")
    states, edges = (len(sampler.obs), sampler.src.size) if full else (batch, batch)
    cfg = SpectralConfig(method="thesis" if full else method, k=d + args.guard, seed=seed,
                         hidden=tuple(args.hidden), lr=args.lr, state_batch=states, edge_batch=edges,
                         gn_subsample=args.gn_subsample, patience=args.patience,
                         max_change=args.max_change,
                         **room_settings(room_name, args))
    trainer = SpectralTrainer(obs, sampler.obs.shape[1:], room.size, cfg)
    iterations = args.iterations or iterations
    t0 = time.perf_counter()
    curve = []
    for i in range(1, iterations + 1):
        trainer.step(sampler)
        if i % max(1, iterations // 5) == 0 or i == iterations:
            f = trainer.evaluate_on(sampler.obs)
            s, r = score(f[:, :d], spectrum), ritz_score(trainer, sampler, f, spectrum, d)
            curve.append((i, s["mean_score"], s["strict_score"], r["strict_score"]))
            print(f"  {room_name} {obs} {method} seed {seed}: iteration {i}/{iterations} score {curve[-1][1]:.4f} "
                  f"strict {curve[-1][2]:.4f} Ritz strict {curve[-1][3]:.4f} ({time.perf_counter() - t0:.0f} s)",
                  flush=True)
    wall = time.perf_counter() - t0
    f = trainer.evaluate_on(sampler.obs)
    lap = laplacian(room).toarray()
    s, w = score(f[:, :d], spectrum, lap), score(whiten(f)[:, :d], spectrum)
    r = ritz_score(trainer, sampler, f, spectrum, d)
    return {"mean_score": s["mean_score"], "strict_score": s["strict_score"], "whitened": w["mean_score"],
            "ritz": r["mean_score"], "ritz_strict": r["strict_score"],
            "subspace": s["subspace_similarity"],
            "orthonormality_error": s["orthonormality_error"], "eigenvalue_error": s["eigenvalue_error"],
            "wall_s": wall, "samples": trainer.samples, "iterations": iterations, "curve": curve}


def ritz_score(trainer, sampler, f, spectrum, d: int) -> dict:
    """The score of the first ``d`` Ritz vectors of outputs ``f`` (all of them enter the step) on the sampler's
    graph; NaN where they cannot be formed."""
    try:
        return score((f @ ritz.of_store(trainer, sampler).rotation)[:, :d], spectrum)
    except ValueError:  # e.g. outputs linearly dependent on the room's states
        return {"mean_score": float("nan"), "strict_score": float("nan")}


def observations(room_name: str, args) -> list[str]:
    return [OBS_OVERRIDE[room_name]] if room_name in OBS_OVERRIDE else args.obs.split(",")


def seeds(args) -> range:
    return range(args.first_seed, args.first_seed + args.seeds)


def _run_job(job: tuple, args) -> dict:
    torch.set_num_threads(args.threads)
    return run_one(*job, args)


def run_all(args) -> dict[tuple, dict]:
    """Every (room, obs, method, seed) run; the thesis runs are queued first, as they take longest."""
    jobs = [(room, obs, method, seed) for room in args.rooms.split(",") for obs in observations(room, args)
            for method in args.methods.split(",") for seed in seeds(args)]
    jobs.sort(key=lambda j: j[2] != "thesis")
    if args.workers == 1:
        return {job: run_one(*job, args) for job in jobs}
    # spawn: a fresh interpreter per worker, so no torch thread pool is inherited through fork
    with ProcessPoolExecutor(args.workers, mp_context=get_context("spawn")) as pool:
        futures = {job: pool.submit(_run_job, job, args) for job in jobs}
        return {job: f.result() for job, f in futures.items()}


def main() -> None:
    p = argparse.ArgumentParser(prog="python -m bench.spectral_accuracy", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rooms", default="n16,n36,classic", help="comma list of " + ", ".join(ROOMS))
    p.add_argument("--obs", default="coords,rgb", help="comma list of coords, onehot, rgb")
    p.add_argument("--methods", default=",".join(METHODS),
                   help=f"comma list of {', '.join(METHODS)}, and {LIMIT} (the thesis method full batch)")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--first-seed", type=int, default=0, help="seeds first-seed .. first-seed + seeds - 1")
    p.add_argument("--iterations", type=int, default=None, help="override every room's iteration budget")
    p.add_argument("--batch", type=int, default=None, help="override every room's states and edges per batch")
    p.add_argument("--hidden", type=int, nargs="+", default=list(SpectralConfig.hidden))
    p.add_argument("--guard", type=int, default=0,
                   help="outputs beyond the room's d: trained and passed to the Ritz step, not scored (the first d "
                        "are)")
    p.add_argument("--encoder", choices=RGB_ENCODERS, default=None,
                   help=f"rgb and onehot input: flatten or keypoints (default {SpectralConfig.encoder}, "
                        f"classic {ROOM_SETTINGS['classic']['encoder']})")
    p.add_argument("--lr", type=float, default=1e-3, help="Adam's, for the baselines")
    p.add_argument("--gn-subsample", type=int, default=1,
                   help="thesis method: Gauss-Newton products on every n-th state")
    p.add_argument("--patience", type=int, default=SpectralConfig.patience,
                   help="thesis method: window of the rate decay")
    p.add_argument("--decay", type=float, default=None,
                   help=f"thesis method: rate factor per window without improvement (default {SpectralConfig.decay}, "
                        + ", ".join(f"{r} {d['decay']}" for r, d in ROOM_SETTINGS.items()) + ")")
    p.add_argument("--sampling", choices=("iid", "shuffled"), default="iid",
                   help="independent uniform draws, or shuffled passes over the room's states and edges")
    p.add_argument("--distinct", action=argparse.BooleanOptionalAction, default=None,
                   help="thesis method: the network runs once per distinct state and edge of a batch, weighted by "
                        f"its count (default {SpectralConfig.distinct}, classic "
                        f"{ROOM_SETTINGS['classic']['distinct']}; --no-distinct: every row)")
    p.add_argument("--max-change", type=float, default=SpectralConfig.max_change,
                   help="thesis method: δ, the bound on one step's covariance change (its ceiling is 100 δ)")
    p.add_argument("--damping", type=float, default=None,
                   help=f"thesis method: ε of the damping metric, relative to the constraint's curvature "
                        f"(default {SpectralConfig.damping}, classic {ROOM_SETTINGS['classic']['damping']})")
    p.add_argument("--decay-test", choices=("window", "reference"), default=None,
                   help="thesis method: what decides a window without improvement: window means, or a fixed batch "
                        f"(default {SpectralConfig.decay_test}, classic {ROOM_SETTINGS['classic']['decay_test']})")
    p.add_argument("--threads", type=int, default=1, help="torch threads per run")
    p.add_argument("--workers", type=int, default=1,
                   help="runs (method, seed) at once, each in its own spawned process")
    p.add_argument("--name", default="spectral_accuracy", help="results file bench/results/<name>.json")
    args = p.parse_args()
    if args.workers < 1:
        p.error(f"--workers must be at least 1, got {args.workers}")
    if args.guard < 0:
        p.error(f"--guard must be 0 or more, got {args.guard}")
    torch.set_num_threads(args.threads)
    results = run_all(args)
    figures, rows, targets = {}, [], []
    for room_name in args.rooms.split(","):
        for obs in observations(room_name, args):
            for method in args.methods.split(","):
                runs = [results[(room_name, obs, method, seed)] for seed in seeds(args)]
                key = f"{room_name}.{obs}.{method}"
                mean = {m: statistics.fmean(r[m] for r in runs) for m in
                        ("mean_score", "strict_score", "ritz", "ritz_strict", "whitened", "subspace",
                         "orthonormality_error", "eigenvalue_error", "wall_s")}
                for m, v in mean.items():
                    figures[f"{key}.{m}"] = v
                figures[f"{key}.samples"] = runs[0]["samples"]
                figures[f"{key}.min_seed_score"] = min(r["mean_score"] for r in runs)
                rows.append([room_name, obs, method, len(runs), runs[0]["iterations"], runs[0]["samples"],
                             mean["mean_score"], mean["strict_score"], mean["ritz"], mean["ritz_strict"],
                             figures[f"{key}.min_seed_score"],
                             mean["whitened"],
                             mean["subspace"], mean["orthonormality_error"], mean["eigenvalue_error"], mean["wall_s"]])
                if method == "thesis":
                    targets.append(target(f"{key}.mean_score", ">=", ROOMS[room_name][-1]))
            if {"thesis", LIMIT} <= set(args.methods.split(",")):
                key = f"{room_name}.{obs}.thesis_strict_over_limit"
                figures[key] = (figures[f"{room_name}.{obs}.thesis.strict_score"]
                                / figures[f"{room_name}.{obs}.{LIMIT}.strict_score"])
                targets.append(target(key, ">=", STRICT_OF_LIMIT))
                key = f"{room_name}.{obs}.thesis_ritz_strict_over_limit_ritz"
                figures[key] = (figures[f"{room_name}.{obs}.thesis.ritz_strict"]
                                / figures[f"{room_name}.{obs}.{LIMIT}.ritz_strict"])
                targets.append(target(key, ">=", STRICT_OF_LIMIT))
            if "thesis" in args.methods.split(","):
                for base in (m for m in args.methods.split(",") if m not in ("thesis", LIMIT)):
                    t = figures[f"{room_name}.{obs}.thesis.mean_score"]
                    b = figures[f"{room_name}.{obs}.{base}.mean_score"]
                    figures[f"{room_name}.{obs}.thesis_over_{base}"] = t / b if b else float("nan")
    write(args.name, figures, targets, rows,
          ["room", "obs", "method", "seeds", "iters", "samples", "score", "strict", "ritz", "ritz_strict", "min",
           "whitened", "subspace",
           "orth_err", "eig_err", "wall_s"])


if __name__ == "__main__":
    main()

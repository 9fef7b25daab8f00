"""Telemetry cost: recording bytes per 1,000 learner updates, and the pictures' time per evaluation.

1. Sizes. Replays a run's telemetry at the main job's cadence (a learner
   update every 1.4 s with an evaluation every 10, two actors and the
   spectral worker logging every 2 s, a spectral evaluation every 25 s, the
   router every 2 s), with every clock divided by ``--speedup``, the file
   stream's flush interval included, so each chunk holds the rows it would
   in a real run. The figures are those the services log (their names and
   counts for k=4 options, a k=8 spectral network). Written twice: with
   ``plumbing.telemetry.Telemetry`` as it is, and as it was before, one
   entity and one ``rr.log`` per figure (the baseline, in the same run).
   Scalars only in both; the blueprint and text logs are sized apart.
2. ``--run runs/<id>``: the sizes of a real run's recordings, split by kind
   (scalars, images, text logs, blueprint) by writing each kind's chunks
   into a file of its own, per 1,000 learner updates.
3. Time: seconds per ``scalars`` call with one learner update's figures
   (topics against one ``rr.log`` per figure); the learner's option map and
   episode strip (default TrainConfig, n=16) and the spectral worker's
   heatmaps (k=8), seconds per call, against the evaluation they go with.

    python -m bench.telemetry [--updates 1000] [--speedup 50] [--run runs/<id>]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
UPDATE_S, METRICS_S, SPECTRAL_EVAL_S = 1.4, 2.0, 25.0
EVAL_EVERY = 10
OPTIONS, SPECTRAL_K = 4, 8


def learner_figures(rng) -> dict[str, float]:
    from learner.service import LOGGED

    f = {k: rng.random() for k in LOGGED}
    for o in range(OPTIONS):
        f.update({f"usage{o}": rng.random(), f"option{o}.kl": rng.random(), f"option{o}.gain": rng.random(),
                  f"option{o}.accepted": 1.0})
    f.update({"gate.accepted": 1.0, "update_s": 1.4, "mean_return": rng.random(), "batch_staleness": 0.0,
              "dropped_stale": 0, "missing_seq": 0, "queue_depth": 0, "dropped_queue_full": 0})
    return f


def eval_figures(rng) -> dict[str, float]:
    return {"success_rate": rng.random(), "mean_steps": 30 * rng.random(), "ratio_to_optimal": 1 + rng.random(),
            "ratio_to_optimal_successes": 1 + rng.random()}


def spectral_figures(rng) -> dict[str, float]:
    f = {k: rng.random() for k in ("loss", "states", "edges", "evicted_states", "evicted_edges", "iterations_per_s",
                                    "dropped_malformed", "dropped_queue_full", "dropped_wrong_shape", "received",
                                    "accepted", "self_loops", "published", "nonfinite_loss", "collapsed_trials",
                                    "queue_depth")}
    f.update({f"rayleigh/{j}": rng.random() for j in range(SPECTRAL_K)})
    f.update({f"exact/{j}": 0.1 * j for j in range(SPECTRAL_K)})
    return f


def spectral_eval_figures(rng) -> dict[str, float]:
    return {k: rng.random() for k in ("mean_score", "subspace_similarity", "orthonormality_error",
                                      "eigenvalue_error", "whitened_mean_score", "strict_score")}


def actor_figures(rng) -> dict[str, float]:
    return {k: rng.random() for k in ("env_steps_per_s", "policy_version", "policy_lag_ms", "chunks_sent",
                                      "steps_sent", "edges_sent", "weights_applied", "weights_rejected")}


class PerFigure:
    """The baseline: the telemetry as it was, one entity and one rr.log per figure, rows written as they come."""

    def __init__(self, folder: Path, process: str, entity: str, flush_tick: float):
        import rerun as rr

        self.rr, self.entity = rr, entity
        self.rec = rr.RecordingStream("eigenhrl", recording_id="bench",
                                      batcher_config=rr.ChunkBatcherConfig(flush_tick=flush_tick))
        self.rec.save(str(folder / f"{process}.rrd"))

    def scalars(self, values, update=None, **_):
        if update is not None:
            self.rec.set_time("update", sequence=int(update))
        self.rec.set_time("wall", timestamp=time.time())
        for name, value in values.items():
            self.rec.log(f"{self.entity}/{name}", self.rr.Scalars(float(value)))

    def close(self):
        self.rec.flush()
        self.rec.disconnect()


def replay(folder: Path, make, updates: int, speedup: float, seed: int = 0) -> float:
    """Drive one writer per process through ``updates`` learner updates of the main job's cadence; returns the
    simulated seconds."""
    rng = np.random.default_rng(seed)
    writers = {"learner": make(folder, "learner", "learner"), "spectral": make(folder, "spectral", "spectral"),
               "router": make(folder, "router", "router"),
               **{f"actor-{i}": make(folder, f"actor-{i}", f"actors/actor-{i}") for i in range(2)}}
    clock, next_metrics, next_spectral_eval, iteration = 0.0, 0.0, 0.0, 0
    t0 = time.perf_counter()
    for u in range(1, updates + 1):
        clock += UPDATE_S
        while next_metrics <= clock:
            iteration += 2
            writers["spectral"].scalars(spectral_figures(rng), iteration=iteration)
            writers["router"].scalars({"sessions_connected": 4})
            for i in range(2):
                writers[f"actor-{i}"].scalars(actor_figures(rng), update=u)
            next_metrics += METRICS_S
        if next_spectral_eval <= clock:
            writers["spectral"].scalars(spectral_eval_figures(rng), iteration=iteration)
            next_spectral_eval += SPECTRAL_EVAL_S
        if u % EVAL_EVERY == 0:
            writers["learner"].scalars(eval_figures(rng), update=u, env_steps=4096 * u)
        writers["learner"].scalars(learner_figures(rng), update=u, env_steps=4096 * u)
        wait = t0 + clock / speedup - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
    for w in writers.values():
        w.close()
    return clock


def folder_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.glob("*.rrd"))


def kind_of(names: list[str]) -> str:
    if "Scalars:scalars" in names or "SeriesLines:names" in names:
        return "scalars"
    if "Image:buffer" in names:
        return "images"
    if "TextLog:text" in names:
        return "text"
    return "other"


def split_sizes(path: Path, scratch: Path) -> dict[str, int]:
    """On-disk bytes of each kind of an .rrd's chunks, each kind rewritten into a file of its own
    (a file's fixed part, about 3 kB, is in every kind)."""
    import rerun as rr
    import rerun.chunk as chunk

    reader = chunk.RrdReader(str(path))
    by_kind: dict[str, list] = {}
    for c in reader.stream():
        by_kind.setdefault(kind_of(c.to_record_batch().schema.names), []).append(c)
    for store in reader.blueprints():
        by_kind.setdefault("blueprint", []).extend(reader.stream(store=store))
    sizes = {}
    for kind, chunks in by_kind.items():
        out = scratch / f"{path.stem}.{kind}.rrd"
        rec = rr.RecordingStream("eigenhrl", recording_id="split")
        rec.save(str(out))
        rec.send_chunks(chunks)
        rec.flush()
        rec.disconnect()
        sizes[kind] = out.stat().st_size
    return sizes


def real_run(run_dir: Path) -> dict[str, float]:
    from plumbing.runtime import read_events

    updates = max((e["version"] for e in read_events(run_dir / "logs" / "learner.log", "update")), default=0)
    if not updates:
        raise SystemExit(f"{run_dir}: no learner updates in logs/learner.log")
    totals: dict[str, int] = {}
    with tempfile.TemporaryDirectory() as scratch:
        for path in sorted(run_dir.glob("*.rrd")):
            for kind, size in split_sizes(path, Path(scratch)).items():
                totals[kind] = totals.get(kind, 0) + size
    per = 1000 / updates
    out = {"run.updates": updates, "run.total_mb": sum(p.stat().st_size for p in run_dir.glob("*.rrd")) / 1e6}
    out.update({f"run.{kind}_mb_per_1000_updates": size * per / 1e6 for kind, size in totals.items()})
    return out


def time_it(fn, repeat: int) -> float:
    fn()  # warm (imports, first forward pass)
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t0) / repeat


def call_cost(repeat: int = 200) -> dict[str, float]:
    """Seconds per scalars() call with one learner update's figures: topics against one log per figure."""
    from plumbing.telemetry import Telemetry

    rng = np.random.default_rng(0)
    figures = learner_figures(rng)
    out = {}
    with tempfile.TemporaryDirectory() as d:
        for name, writer in (("topics", Telemetry("bench", "learner", "learner", "save", Path(d))),
                             ("baseline.per_figure", PerFigure(Path(d), "old", "learner", 0.2))):
            out[f"{name}.learner_scalars_call_s"] = time_it(lambda w=writer: w.scalars(figures, update=1, env_steps=1),
                                                             repeat)
            writer.close()
    return out


def pictures(repeat: int) -> dict[str, float]:
    import torch

    from actors.fourrooms import WorldConfig
    from learner.config import TrainConfig
    from learner.core import Learner
    from learner.pictures import episode_strip, option_map_image
    from plumbing.telemetry import Telemetry
    from spectral_worker.exact_eval import ExactEvaluation
    from spectral_worker.heatmaps import eigenfunction_image
    from spectral_worker.train import SpectralConfig, SpectralTrainer

    torch.set_num_threads(1)
    cfg = TrainConfig()
    learner = Learner(cfg)
    world = WorldConfig(size=16, mode="stochastic", obs="onehot")
    evaluation = ExactEvaluation(world.room_config())
    trainer = SpectralTrainer("onehot", evaluation.obs.shape[1:], 16, SpectralConfig(k=SPECTRAL_K))
    evaluation(trainer)
    with tempfile.TemporaryDirectory() as d:
        tele = Telemetry("bench", "learner", "learner", "save", Path(d))
        figures = {
            "learner.evaluate_s": time_it(learner.evaluate, max(1, repeat // 4)),
            "learner.option_map_s": time_it(lambda: tele.image("images/option_map", option_map_image(
                learner.model, learner.env_options)), repeat),
            "learner.episode_strip_s": time_it(lambda: tele.image("images/episode", episode_strip(
                learner.model, learner.env_options, cfg.option_duration)), repeat),
            "spectral.evaluate_s": time_it(lambda: evaluation(trainer), repeat),
            "spectral.heatmaps_s": time_it(lambda: tele.image("images/eigenfunctions", eigenfunction_image(
                evaluation.room, evaluation.spectrum, evaluation.outputs)), repeat),
        }
        tele.close()
    figures["learner.pictures_share_of_evaluation"] = (
        (figures["learner.option_map_s"] + figures["learner.episode_strip_s"] / 5) / figures["learner.evaluate_s"])
    figures["spectral.heatmaps_share_of_evaluation"] = figures["spectral.heatmaps_s"] / figures["spectral.evaluate_s"]
    return figures


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.telemetry", description=__doc__.split("\n\n")[0])
    p.add_argument("--updates", type=int, default=1000)
    p.add_argument("--speedup", type=float, default=50.0, help="every clock of the replay divided by this")
    p.add_argument("--repeat", type=int, default=20, help="calls per picture timing")
    p.add_argument("--run", type=Path, default=None, help="also size this run folder's recordings")
    args = p.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")

    import plumbing.telemetry as telemetry

    per = 1000 / args.updates
    figures: dict[str, float] = {}
    flush = telemetry.FILE_FLUSH_S
    telemetry.FILE_FLUSH_S = flush / args.speedup
    try:
        with tempfile.TemporaryDirectory() as d:
            new = Path(d) / "topics"
            new.mkdir()
            replay(new, lambda f, proc, ent: telemetry.Telemetry("bench", proc, ent, "save", f), args.updates,
                   args.speedup)
            old = Path(d) / "per-figure"
            old.mkdir()
            simulated = replay(old, lambda f, proc, ent: PerFigure(f, proc, ent, 0.2 / args.speedup), args.updates,
                               args.speedup)
            figures["scalars_mb_per_1000_updates"] = folder_bytes(new) * per / 1e6
            figures["baseline.per_figure_mb_per_1000_updates"] = folder_bytes(old) * per / 1e6
            figures["learner_scalars_mb_per_1000_updates"] = (new / "learner.rrd").stat().st_size * per / 1e6
            figures["baseline.learner_mb_per_1000_updates"] = (old / "learner.rrd").stat().st_size * per / 1e6
    finally:
        telemetry.FILE_FLUSH_S = flush
    figures["baseline_over_new"] = (figures["baseline.per_figure_mb_per_1000_updates"]
                                    / figures["scalars_mb_per_1000_updates"])
    figures["simulated_s"] = simulated
    if args.run is not None:
        figures.update(real_run(args.run))
    figures.update(call_cost())
    figures.update(pictures(args.repeat))

    width = max(map(len, figures))
    for name, value in figures.items():
        print(f"{name:{width}s}  {value:.4g}")
    targets = [{"figure": "scalars_mb_per_1000_updates", "op": "<", "value": 2.0,
                "met": figures["scalars_mb_per_1000_updates"] < 2.0}]
    if "run.scalars_mb_per_1000_updates" in figures:
        targets.append({"figure": "run.scalars_mb_per_1000_updates", "op": "<", "value": 2.0,
                        "met": figures["run.scalars_mb_per_1000_updates"] < 2.0})
    for t in targets:
        print(f"target {t['figure']} {t['op']} {t['value']}: {'met' if t['met'] else 'NOT met'}")
    RESULTS.mkdir(exist_ok=True)
    command = "python -m bench.telemetry " + " ".join(argv if argv is not None else os.sys.argv[1:])
    (RESULTS / "telemetry.json").write_text(json.dumps(
        {"command": command.strip(), "figures": figures, "targets": targets}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The spectral worker's network trained offline, from a room's exact graph, written as the frame it publishes.

The worker learns from the edges the actors stream; once they have walked every edge of a room, its graph
store holds that room's graph and it draws uniform batches of it. This command draws the same batches from the
exact graph instead (``ExactSampler``, goal-free views, as the actors send them), with the same network and
optimiser settings (SpectralConfig's flags, the worker's defaults), and writes what the worker would publish:
the Ritz-rotated network (ritz.py, the rotation on the exact graph) as a weights frame. That frame is what
``python -m learner.local --eigenoptions learned --spectral-weights FILE`` reads, without a running service.

    python -m spectral_worker.offline --size 36 --obs onehot --iterations 1500 --state-batch 4096 \\
        --edge-batch 4096 --out runs/spectral36/weights.bin

It prints the score, the strict score (eigenoptions follow one vector: spectrum.py) and both after the Ritz
step every ``--report-every`` iterations, and writes them beside the frame as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

from actors.fourrooms import WorldConfig
from plumbing import checkpoint
from plumbing.flags import add_config_arguments, config_of

from .train import ExactSampler, SpectralConfig, SpectralTrainer


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m spectral_worker.offline", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_config_arguments(p, WorldConfig, "the world (the network's input; the graph is over agent cells)")
    add_config_arguments(p, SpectralConfig, "spectral network and optimiser (SpectralConfig)")
    p.add_argument("--iterations", type=int, default=1500, help="training iterations")
    p.add_argument("--report-every", type=int, default=100, help="iterations between score lines")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--out", type=Path, required=True, help="the weights frame to write (JSON of scores beside it)")
    return p


def scores(trainer, sampler, spectrum) -> dict:
    """Score and strict score of the network on every state, raw and after the Ritz step."""
    from . import ritz
    from .spectrum import score

    f = trainer.evaluate_on(sampler.obs)
    raw = score(f, spectrum)
    rotated = score(f @ ritz.of_store(trainer, sampler).rotation, spectrum)
    return {"score": raw["mean_score"], "strict": raw["strict_score"], "ritz_score": rotated["mean_score"],
            "ritz_strict": rotated["strict_score"], "subspace": raw["subspace_similarity"]}


def main(argv=None) -> int:
    from protocol import encode
    from protocol.models import spectral_spec, to_weights

    from . import ritz
    from .spectrum import exact_spectrum

    args = build_parser().parse_args(argv)
    if args.iterations < 1 or args.report_every < 1:
        build_parser().error("--iterations and --report-every must be at least 1")
    try:
        world, cfg = config_of(WorldConfig, args), config_of(SpectralConfig, args)
    except ValueError as exc:
        build_parser().error(str(exc))
    torch.set_num_threads(args.threads)
    room = world.room_config().room()
    sampler = ExactSampler(room, world.obs, agent_only=True)
    trainer = SpectralTrainer(world.obs, sampler.obs.shape[1:], room.size, cfg)
    spectrum = exact_spectrum(room)
    curve, t0 = [], time.perf_counter()
    for i in range(1, args.iterations + 1):
        trainer.step(sampler)
        if i % args.report_every == 0 or i == args.iterations:
            curve.append({"iteration": i, "seconds": round(time.perf_counter() - t0, 1),
                          **scores(trainer, sampler, spectrum)})
            print("iteration {iteration}/{n} ({seconds:.0f} s): score {score:.4f} strict {strict:.4f}, after the "
                  "Ritz step {ritz_score:.4f} strict {ritz_strict:.4f}, subspace {subspace:.5f}"
                  .format(n=args.iterations, **curve[-1]), file=sys.stderr, flush=True)
    net, chol = ritz.fold(trainer.net, trainer.chol, ritz.of_store(trainer, sampler).rotation,
                          whitened=trainer.method.whitens)
    spec = spectral_spec(world.obs, sampler.obs.shape[1:], room.size, cfg.k, cfg.hidden,
                         whiten=bool(trainer.method.whitens), encoder=cfg.encoder)
    # atomic, as the worker writes its frames: a learner reading the file never sees half of one
    checkpoint.write_bytes(args.out, encode(to_weights(torch.nn.ModuleDict({"net": net, "chol": chol}), spec,
                                                       args.iterations)))
    checkpoint.write_bytes(args.out.with_suffix(".json"),
                           json.dumps({"command": " ".join(sys.argv), "curve": curve}, indent=1).encode())
    print(f"wrote {args.out} (version {args.iterations})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

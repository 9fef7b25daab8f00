"""bench.spectral_accuracy's per-room settings: what a d=50 run starts from."""

import argparse

import numpy as np
import torch

from actors.fourrooms import make_layout
from bench.spectral_accuracy import ROOMS, encoder
from spectral_worker.train import ExactSampler, SpectralConfig, SpectralTrainer


def raw_rank(enc: str, k: int) -> int:
    """Numerical rank of a fresh network's k raw outputs over the classic room's centred onehot states."""
    room = make_layout("classic", None)
    sampler = ExactSampler(room, "onehot")
    trainer = SpectralTrainer("onehot", sampler.obs.shape[1:], room.size, SpectralConfig(k=k, encoder=enc))
    with torch.no_grad():
        y = trainer.net(trainer.net.preprocess(sampler.obs)).double().numpy()
    sv = np.linalg.svd(y - y.mean(0), compute_uv=False)
    return int((sv > 1e-3 * sv[0]).sum())


def test_classic_room_starts_with_independent_outputs():
    # keypoints read the onehot planes as two coordinates: 50 outputs of those start nearly degenerate
    k = ROOMS["classic"][2]
    chosen = encoder("classic", argparse.Namespace(encoder=None))
    assert raw_rank(chosen, k) >= k - 5
    assert raw_rank("keypoints", k) < k // 2


def test_encoder_flag_overrides_the_room():
    assert encoder("classic", argparse.Namespace(encoder="keypoints")) == "keypoints"
    assert encoder("n36", argparse.Namespace(encoder=None)) == SpectralConfig.encoder

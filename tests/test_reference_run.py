"""The same seed trains the same policy as before the codebase was restructured (issue #16).

``tests/data/reference_trhpo.pt`` holds, for two small TRHPO runs (coords with the MLP, onehot with the
keypoints encoder), the weights after three updates, a few of each update's figures and the evaluation
that follows, as the in-process trainer produced them before the refactor. The run is repeated here and
must match: the evaluation exactly, the weights to 1e-4. A change of logic moves them by far more; torch
2.16's kernels round differently from 2.15's, on which the file was written, and three trust-region steps
grow that to about 3e-5 of the largest weight.
"""

from pathlib import Path

import pytest
import torch

from learner.config import TrainConfig
from learner.trainer import Trainer

REFERENCE = torch.load(Path(__file__).parent / "data" / "reference_trhpo.pt", weights_only=False)


@pytest.mark.parametrize("name", sorted(REFERENCE))
def test_three_updates_give_the_recorded_weights_figures_and_evaluation(name):
    ref = REFERENCE[name]
    config = {k: tuple(v) if isinstance(v, list) else v for k, v in ref["config"].items()}
    trainer = Trainer(TrainConfig(algo="trhpo", **config))
    stats = [trainer.train_update() for _ in range(3)]
    for key, want in ref["model"].items():
        assert torch.allclose(trainer.model.state_dict()[key], want, rtol=1e-5, atol=1e-4), key
    for got, want in zip(stats, ref["stats"]):
        assert {k: got[k] for k in want} == pytest.approx(want, rel=1e-4, abs=1e-7)
    assert trainer.evaluate() == pytest.approx(ref["eval"])

"""learner.diagnose: the optimal actions against BFS, and a report on a real checkpoint."""

import numpy as np
import pytest

from actors.fourrooms import make_layout
from actors.fourrooms.graph import distances
from learner.config import TrainConfig
from learner.diagnose import ACTIONS, diagnose, main, optimal_actions
from learner.trainer import Trainer
from plumbing import checkpoint


def test_optimal_actions_are_exactly_those_that_shorten_the_path():
    room = make_layout("thesis", 8)
    dist = distances(room)
    rng = np.random.default_rng(0)
    agent, goal = rng.integers(room.num_free, size=(2, 200))
    best = optimal_actions(room, agent, goal)
    moved = agent != goal
    assert best[moved].any(axis=1).all()  # every cell away from the goal has a way closer
    assert not best[~moved].any()  # at the goal nothing gets closer
    # one case by hand: the cell right above the goal has exactly "down" as its optimal action
    g = room.free_flat.size - 1
    r, c = divmod(int(room.free_flat[g]), room.size)
    above = int(np.flatnonzero(room.free_flat == (r - 1) * room.size + c)[0])
    assert dist[above, g] == 1
    assert optimal_actions(room, np.array([above]), np.array([g]))[0].tolist() == [a == "down" for a in ACTIONS]


@pytest.mark.slow
def test_report_on_a_checkpoint(tmp_path, capsys):
    cfg = TrainConfig(size=8, obs="onehot", num_envs=8, batch_steps=64, total_steps=64, eval_episodes=4, threads=1)
    trainer = Trainer(cfg)
    checkpoint.save(tmp_path / "checkpoint.pt", trainer.state_dict())
    r = diagnose(checkpoint.load(tmp_path / "checkpoint.pt"), pairs=500)
    assert sum(row["pairs"] for row in r["by_distance"]) == r["pairs"]
    assert 0 < r["p_optimal"] <= r["p_optimal_best_option"] <= 1
    assert sum(o["gate_share"] for o in r["options"]) == pytest.approx(1.0)
    for o in r["options"]:
        assert sum(o["actions"].values()) == pytest.approx(1.0)
    main([str(tmp_path / "checkpoint.pt"), "--pairs", "300", "--json", str(tmp_path / "d.json")])
    assert "P(optimal)" in capsys.readouterr().out and (tmp_path / "d.json").exists()
    with pytest.raises(SystemExit):
        main([str(tmp_path / "missing.pt")])

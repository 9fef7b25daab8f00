"""learner.diagnose: the optimal actions against BFS, and a report on a real checkpoint."""

import numpy as np
import pytest

from actors.fourrooms import FourRoomsVectorEnv, make_layout
from actors.fourrooms.graph import distances
from learner.config import TrainConfig
from learner.diagnose import ACTIONS, diagnose, main, optimal_actions, traps
from learner.evaluate import evaluate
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


def test_the_trap_report_finds_the_episodes_a_compass_policy_holds_against_the_top_wall(tmp_path, capsys):
    import torch

    cfg = TrainConfig(size=8, obs="coords", mode="deterministic", num_envs=8, batch_steps=64, total_steps=64,
                      eval_episodes=4, threads=1)
    trainer = Trainer(cfg)
    with torch.no_grad():  # every option steps up, always
        trainer.model.options.out.weight.zero_()
        trainer.model.options.out.bias.zero_()
        trainer.model.options.out.bias[:, ACTIONS.index("up")] = 50.0
    # the trace leaves the episodes as they were, and its lengths are theirs
    trace = {}
    plain = evaluate(trainer.model, cfg.world.env_options, 64, cfg.option_duration, seed=3)
    traced = evaluate(trainer.model, cfg.world.env_options, 64, cfg.option_duration, seed=3, trace=trace)
    np.testing.assert_equal(traced, plain)  # NaN (no successes) equal to NaN
    assert trace["length"].mean() == pytest.approx(plain["mean_steps"])
    assert trace["agent"].shape[1] == 64 and trace["option"].shape == trace["agent"].shape

    checkpoint.save(tmp_path / "checkpoint.pt", trainer.state_dict())
    r = traps(checkpoint.load(tmp_path / "checkpoint.pt"), episodes=64, seed=3, shown=64)
    room = make_layout("thesis", 8)
    limit = FourRoomsVectorEnv(num_envs=1, **cfg.world.env_options).config.step_limit
    assert r["unfinished"] > 0 and len(r["trapped"]) == r["unfinished"]
    assert r["success_rate"] == pytest.approx(1 - r["unfinished"] / 64)
    for t in r["trapped"]:  # each sits on one cell, under a wall, for all of its last steps
        assert t["distinct_cells"] == 1 and t["steps"] == limit
        row, col, count = t["cells"][0]
        assert room.walls[row - 1, col] and count == 300
    shares = list(r["excess_share_of_longest"].values())
    assert shares == sorted(shares) and 0 < shares[0] <= shares[-1] <= 1
    main([str(tmp_path / "checkpoint.pt"), "--pairs", "100", "--traps", "32", "--json", str(tmp_path / "d.json")])
    out = capsys.readouterr().out
    assert "unfinished" in out and "its last 300 steps on 1 cells" in out
    with pytest.raises(SystemExit):
        main([str(tmp_path / "checkpoint.pt"), "--traps", "-1"])

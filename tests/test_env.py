import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import actors
from actors.fourrooms import FourRoomsEnv, FourRoomsVectorEnv
from actors.fourrooms.observe import AGENT, GOAL, WALL, Observer, agent_observation_space
from tests.conftest import run_python

UP, DOWN, LEFT, RIGHT = range(4)


@pytest.mark.parametrize("obs", ["coords", "onehot", "rgb"])
@pytest.mark.parametrize("mode", ["stochastic", "deterministic"])
@pytest.mark.parametrize("layout", ["thesis", "classic"])
def test_check_env(obs, mode, layout):
    env = gym.make(actors.ENV_ID, size=16 if layout == "thesis" else None, mode=mode, obs=obs, layout=layout)
    check_env(env.unwrapped, skip_render_check=False)


@pytest.mark.slow
def test_make_with_module_prefix_in_a_fresh_process():
    code = ("import gymnasium as gym, json, sys; "
            "e = gym.make('actors:eigenhrl/FourRooms-v0', size=16, mode='stochastic', obs='rgb', layout='thesis'); "
            "o, _ = e.reset(seed=0); "
            "print(json.dumps([list(o.shape), 'torch' in sys.modules, 'zenoh' in sys.modules]))")
    out = run_python("-c", code)
    assert out.returncode == 0, out.stderr
    shape, torch_loaded, zenoh_loaded = json.loads(out.stdout)
    assert shape == [16, 16, 3] and not torch_loaded and not zenoh_loaded


def _env(**kw):
    kw = {"size": 16, "mode": "deterministic", "obs": "coords", **kw}
    return FourRoomsEnv(**kw)


def test_deterministic_start_goal_and_moves():
    env = _env(start=(2, 2), goals=((2, 4),))
    obs, info = env.reset(seed=0)
    assert obs.tolist() == [2, 2, 2, 4] and info["optimal_steps"] == 2
    obs, r, term, trunc, _ = env.step(UP)
    assert obs[:2].tolist() == [1, 2] and (r, term, trunc) == (0.0, False, False)
    obs, *_ = env.step(UP)  # row 0 is the outer wall: stay
    assert obs[:2].tolist() == [1, 2]
    obs, *_ = env.step(LEFT)
    assert obs[:2].tolist() == [1, 1]
    obs, *_ = env.step(LEFT)  # wall
    assert obs[:2].tolist() == [1, 1]
    env.step(DOWN)
    env.step(RIGHT)
    env.step(RIGHT)
    obs, r, term, trunc, info = env.step(RIGHT)
    assert obs[:2].tolist() == [2, 4] and (r, term, trunc) == (1.0, True, False)
    assert info["episode"] == {"r": 1.0, "l": 8, "optimal_steps": 2}


def test_inner_wall_blocks_and_doorway_passes():
    env = _env(start=(1, 7), goals=((14, 14),))
    env.reset(seed=0)
    obs, *_ = env.step(RIGHT)  # column 8 is the vertical wall at row 1
    assert obs[:2].tolist() == [1, 7]
    env = _env(start=(3, 7), goals=((14, 14),))  # rows 3-4 are the doorway
    env.reset(seed=0)
    obs, *_ = env.step(RIGHT)
    assert obs[:2].tolist() == [3, 8]


def test_default_deterministic_cells_are_opposite_corners():
    env = _env()
    obs, info = env.reset()
    assert obs.tolist() == [1, 1, 14, 14]
    assert info["optimal_steps"] == 26


def test_truncation_at_step_limit():
    env = _env(max_steps=3)
    env.reset(seed=0)
    results = [env.step(UP)[2:4] for _ in range(3)]
    assert results == [(False, False), (False, False), (False, True)]
    assert FourRoomsEnv(size=16).config.step_limit == 1770  # 10 x 177 free cells


def test_stochastic_reset_draws_distinct_uniform_cells():
    env = _env(mode="stochastic", num_goals=3)
    seen = set()
    for seed in range(300):
        obs, _ = env.reset(seed=seed)
        cells = [tuple(obs[i:i + 2]) for i in range(0, 8, 2)]
        assert len(set(cells)) == 4 and all(env.room.is_free(*c) for c in cells)
        seen.add(cells[0])
    assert len(seen) > 120  # 300 draws over 177 cells cover most of them


def test_any_goal_terminates():
    env = _env(start=(1, 2), goals=((1, 1), (1, 3)), num_goals=2)
    env.reset()
    assert env.step(RIGHT)[2] is True
    env.reset()
    assert env.step(LEFT)[2] is True


def test_same_seed_same_episode():
    def rollout(seed):
        env = _env(mode="stochastic", obs="onehot")
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        out = [obs]
        for a in rng.integers(0, 4, size=200):
            out.append(env.step(int(a))[0])
        return np.stack(out)
    assert np.array_equal(rollout(3), rollout(3))
    assert not np.array_equal(rollout(3), rollout(4))


def test_observations_agree_with_each_other():
    kw = {"mode": "stochastic", "num_goals": 2}
    coords = _env(obs="coords", **kw)
    onehot = _env(obs="onehot", **kw)
    rgb = _env(obs="rgb", **kw)
    c, _ = coords.reset(seed=5)
    o, _ = onehot.reset(seed=5)
    x, _ = rgb.reset(seed=5)
    (ar, ac), goals = c[:2], [c[2:4], c[4:6]]
    assert o.shape == (2, 16, 16) and o.sum() == 3 and o[0, ar, ac] == 1
    assert all(o[1, gr, gc] == 1 for gr, gc in goals)
    assert np.array_equal(x[ar, ac], AGENT) and all(np.array_equal(x[gr, gc], GOAL) for gr, gc in goals)
    assert np.array_equal(x[0, 0], WALL) and np.array_equal(x[8, 1], WALL)
    assert np.array_equal(rgb.render(), x)


@pytest.mark.parametrize("kind", ["coords", "onehot", "rgb"])
def test_agent_view_is_the_observation_without_the_goals(kind):
    env = FourRoomsVectorEnv(num_envs=64, size=16, mode="stochastic", obs=kind, num_goals=2)
    full, _ = env.reset(seed=0)
    agent, goals, rows = env.agent, env.goals, np.arange(64)
    space = agent_observation_space(kind, env.room)
    assert env.single_agent_observation_space == space
    view = Observer(kind, env.room).agent(agent)
    assert view.shape == (64, *space.shape) and view.dtype == space.dtype and all(space.contains(v) for v in view)
    r, c = np.divmod(agent, 16)
    if kind == "coords":
        assert space.shape == (2,) and np.array_equal(view, np.stack([r, c], axis=1))
        assert np.array_equal(view, full[:, :2])
    elif kind == "onehot":
        assert space.shape == (1, 16, 16) and (view.reshape(64, -1).sum(axis=1) == 1).all()
        assert (view[rows, 0, r, c] == 1).all() and np.array_equal(view[:, 0], full[:, 0])
    else:
        assert space.shape == (16, 16, 3)
        expected = full.copy()
        for j in range(goals.shape[1]):
            gr, gc = np.divmod(goals[:, j], 16)
            expected[rows, gr, gc] = 0  # floor where the goals were
        assert np.array_equal(view, expected) and not (view == GOAL).all(axis=-1).any()
        assert (view[rows, r, c] == AGENT).all() and (view[:, env.room.walls] == WALL).all()


def test_agent_view_of_an_unknown_kind_is_refused():
    with pytest.raises(ValueError, match="unknown observation kind"):
        agent_observation_space("pixels", FourRoomsEnv(size=16).room)


@pytest.mark.parametrize("kw, message", [
    ({"mode": "random"}, "mode must be one of"),
    ({"obs": "pixels"}, "obs must be one of"),
    ({"size": 15}, "even integer"),
    ({"layout": "classic", "size": 16}, "13x13"),
    ({"mode": "deterministic", "start": (8, 1)}, "wall"),
    ({"mode": "deterministic", "start": (1, 1), "goals": ((1, 1),)}, "distinct"),
    ({"mode": "stochastic", "start": (1, 1)}, "deterministic"),
    ({"num_goals": 0}, "num_goals"),
    ({"max_steps": 0}, "max_steps"),
])
def test_bad_config_is_refused_with_a_clear_error(kw, message):
    with pytest.raises(ValueError, match=message):
        FourRoomsEnv(**{"size": 16, **kw})


def test_bad_action_is_refused():
    env = _env()
    env.reset()
    with pytest.raises(ValueError, match="action"):
        env.step(4)

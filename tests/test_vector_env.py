import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import actors
from actors.fourrooms import FourRoomsEnv, FourRoomsVectorEnv, agent_hash, make_layout, optimal_steps, state_hash
from actors.fourrooms.graph import ACTION_DELTAS
from actors.fourrooms.observe import Observer


def _vec(num_envs=8, **kw):
    return gym.make_vec(actors.ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point",
                        **{"size": 16, "mode": "stochastic", "obs": "coords", **kw})


def test_make_vec_returns_the_batched_env():
    env = _vec(num_envs=5, obs="rgb")
    assert isinstance(env, FourRoomsVectorEnv)
    assert env.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert env.num_envs == 5
    assert env.single_observation_space.shape == (16, 16, 3)
    assert env.observation_space.shape == (5, 16, 16, 3)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert info["optimal_steps"].shape == (5,)
    assert env.render().shape == (5, 16, 16, 3)


def _reference_step(room, agent, action):
    r, c = divmod(int(agent), room.size)
    dr, dc = ACTION_DELTAS[action]
    return room.flat(r + dr, c + dc) if room.is_free(r + dr, c + dc) else int(agent)


def test_dynamics_match_a_cell_by_cell_reference():
    env = _vec(num_envs=64, num_goals=2)
    env.reset(seed=1)
    room, rng = env.room, np.random.default_rng(1)
    for _ in range(300):
        before, goals = env.agent, env.goals
        actions = rng.integers(0, 4, size=64)
        obs, rewards, term, trunc, info = env.step(actions)
        expected = np.array([_reference_step(room, a, u) for a, u in zip(before, actions)])
        reached = (goals == expected[:, None]).any(axis=1)
        assert np.array_equal(term, reached) and np.array_equal(rewards, reached.astype(np.float32))
        live = ~term
        assert np.array_equal(env.agent[live], expected[live])
        if term.any():
            final = info["final_obs"][term]
            assert np.array_equal(final[:, 0] * 16 + final[:, 1], expected[term])


def test_autoreset_same_step_and_episode_statistics():
    env = _vec(num_envs=32, max_steps=40)
    obs, info = env.reset(seed=2)
    start_opt = info["optimal_steps"].copy()
    length = np.zeros(32, int)
    rng = np.random.default_rng(2)
    ended = 0
    for _ in range(200):
        obs, rewards, term, trunc, info = env.step(rng.integers(0, 4, size=32))
        length += 1
        done = term | trunc
        assert not (term & trunc).any()
        if done.any():
            ep = info["episode"]
            assert np.array_equal(info["_episode"], done) and np.array_equal(info["_final_obs"], done)
            assert np.array_equal(ep["l"][done], length[done])
            assert np.array_equal(ep["r"][done], term[done].astype(np.float32))
            assert np.array_equal(ep["optimal_steps"][done], start_opt[done])
            assert (length[trunc] == 40).all()
            # the returned obs is already the next episode's first observation
            goals = (obs[done, 2] * 16 + obs[done, 3])[:, None]
            new_opt = optimal_steps(env.room, obs[done, 0] * 16 + obs[done, 1], goals)
            assert (new_opt >= 1).all()
            start_opt[done] = new_opt
            length[done] = 0
            ended += int(done.sum())
    assert ended > 32


def test_deterministic_batch_equals_single_env():
    vec = _vec(num_envs=4, mode="deterministic", obs="onehot", max_steps=50)
    single = FourRoomsEnv(size=16, mode="deterministic", obs="onehot", max_steps=50)
    vobs, _ = vec.reset(seed=0)
    sobs, _ = single.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(120):
        a = int(rng.integers(4))
        vobs, vr, vterm, vtrunc, _ = vec.step(np.full(4, a))
        sobs, sr, sterm, strunc, _ = single.step(a)
        if sterm or strunc:
            sobs, _ = single.reset()
        assert all(np.array_equal(o, sobs) for o in vobs)
        assert (vr == sr).all() and (vterm == sterm).all() and (vtrunc == strunc).all()


def test_seeded_batches_are_reproducible():
    def run(seed):
        env = _vec(num_envs=16, obs="rgb")
        out = [env.reset(seed=seed)[0]]
        rng = np.random.default_rng(0)
        for _ in range(50):
            out.append(env.step(rng.integers(0, 4, size=16))[0])
        return np.stack(out)
    assert np.array_equal(run(7), run(7))
    assert not np.array_equal(run(7), run(8))


def test_stochastic_resets_are_distinct_and_cover_the_room():
    env = _vec(num_envs=4096, num_goals=3)
    obs, _ = env.reset(seed=0)
    cells = obs.reshape(4096, 4, 2)
    flat = cells[..., 0] * 16 + cells[..., 1]
    assert all(len(set(row)) == 4 for row in flat.tolist())
    room = make_layout("thesis", 16)
    assert set(flat[:, 0].tolist()) == set(room.free_flat.tolist())


def test_state_hashes_match_the_hash_function():
    env = _vec(num_envs=10)
    env.reset(seed=0)
    assert np.array_equal(env.state_hashes(), state_hash(16, env.agent, env.goals))


def test_final_agent_is_the_last_cell_of_each_finished_episode():
    env = _vec(num_envs=64, max_steps=30)
    env.reset(seed=3)
    rng, ended = np.random.default_rng(3), 0
    for _ in range(200):
        goals = env.goals
        obs, _, term, trunc, info = env.step(rng.integers(0, 4, size=64))
        done = term | trunc
        if not done.any():
            assert "final_agent" not in info
            continue
        final, last = info["final_obs"][done], info["final_agent"][done]
        assert np.array_equal(info["_final_agent"], done) and (info["final_agent"][~done] == -1).all()
        assert np.array_equal(last, final[:, 0] * 16 + final[:, 1])
        assert (goals[term] == info["final_agent"][term, None]).any(axis=1).all()  # it ended on a goal
        ended += int(done.sum())
    assert ended > 64


def test_agent_edges_are_the_distinct_transitions_in_the_agent_view():
    env = _vec(num_envs=4, obs="onehot")
    before, after = np.array([20, 20, 21, 20, 37, 21]), np.array([21, 21, 20, 20, 37, 20])
    h0, h1, o0, o1 = env.agent_edges(before, after)
    first = [0, 2, 3, 4]  # first occurrence of each distinct (cell, next cell)
    assert np.array_equal(h0, agent_hash(16, before[first])) and np.array_equal(h1, agent_hash(16, after[first]))
    view = Observer("onehot", env.room).agent
    assert o0.shape == (4, *env.single_agent_observation_space.shape) == (4, 1, 16, 16)
    assert np.array_equal(o0, view(before[first])) and np.array_equal(o1, view(after[first]))
    with pytest.raises(ValueError, match="same size"):
        env.agent_edges(before, after[:3])


@pytest.mark.parametrize("actions, message", [
    (np.zeros(3, int), "shape"),
    (np.zeros(8, float), "integers"),
    (np.full(8, 4), r"\[0, 4\)"),
    (np.full(8, -1), r"\[0, 4\)"),
])
def test_bad_actions_are_refused(actions, message):
    env = _vec()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(actions)


def test_step_before_reset_and_bad_num_envs():
    with pytest.raises(RuntimeError, match="reset"):
        FourRoomsVectorEnv(num_envs=2, size=16).step(np.zeros(2, int))
    with pytest.raises(ValueError, match="num_envs"):
        FourRoomsVectorEnv(num_envs=0, size=16)

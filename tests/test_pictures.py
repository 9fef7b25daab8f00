"""The pictures the learner and the spectral worker log: option maps, episode strips, eigenfunction heatmaps."""

import numpy as np
import pytest
import torch

from actors.fourrooms import FourRoomsVectorEnv, make_layout
from actors.fourrooms.observe import AGENT
from learner.config import TrainConfig
from learner.core import Learner
from learner.eigenoptions import fixed_goals
from learner.pictures import (MAX_FRAMES, eigenoption_field_image, episode, episode_strip, log_pictures, option_map,
                              option_map_image)
from plumbing.images import WALL, palette, tile
from plumbing.recordings import read_images
from plumbing.telemetry import Telemetry

WORLD = {"size": 8, "mode": "stochastic", "obs": "coords"}


@pytest.fixture(scope="module")
def learner():
    torch.set_num_threads(1)
    return Learner(TrainConfig(**WORLD))


def test_option_map_is_the_gates_argmax_for_four_goals(learner, monkeypatch):
    model = learner.model
    goals, chosen = option_map(model, learner.env_options)
    room = FourRoomsVectorEnv(num_envs=1, **learner.env_options).room
    assert goals.tolist() == fixed_goals(room).tolist() and chosen.shape == (4, room.num_free)
    assert ((0 <= chosen) & (chosen < model.k)).all()
    favourite = torch.full((model.k,), -5.0)
    favourite[2] = 0.0
    monkeypatch.setattr(model, "gate_logp", lambda x: favourite.expand(x.shape[0], -1))
    _, chosen = option_map(model, learner.env_options)
    assert (chosen == 2).all()
    image = option_map_image(model, learner.env_options)
    n = room.size
    assert image.shape == (n, 4 * n + 3, 3) and image.dtype == np.uint8
    for g, goal in enumerate(goals):
        tile_ = image[:, g * (n + 1):g * (n + 1) + n]
        r, c = divmod(int(goal), n)
        assert (tile_[r, c] == AGENT).all()
        free = ~room.walls
        free[r, c] = False
        assert (tile_[free] == palette(model.k)[2]).all() and (tile_[room.walls] == WALL).all()


@pytest.fixture(scope="module")
def with_eigenoptions():
    torch.set_num_threads(1)
    return Learner(TrainConfig(**WORLD, options=2, eigenoptions="exact", eigenfunctions=2))


def test_the_eigenoption_field_colours_each_cell_by_its_greedy_action(with_eigenoptions, monkeypatch):
    learner = with_eigenoptions
    model, room, n = learner.model, learner.room, learner.room.size
    image = eigenoption_field_image(model, learner.env_options, learner.phi)
    assert image.shape == (n, 4 * n + 3, 3) and image.dtype == np.uint8  # 2m = 4 eigenoptions side by side
    # option o (2 task options, then +φ_1, +φ_2, −φ_1, −φ_2) takes action o % 4 everywhere
    logits = torch.full((model.k, 4), -5.0)
    logits[torch.arange(model.k), torch.arange(model.k) % 4] = 0.0
    monkeypatch.setattr(model, "option_logp", lambda x: logits.expand(x.shape[0], -1, -1))
    image = eigenoption_field_image(model, learner.env_options, learner.phi)
    signed = np.concatenate([learner.phi, -learner.phi], axis=1)
    for e in range(4):
        tile_ = image[:, e * (n + 1):e * (n + 1) + n]
        top = np.zeros(n * n, bool)
        top[room.free_flat[np.argmax(signed[room.free_flat, e])]] = True
        top = top.reshape(n, n)
        assert (tile_[top] == AGENT).all() and (tile_[room.walls] == WALL).all()
        assert (tile_[~room.walls & ~top] == palette(4)[(2 + e) % 4]).all()


def test_the_eigenoption_fields_are_logged_at_every_evaluation(with_eigenoptions, learner, tmp_path):
    tele = Telemetry("t", "learner", "learner", "save", tmp_path)
    for evaluation in range(3):
        log_pictures(tele, with_eigenoptions, evaluation, episode_every=0)
    log_pictures(tele, learner, 3, episode_every=0)  # no eigenoptions: no field
    tele.close()
    images = read_images(tele.path)
    n = with_eigenoptions.room.size
    fields = images["learner/images/eigenoptions"]
    assert len(fields) == 3 and len(images["learner/images/option_map"]) == 4
    assert all(image.shape == (n, 4 * n + 3, 3) for _, image in fields)


def test_the_episode_is_the_same_at_every_call_and_moves_one_cell_at_a_time(learner):
    cfg = learner.cfg
    a = episode(learner.model, learner.env_options, cfg.option_duration, seed=3)
    b = episode(learner.model, learner.env_options, cfg.option_duration, seed=3)
    cells, options, goals, success = a
    assert np.array_equal(cells, b[0]) and np.array_equal(options, b[1])
    assert cells.size == options.size + 1
    n = learner.room.size
    rows, cols = np.divmod(cells, n)
    assert (np.abs(np.diff(rows)) + np.abs(np.diff(cols)) <= 1).all()
    assert success == (cells[-1] in goals)
    # the gate decides every τ steps: the option only changes there
    changes = np.flatnonzero(np.diff(options)) + 1
    assert (changes % cfg.option_duration == 0).all()


def test_the_strip_shows_at_most_its_frames_in_rows(learner):
    cfg = learner.cfg
    cells, _, _, _ = episode(learner.model, learner.env_options, cfg.option_duration, seed=3)
    strip = episode_strip(learner.model, learner.env_options, cfg.option_duration, seed=3)
    n, frames = learner.room.size, min(cells.size, MAX_FRAMES)
    columns = min(frames, 10)
    rows = -(-frames // columns)
    assert strip.shape == (rows * (n + 1) - 1, columns * (n + 1) - 1, 3)


def test_log_pictures_logs_the_map_always_and_the_strip_every_few(learner, tmp_path):
    tele = Telemetry("t", "learner", "learner", "save", tmp_path)
    for evaluation in range(6):
        log_pictures(tele, learner, evaluation, episode_every=5)
    tele.close()
    images = read_images(tele.path)
    assert len(images["learner/images/option_map"]) == 6 and len(images["learner/images/episode"]) == 2
    assert log_pictures(Telemetry("t", "learner", "learner", "off"), learner, 0, 5) == 0.0


def test_eigenfunction_image_puts_exact_above_learned():
    from spectral_worker.heatmaps import eigenfunction_image
    from spectral_worker.spectrum import exact_spectrum

    room = make_layout("thesis", 8)
    spectrum = exact_spectrum(room)
    k, n = 4, room.size
    image = eigenfunction_image(room, spectrum, spectrum.vectors[:, :k])
    assert image.shape == (2 * n + 1, (k - 1) * (n + 1) - 1, 3)
    assert np.array_equal(image[:n], image[n + 1:])  # learned = exact: both rows alike
    rotated = spectrum.vectors[:, :k] @ np.diag([1, -1, 1, -1])  # signs are free: aligned away
    assert np.array_equal(eigenfunction_image(room, spectrum, rotated), image)
    other = eigenfunction_image(room, spectrum, np.random.default_rng(0).normal(size=(room.num_free, k)))
    assert np.array_equal(other[:n], image[:n]) and not np.array_equal(other[n + 1:], image[n + 1:])


def test_tile_and_palette():
    a, b = np.zeros((2, 3, 3), np.uint8), np.full((2, 3, 3), 9, np.uint8)
    t = tile([a, b, a], columns=2)
    assert t.shape == (5, 7, 3) and (t[3:, 4:] == 255).all() and (t[:2, 4:] == 9).all()
    assert len({tuple(c) for c in palette(20)}) == 20
    with pytest.raises(ValueError, match="share one shape"):
        tile([a, np.zeros((3, 3, 3), np.uint8)])
    with pytest.raises(ValueError, match="at most"):
        palette(100)


def test_the_episode_ends_an_eigenoption_where_the_actors_do():
    """With eigen_stop no-raise the gate decides again after every eigenoption step that did not climb φ."""
    learner = Learner(TrainConfig(**WORLD, options=2, eigenoptions="exact", eigenfunctions=1, eigen_stop="no-raise"))
    cells, options, _, _ = episode(learner.model, learner.env_options, learner.cfg.option_duration, seed=3)
    signed = np.concatenate([learner.phi, -learner.phi], axis=1)  # +φ_1, −φ_1: options 2 and 3
    eigen = options[:-1] >= 2
    climbed = signed[cells[1:-1], np.maximum(options[:-1] - 2, 0)] > signed[cells[:-2], np.maximum(options[:-1] - 2, 0)]
    stalled = eigen & ~climbed
    assert stalled.sum() > 3  # the untrained eigenoptions bump and step back often
    tau, age, decisions = learner.cfg.option_duration, learner.cfg.option_duration, []
    for t in range(options.size):  # where the gate decides: τ steps after its last decision, or after a stall
        if age >= tau:
            decisions.append(t)
            age = 0
        age = tau if t < stalled.size and stalled[t] else age + 1
    changes = np.flatnonzero(np.diff(options)) + 1
    assert set(changes) <= set(decisions)  # the option changes only where the gate decides
    assert not (changes % tau == 0).all()  # and it did off the τ-grid, after a stall

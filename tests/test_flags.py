"""Flags and environment variables, generated from the config dataclasses (protocol/flags.py)."""

import dataclasses

import pytest

from actors.fourrooms import WorldConfig
from actors.service import build_parser as actor_parser
from learner.cli import IN_PROCESS
from learner.config import TrainConfig
from learner.local import build_parser as local_parser
from learner.service import build_parser as learner_parser
from plumbing.flags import env_defaults, env_name
from spectral_worker.service import build_parser as spectral_parser


@pytest.fixture(autouse=True)
def clean_environment(monkeypatch):
    import os

    for name in [k for k in os.environ if k.startswith("EIGENHRL_")]:
        monkeypatch.delenv(name)


def test_every_training_setting_is_a_flag_of_both_trainers_with_the_dataclass_default():
    local, service = local_parser().parse_args([]), learner_parser().parse_args([])
    for f in dataclasses.fields(TrainConfig):
        want = list(f.default) if isinstance(f.default, tuple) else f.default
        assert getattr(local, f.name) == want, f.name
        if f.name in IN_PROCESS:  # the in-process trainer's envs: the service's are its actors'
            assert not hasattr(service, f.name), f.name
            continue
        assert getattr(service, f.name) == (0 if f.name == "threads" else want), f.name  # 0: fitted to the host


def test_the_world_is_declared_once_and_every_process_has_its_flags():
    world = WorldConfig()
    for name in ("size", "mode", "obs", "layout", "max_steps", "train_max_steps"):
        assert getattr(TrainConfig(), name) == getattr(world, name), name
    for parser in (actor_parser, learner_parser, spectral_parser, local_parser):
        args = parser().parse_args([])
        assert {f.name: getattr(args, f.name) for f in dataclasses.fields(WorldConfig)} == dataclasses.asdict(world)


def test_shared_variables_reach_every_process_and_scoped_ones_only_their_own(monkeypatch):
    monkeypatch.setenv("EIGENHRL_SIZE", "8")
    monkeypatch.setenv("EIGENHRL_LEARNER_EVAL_EVERY", "7")
    monkeypatch.setenv("EIGENHRL_SPECTRAL_EVAL_EVERY", "25")
    learner, spectral, actor = (parser().parse_args([]) for parser in (learner_parser, spectral_parser, actor_parser))
    assert learner.size == spectral.size == actor.size == 8
    assert learner.eval_every == 7 and spectral.eval_every == 25  # updates, iterations: no crosstalk
    assert learner_parser().parse_args(["--eval-every", "3"]).eval_every == 3  # flags win


def test_an_unscoped_name_of_a_process_flag_still_works_and_names_its_successor(monkeypatch):
    monkeypatch.setenv("EIGENHRL_MAX_LAG", "2")
    warnings = []
    p = learner_parser()
    env_defaults(p, "learner", warn=warnings.append)
    assert p.parse_args([]).max_lag == 2
    assert len(warnings) == 1 and "EIGENHRL_MAX_LAG" in warnings[0] and "EIGENHRL_LEARNER_MAX_LAG" in warnings[0]
    monkeypatch.setenv("EIGENHRL_LEARNER_MAX_LAG", "4")  # the scoped name wins
    assert learner_parser().parse_args([]).max_lag == 4


def test_the_deprecation_warning_reaches_stderr(monkeypatch, capsys):
    monkeypatch.setenv("EIGENHRL_NUM_ENVS", "12")
    assert actor_parser().parse_args([]).num_envs == 12
    assert "use EIGENHRL_ACTOR_NUM_ENVS" in capsys.readouterr().err


@pytest.mark.parametrize("name, value, words", [
    ("EIGENHRL_LEARNER_GAMMA", "high", ["EIGENHRL_LEARNER_GAMMA", "high"]),
    ("EIGENHRL_MODE", "chaotic", ["EIGENHRL_MODE", "stochastic"]),
    ("EIGENHRL_LEARNER_HIDDEN", "64 x", ["EIGENHRL_LEARNER_HIDDEN"]),
])
def test_a_bad_environment_value_is_refused_with_its_name(monkeypatch, capsys, name, value, words):
    monkeypatch.setenv(name, value)
    with pytest.raises(SystemExit):
        learner_parser()
    err = capsys.readouterr().err
    assert all(w in err for w in words), err


def test_nullable_and_boolean_settings_parse_from_flags_and_environment(monkeypatch):
    args = learner_parser().parse_args(["--gate-max-kl", "none", "--no-damped-step", "--max-steps", "50"])
    assert args.gate_max_kl is None and args.damped_step is False and args.max_steps == 50
    monkeypatch.setenv("EIGENHRL_LEARNER_DAMPED_STEP", "0")
    monkeypatch.setenv("EIGENHRL_LEARNER_GATE_MAX_KL", "0.02")
    args = learner_parser().parse_args([])
    assert args.damped_step is False and args.gate_max_kl == 0.02


def test_names_of_the_variables():
    assert env_name("learner", "eval_every") == "EIGENHRL_LEARNER_EVAL_EVERY"
    assert env_name("spectral", "eval_every") == "EIGENHRL_SPECTRAL_EVAL_EVERY"
    assert env_name("actor", "size") == "EIGENHRL_SIZE" and env_name("learner", "run_id") == "EIGENHRL_RUN_ID"

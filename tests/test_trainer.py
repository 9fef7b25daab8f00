import json

import numpy as np
import pytest
import torch

from learner.config import TrainConfig
from learner.local import main as local_main
from learner.trainer import Trainer
from plumbing import checkpoint
from tests.conftest import flat_parameters as _params
from tests.conftest import run_python

SMALL = dict(size=8, mode="deterministic", obs="coords", num_envs=16, batch_steps=512, total_steps=20_000,
             eval_episodes=32, threads=1, max_steps=200)


@pytest.mark.parametrize("algo", ["trpo", "trhpo"])
@pytest.mark.slow
def test_short_training_improves_steps_to_goal(algo):
    trainer = Trainer(TrainConfig(algo=algo, seed=3, max_kl=0.02, **SMALL))
    before = trainer.evaluate()
    for _ in range(25):
        stats = trainer.train_update()
    after = trainer.evaluate()
    assert after["mean_steps"] < 0.5 * before["mean_steps"]
    assert after["success_rate"] >= before["success_rate"]
    assert stats["kl_hier"] <= stats["kl_hier_bound"] + 1e-6


def test_trpo_trains_the_same_whatever_the_settings_it_never_reads():
    from learner.config import UNUSED_BY_TRPO

    def run(**unused):
        t = Trainer(TrainConfig(algo="trpo", seed=0, **SMALL, **unused))
        for _ in range(2):
            t.train_update()
        return _params(t.model)
    assert set(UNUSED_BY_TRPO) == {"mi_weight", "mi_over", "gate_max_kl", "usage_weight", "usage_over", "usage_after"}
    assert torch.equal(run(), run(mi_weight=0.5, mi_over="state", gate_max_kl=0.3, usage_weight=0.7,
                                  usage_over="task", usage_after="task-pull"))
    assert not torch.equal(run(), run(max_kl=0.05))  # a setting TRPO reads does change it


def test_same_seed_same_result_and_other_seed_differs():
    def run(seed):
        t = Trainer(TrainConfig(algo="trhpo", seed=seed, **SMALL))
        figures = [t.train_update()["option0.gain"] for _ in range(3)]
        return _params(t.model), figures
    p1, f1 = run(0)
    p2, f2 = run(0)
    p3, _ = run(1)
    assert torch.equal(p1, p2) and f1 == f2
    assert not torch.equal(p1, p3)


# keypoints: centres are state
@pytest.mark.parametrize("obs,encoder", [("coords", None), pytest.param("onehot", "keypoints", marks=pytest.mark.slow)])
def test_checkpoint_then_resume_gives_the_same_next_update(tmp_path, obs, encoder):
    cfg = TrainConfig(algo="trhpo", seed=5, **{**SMALL, "obs": obs, "encoder": encoder})
    straight = Trainer(cfg)
    for _ in range(2):
        straight.train_update()
    checkpoint.save(tmp_path / "ck.pt", straight.state_dict())
    expected = straight.train_update()
    # another seed: everything comes from the file
    resumed = Trainer(TrainConfig(algo="trhpo", seed=99, **{**SMALL, "obs": obs, "encoder": encoder}))
    with pytest.raises(ValueError, match="seed"):
        resumed.load_state_dict(checkpoint.load(tmp_path / "ck.pt"))
    resumed = Trainer(cfg)
    resumed.train_update()  # advance it elsewhere first: loading must overwrite all of it
    resumed.load_state_dict(checkpoint.load(tmp_path / "ck.pt"))
    got = resumed.train_update()
    assert torch.equal(_params(resumed.model), _params(straight.model))
    for k in ("gate.gain", "option0.gain", "option1.gain", "value_loss", "mi"):
        assert got[k] == expected[k], k


@pytest.mark.slow
def test_trhpo_keeps_all_options_in_use():
    t = Trainer(TrainConfig(algo="trhpo", seed=0, mi_weight=0.05, **SMALL))
    for _ in range(15):
        stats = t.train_update()
    usage = np.array([stats[f"usage{o}"] for o in range(4)])
    assert (usage > 0.05).all() and stats["usage_entropy"] > 0.8 * np.log(4)


@pytest.mark.slow
def test_cli_writes_curve_plot_and_checkpoint_and_resumes(tmp_path, capsys):
    args = ["--size", "8", "--mode", "deterministic", "--obs", "coords", "--num-envs", "8", "--batch-steps", "256",
            "--eval-every", "2", "--eval-episodes", "8", "--threads", "1", "--max-steps", "100", "--out", str(tmp_path)]
    assert local_main(args + ["--total-steps", "1024"]) == 0
    for name in ("curve.csv", "curve.json", "curve.png", "checkpoint.pt", "config.json", "updates.jsonl"):
        assert (tmp_path / name).exists(), name
    rows = json.loads((tmp_path / "curve.json").read_text())
    assert [r["update"] for r in rows] == [0, 2, 4]  # the untrained policy first
    assert {"success_rate", "mean_steps", "ratio_to_optimal", "mi"} <= rows[1].keys()
    with open(tmp_path / "updates.jsonl", "a") as f:  # an update done after the checkpoint, then stopped
        f.write('{"gate.kl": 0.5}\n')
    assert local_main(args + ["--total-steps", "2048", "--resume"]) == 0
    rows = json.loads((tmp_path / "curve.json").read_text())
    assert [r["update"] for r in rows] == [0, 2, 4, 6, 8]
    updates = (tmp_path / "updates.jsonl").read_text().splitlines()
    assert len(updates) == 8 and '{"gate.kl": 0.5}' not in updates
    out = capsys.readouterr().out
    assert "resumed from" in out and "upd 8" in out
    final = json.loads(out.strip().splitlines()[-1])
    assert final["untrained"]["update"] == 0 and final["final"]["update"] == 8 and "wall_s" in final


@pytest.mark.slow
def test_cli_stops_once_both_bounds_hold_over_two_evaluations(tmp_path, capsys):
    args = ["--size", "8", "--mode", "deterministic", "--obs", "coords", "--num-envs", "8", "--batch-steps", "256",
            "--eval-every", "1", "--eval-episodes", "8", "--max-steps", "100", "--total-steps", "25600"]
    # a bound every evaluation meets: the run stops at the second trained evaluation, not before
    assert local_main(args + ["--out", str(tmp_path / "easy"), "--target-success", "0", "--target-ratio", "1000"]) == 0
    rows = json.loads((tmp_path / "easy" / "curve.json").read_text())
    assert [r["update"] for r in rows] == [0, 1, 2]
    # a ratio no policy can reach: success alone does not stop it, it runs to the budget
    assert local_main(args[:-1] + ["1024", "--out", str(tmp_path / "hard"), "--target-success", "0",
                                   "--target-ratio", "1"]) == 0
    rows = json.loads((tmp_path / "hard" / "curve.json").read_text())
    assert rows[-1]["update"] == 4
    final = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert final["target_reached"] is False and final["untrained"]["update"] == 0


def test_target_needs_consecutive_trained_evaluations_and_checks_its_bounds():
    from learner.stopping import Target

    good, bad = {"success_rate": 0.97, "ratio_to_optimal": 1.1}, {"success_rate": 0.99, "ratio_to_optimal": 3.0}
    t = Target(0.95, 1.2)
    assert not t.reached([{"update": 0, **good}, {"update": 5, **good}])  # the untrained row does not count
    assert not t.reached([{"update": 5, **good}, {"update": 10, **bad}, {"update": 15, **good}])
    assert t.reached([{"update": 5, **bad}, {"update": 10, **good}, {"update": 15, **good}])
    assert not Target().reached([{"update": 5, **good}] * 3)  # no target: never
    for kwargs, name in (({"success": 1.5}, "target_success"), ({"ratio": 0.5}, "target_ratio"),
                         ({"ratio": float("nan")}, "target_ratio")):
        with pytest.raises(ValueError, match=name):
            Target(**kwargs)


@pytest.mark.slow
def test_cli_help_and_bad_config():
    out = run_python("-m", "learner.local", "--help")
    assert out.returncode == 0
    for flag in ("--size", "--mode", "--obs", "--layout", "--algo", "--options", "--option-duration", "--mi-weight",
                 "--max-kl", "--batch-steps", "--gamma", "--gae-lambda", "--total-steps", "--seed", "--out"):
        assert flag in out.stdout
    bad = run_python("-m", "learner.local", "--batch-steps", "100", "--num-envs", "64")
    assert bad.returncode == 2 and "batch_steps" in bad.stderr


def test_gate_only_mutual_information_variant_trains_and_bad_choice_is_refused():
    t = Trainer(TrainConfig(algo="trhpo", seed=0, mi_over="state", mi_weight=0.1, **SMALL))
    for _ in range(3):
        stats = t.train_update()
    assert stats["gate.samples"] > 0 and np.isfinite(stats["mi"])
    with pytest.raises(ValueError, match="mi_over"):
        TrainConfig(mi_over="actions")


def test_greedy_evaluation_reports_both_policies_and_acts_deterministically():
    t = Trainer(TrainConfig(algo="trhpo", seed=0, eval_greedy=True, **SMALL))
    for _ in range(3):
        t.train_update()
    ev = t.evaluate()
    for k in ("success_rate", "ratio_to_optimal", "greedy_success_rate", "greedy_ratio_to_optimal",
              "greedy_mean_steps"):
        assert k in ev and np.isfinite(ev[k]), k
    from learner.evaluate import evaluate
    a = evaluate(t.model, t.env_options, 8, t.cfg.option_duration, seed=1, greedy=True)
    b = evaluate(t.model, t.env_options, 8, t.cfg.option_duration, seed=2, greedy=True)
    # deterministic room, greedy policy: the seed of the sampler does not matter
    assert (a["success_rate"], a["mean_steps"]) == (b["success_rate"], b["mean_steps"])


def test_entropy_weight_and_damped_step_options_train():
    for extra in ({"entropy_weight": 0.01}, {"damped_step": True}):
        t = Trainer(TrainConfig(algo="trhpo", seed=0, **SMALL, **extra))
        for _ in range(2):
            stats = t.train_update()
        assert np.isfinite(stats["option0.gain"]) and stats["kl_hier"] <= stats["kl_hier_bound"] + 1e-6
    with pytest.raises(ValueError, match="entropy_weight"):
        TrainConfig(entropy_weight=-1.0)


def test_usage_weight_moves_the_gate_towards_an_option_it_has_stopped_picking():
    import copy

    base = Trainer(TrainConfig(algo="trhpo", seed=0, mi_weight=0.0, usage_weight=0.0, **SMALL))
    with torch.no_grad():
        base.model.gate.out.bias[0, 0] = -4.0  # the gate almost never picks option 0
    probe = base.model.preprocess(base.actor.collect(8).obs.reshape(-1, *base.env.single_observation_space.shape))
    share = lambda t: t.model.gate_logp(probe).exp()[:, 0].mean().item()
    before = share(base)
    shares = {}
    for eta in (0.0, 1.0):
        t = copy.deepcopy(base)
        t.cfg = TrainConfig(algo="trhpo", seed=0, mi_weight=0.0, usage_weight=eta, **SMALL)
        stats = t.train_update()
        shares[eta] = share(t)
        assert stats["gate.kl"] <= t.cfg.delta_gate * 1.5 and np.isfinite(stats["usage_shortfall"])
    assert shares[1.0] > 1.5 * before and shares[1.0] > 1.5 * shares[0.0]
    with pytest.raises(ValueError, match="usage_weight"):
        TrainConfig(usage_weight=-0.1)


def test_a_checkpoint_from_before_the_usage_term_resumes_only_without_it():
    state = Trainer(TrainConfig(algo="trhpo", seed=0, usage_weight=0.0, **SMALL)).state_dict()
    del state["config"]["usage_weight"]
    with pytest.raises(ValueError, match="usage_weight"):
        Trainer(TrainConfig(algo="trhpo", seed=0, usage_weight=0.3, **SMALL)).load_state_dict(state)
    Trainer(TrainConfig(algo="trhpo", seed=0, usage_weight=0.0, **SMALL)).load_state_dict(state)


def test_learning_plot_styles_group_seeds_of_a_family():
    from learner.curves import _style

    labels = ["trpo-s0", "trhpo-s0", "trpo-s1", "trhpo-rgb-s0"]
    a, b, c, d = (_style(n, labels, 50) for n in labels)
    assert a["color"] == c["color"] and a["ls"] != c["ls"]  # one family, two seeds
    assert len({a["color"], b["color"], d["color"]}) == 3 and "marker" not in a
    assert _style("trpo-s0", labels, 1)["marker"] == "o"  # a run that stopped after one evaluation


def _acted_evaluation(model, env_options, episodes, tau, seed):
    """The evaluation as the actors act: a network forward pass per env step (HierarchicalActor)."""
    from actors.fourrooms import FourRoomsVectorEnv
    from actors.rollout import HierarchicalActor

    env = FourRoomsVectorEnv(num_envs=episodes, **env_options)
    actor = HierarchicalActor(env, model, tau, seed)
    done, length, success = np.zeros(episodes, bool), np.zeros(episodes, np.int64), np.zeros(episodes, bool)
    while not done.all():
        info = actor.step(active=~done)["info"]
        if "episode" in info:
            new = info["_episode"] & ~done
            length[new], success[new] = info["episode"]["l"][new], info["episode"]["r"][new] > 0
            done |= new
    return length, success


@pytest.mark.parametrize("obs", ["coords", pytest.param("onehot", marks=pytest.mark.slow),
                                 pytest.param("rgb", marks=pytest.mark.slow)])
def test_tabulated_evaluation_draws_what_the_acting_policy_draws(obs):
    """The policy table gives every episode the length and outcome that acting step by step gives,
    on a stochastic room where the episodes differ, from a policy that is no longer uniform."""
    from learner.evaluate import evaluate

    t = Trainer(TrainConfig(algo="trhpo", seed=1, **{**SMALL, "mode": "stochastic", "obs": obs}))
    for _ in range(3):
        t.train_update()
    length, success = _acted_evaluation(t.model, t.env_options, 48, t.cfg.option_duration, seed=7)
    ev = evaluate(t.model, t.env_options, 48, t.cfg.option_duration, seed=7)
    assert len(set(length.tolist())) > 5  # the episodes differ: the comparison can tell draws apart
    assert ev["mean_steps"] == pytest.approx(length.mean())
    assert ev["success_rate"] == pytest.approx(success.mean())
    other = evaluate(t.model, t.env_options, 48, t.cfg.option_duration, seed=8)
    assert other["mean_steps"] != ev["mean_steps"]


def test_training_envs_take_their_own_step_limit_and_evaluation_keeps_the_env_s():
    from actors.fourrooms import WorldConfig

    cfg = TrainConfig(size=8, mode="stochastic", obs="coords", num_envs=16, batch_steps=16 * 40, total_steps=10_000,
                      eval_episodes=16, train_max_steps=6, seed=0)
    t = Trainer(cfg)
    rollout = t.actor.collect(40)
    lengths = []
    for b in range(16):  # episode lengths per env from the done flags: none may outlast the training limit
        done = np.flatnonzero(rollout.terminated[:, b] | rollout.truncated[:, b])
        lengths += np.diff(np.concatenate([[-1], done])).tolist()
    assert max(lengths) == 6 and rollout.truncated.any()
    assert (rollout.truncated.sum(0) > 0).sum() > 8  # the untrained policy hits the limit in most envs
    assert t.cfg.world.env_options["max_steps"] is None and "train_max_steps" not in t.cfg.world.env_options
    assert t.cfg.world.train_env_options["max_steps"] == 6
    assert t.evaluate()["mean_steps"] > 6  # evaluation runs to the env's limit (10 x 33 free cells)
    with pytest.raises(ValueError, match="train_max_steps"):
        WorldConfig(train_max_steps=0)
    with pytest.raises(ValueError, match="train_max_steps"):
        Trainer(TrainConfig(size=8, train_max_steps=-3))


def test_a_run_stopped_by_a_signal_keeps_every_update_line_up_to_its_checkpoint(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    from tests.conftest import ROOT

    args = ["--size", "8", "--mode", "deterministic", "--obs", "coords", "--num-envs", "8", "--batch-steps", "256",
            "--eval-every", "50", "--eval-episodes", "8", "--threads", "1", "--max-steps", "100",
            "--checkpoint-every", "1", "--total-steps", "10000000", "--out", str(tmp_path)]
    proc = subprocess.Popen([sys.executable, "-m", "learner.local", *args], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and checkpoint_updates(tmp_path) < 12:
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
    finally:
        proc.kill()
    saved = checkpoint_updates(tmp_path)
    assert saved >= 12
    assert len((tmp_path / "updates.jsonl").read_text().splitlines()) >= saved


def checkpoint_updates(folder) -> int:
    """The updates in a run folder's checkpoint, 0 before the first (checkpoint.save renames atomically)."""
    path = folder / "checkpoint.pt"
    return int(checkpoint.load(path)["updates"]) if path.exists() else 0


def test_tabulated_evaluation_ends_eigenoptions_where_the_actors_do():
    """With eigen_stop no-raise the table's episodes match acting step by step, which ends an eigenoption
    after a step that does not raise its φ; evaluated as if it ran its τ steps, they differ."""
    from learner.evaluate import evaluate

    cfg = TrainConfig(algo="trhpo", seed=1, **{**SMALL, "mode": "stochastic", "obs": "coords"}, options=2,
                      eigenoptions="exact", eigenfunctions=1, eigen_stop="no-raise")
    t = Trainer(cfg)
    for _ in range(2):
        t.train_update()
    length, success = _acted_evaluation(t.model, t.env_options, 48, cfg.option_duration, seed=7)
    ev = evaluate(t.model, t.env_options, 48, cfg.option_duration, seed=7)
    assert len(set(length.tolist())) > 5
    assert ev["mean_steps"] == pytest.approx(length.mean())
    assert ev["success_rate"] == pytest.approx(success.mean())
    t.model.eigen_stop = "tau"
    assert evaluate(t.model, t.env_options, 48, cfg.option_duration, seed=7)["mean_steps"] != ev["mean_steps"]


def test_cli_saves_the_switch_and_a_branch_from_it_goes_on_from_there(tmp_path, capsys):
    args = ["--size", "8", "--mode", "stochastic", "--obs", "coords", "--num-envs", "16", "--batch-steps", "512",
            "--options", "2", "--eigenoptions", "exact", "--eigenfunctions", "1", "--usage-task-below", "1000",
            "--eval-every", "1", "--threads", "1", "--total-steps", "2048", "--seed", "0"]
    parent, branch = tmp_path / "parent", tmp_path / "branch"
    assert local_main(args + ["--out", str(parent)]) == 0
    rows = json.loads((parent / "curve.json").read_text())
    switch = next(r["update"] for r in rows if r["update"] > 0 and r["success_rate"] >= 0.95)
    saved = checkpoint.load(parent / "switch.pt")
    assert saved["updates"] == switch and saved["curve"][-1]["update"] == switch
    branch_args = ["--out", str(branch), "--branch-from", str(parent / "switch.pt")]
    assert local_main(args + ["--mi-after", "task"] + branch_args) == 0
    assert f"branched from {parent / 'switch.pt'} at update {switch}" in capsys.readouterr().out
    assert json.loads((branch / "curve.json").read_text())[:switch + 1] == rows[:switch + 1]
    lines = (branch / "updates.jsonl").read_text().splitlines()
    assert len(lines) == 4 and lines[:switch] == (parent / "updates.jsonl").read_text().splitlines()[:switch]
    assert json.loads((branch / "branch.json").read_text())["update"] == switch
    assert not (branch / "switch.pt").exists()  # it switched before it began
    assert local_main(args + ["--seed", "1", "--out", str(tmp_path / "other"),
                              "--branch-from", str(parent / "switch.pt")]) == 2
    assert "seed=0 (now 1)" in capsys.readouterr().err
    assert local_main(args + ["--out", str(tmp_path / "none"), "--branch-from", str(tmp_path / "nothing.pt")]) == 2
    assert "no checkpoint at" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        local_main(args + ["--out", str(branch), "--resume", "--branch-from", str(parent / "switch.pt")])

"""A run folder is read back only when its config is the one the flags give (learner.runs, for bench/learning.py)."""

import json

from learner.runs import expected_config, option_usage, previous_run

FLAGS = ["--size", "8", "--mode", "stochastic", "--batch-steps", "256", "--num-envs", "8", "--total-steps", "1024"]


def _run(folder, flags, last_steps, checkpoint=False, success=0.5, ratios=(9.0, 9.0)):
    folder.mkdir()
    (folder / "config.json").write_text(json.dumps(expected_config(flags)))
    rows = [{"update": 0, "env_steps": 0, "success_rate": 0.1, "ratio_to_optimal": 50.0},
            {"update": 1, "env_steps": 512, "success_rate": success, "ratio_to_optimal": ratios[0]},
            {"update": 2, "env_steps": last_steps, "success_rate": success, "ratio_to_optimal": ratios[1]}]
    (folder / "curve.json").write_text(json.dumps(rows))
    if checkpoint:
        (folder / "checkpoint.pt").write_bytes(b"")


def test_finished_unfinished_and_different_runs_are_told_apart(tmp_path):
    _run(tmp_path / "done", FLAGS, 1024)
    assert previous_run(tmp_path / "done", FLAGS) == "finished"
    assert previous_run(tmp_path / "done", FLAGS + ["--gamma", "0.9"]) is None  # another config: run it afresh
    _run(tmp_path / "half", FLAGS, 768, checkpoint=True)
    assert previous_run(tmp_path / "half", FLAGS) == "resumable"
    _run(tmp_path / "lost", FLAGS, 768)  # no checkpoint to go on from
    assert previous_run(tmp_path / "lost", FLAGS) is None
    assert previous_run(tmp_path / "absent", FLAGS) is None
    longer = [a if a != "1024" else "2048" for a in FLAGS]  # a larger budget continues the finished run
    _run(tmp_path / "extend", FLAGS, 1024, checkpoint=True)
    assert previous_run(tmp_path / "extend", longer) == "resumable"


def test_a_run_that_stopped_at_its_target_success_is_finished(tmp_path):
    stopping = FLAGS + ["--target-success", "0.8"]
    _run(tmp_path / "reached", stopping, 768, checkpoint=True, success=0.85)
    assert previous_run(tmp_path / "reached", stopping) == "finished"
    _run(tmp_path / "short", stopping, 768, checkpoint=True, success=0.6)
    assert previous_run(tmp_path / "short", stopping) == "resumable"
    assert previous_run(tmp_path / "reached", FLAGS) == "resumable"  # without a target it goes on
    assert previous_run(tmp_path / "reached", stopping + ["--target-hold", "3"]) == "resumable"  # 2 of 3 held


def test_a_run_whose_ratio_is_not_yet_held_is_resumed(tmp_path):
    stopping = FLAGS + ["--target-success", "0.8", "--target-ratio", "1.5"]
    _run(tmp_path / "close", stopping, 768, checkpoint=True, success=0.9, ratios=(1.9, 1.4))
    assert previous_run(tmp_path / "close", stopping) == "resumable"
    _run(tmp_path / "held", stopping, 768, checkpoint=True, success=0.9, ratios=(1.4, 1.3))
    assert previous_run(tmp_path / "held", stopping) == "finished"


def test_trpo_runs_that_differ_only_in_settings_trpo_never_reads_are_the_same_run(tmp_path):
    _run(tmp_path / "trpo", FLAGS + ["--algo", "trpo", "--mi-weight", "0.01"], 1024)
    assert previous_run(tmp_path / "trpo", FLAGS + ["--algo", "trpo", "--mi-weight", "0.05"]) == "finished"
    assert previous_run(tmp_path / "trpo", FLAGS + ["--algo", "trpo", "--max-kl", "0.02"]) is None
    _run(tmp_path / "trhpo", FLAGS + ["--algo", "trhpo", "--mi-weight", "0.01"], 1024)
    assert previous_run(tmp_path / "trhpo", FLAGS + ["--algo", "trhpo", "--mi-weight", "0.05"]) is None


def test_option_usage_averages_each_options_share_over_the_last_updates(tmp_path):
    lines = [{"usage0": 0.9, "usage1": 0.1}] * 5 + [{"usage0": 0.5, "usage1": 0.5}] * 10
    (tmp_path / "updates.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lines))
    assert option_usage(tmp_path) == [0.5, 0.5]
    assert option_usage(tmp_path, last=15) == [(5 * 0.9 + 10 * 0.5) / 15, (5 * 0.1 + 10 * 0.5) / 15]


def test_a_saved_config_from_before_the_usage_term_ran_without_it(tmp_path):
    old = FLAGS + ["--algo", "trhpo", "--usage-weight", "0"]
    _run(tmp_path / "old", old, 1024)
    config = json.loads((tmp_path / "old" / "config.json").read_text())
    del config["usage_weight"]
    (tmp_path / "old" / "config.json").write_text(json.dumps(config))
    assert previous_run(tmp_path / "old", old) == "finished"
    assert previous_run(tmp_path / "old", FLAGS + ["--algo", "trhpo", "--usage-weight", "0.3"]) is None

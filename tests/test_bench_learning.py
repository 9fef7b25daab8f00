"""bench/learning.py reads back a finished run only when its config is the one the flags give."""

import json

from bench.learning import expected_config, previous_run

FLAGS = ["--size", "8", "--mode", "stochastic", "--batch-steps", "256", "--num-envs", "8", "--total-steps", "1024"]


def _run(folder, flags, last_steps, checkpoint=False):
    folder.mkdir()
    (folder / "config.json").write_text(json.dumps(expected_config(flags)))
    (folder / "curve.json").write_text(json.dumps([{"env_steps": 512}, {"env_steps": last_steps}]))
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

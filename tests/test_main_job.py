"""What the README's main job rests on: one set of training defaults, the stop rule in the service,
threads that fit the host, and the progress line the runner shows."""

import json
import queue

import pytest

from deploy.runner import summarise
from learner.cli import IN_PROCESS
from learner.local import build_parser as local_parser
from learner.service import LearnerService
from learner.service import build_parser as service_parser
from plumbing.runtime import EventLog, StopSignal, fit_threads
from plumbing.telemetry import Telemetry
from tests.factories import Lines
from tests.test_services import SMALL, _chunk

pytestmark = pytest.mark.timeout(120)


def _settings(parser) -> dict:
    return {a.dest: a.default for a in parser._actions if a.option_strings and a.dest != "help"}


def test_both_learners_take_every_training_setting_with_the_same_default(monkeypatch):
    for name in [k for k in __import__("os").environ if k.startswith("EIGENHRL_")]:
        monkeypatch.delenv(name)
    local, service = _settings(local_parser()), _settings(service_parser())
    only_local = {"out", "resume", "branch_from", *IN_PROCESS}
    assert set(local) - only_local <= set(service)
    differ = {k: (local[k], service[k]) for k in set(local) - only_local if local[k] != service[k]}
    assert differ == {"threads": (1, 0)}  # the service fits its threads to the host (0: auto)


def test_threads_fit_the_cores_the_others_leave():
    assert fit_threads(0, busy_elsewhere=1, cores=2) == 1
    assert fit_threads(0, busy_elsewhere=0, cores=2) == 2
    assert fit_threads(0, busy_elsewhere=5, cores=2) == 1  # never below one
    assert fit_threads(3, busy_elsewhere=1, cores=2) == 3  # an explicit count wins
    with pytest.raises(ValueError, match="threads"):
        fit_threads(-1)


def _fake_eval(svc, rows):
    """The service's evaluation, replaced by a scripted sequence of results."""
    it = iter(rows)

    def evaluate():
        return {"success_rate": 0.0, "ratio_to_optimal": 1.0, "mean_steps": 1.0, **next(it)}
    svc.learner.evaluate = evaluate


def test_service_stops_only_when_both_bounds_hold_over_two_evaluations(tmp_path):
    args = service_parser().parse_args(SMALL + ["--batch-steps", "64", "--eval-every", "1", "--run-dir", str(tmp_path),
                                                "--target-success", "0.95", "--target-ratio", "1.2"])
    lines = Lines()
    svc = LearnerService(args, EventLog("learner", lines), StopSignal())
    svc.tele, svc.inbox = Telemetry("t", "learner", "learner", "off"), queue.Queue()  # not opened
    svc.weights_pub = type("NoPub", (), {"put": lambda *a, **kw: None})()
    svc.learner.curve.append({"update": 0, "env_steps": 0, "success_rate": 0.99, "ratio_to_optimal": 1.1})
    _fake_eval(svc, [{"success_rate": 0.99, "ratio_to_optimal": 3.0},   # success alone: no
                     {"success_rate": 0.97, "ratio_to_optimal": 1.1},   # once: not yet
                     {"success_rate": 0.90, "ratio_to_optimal": 1.1},   # broken
                     {"success_rate": 0.96, "ratio_to_optimal": 1.15},
                     {"success_rate": 0.98, "ratio_to_optimal": 1.05}])  # twice in a row: done
    done_at = None
    for update in range(1, 6):
        svc.receive(_chunk(svc.version, seq=update))
        svc.train()
        if svc.done and done_at is None:
            done_at = update
    assert done_at == 5
    events = [json.loads(line) for line in lines.lines]
    finished = [e for e in events if e["event"] == "finished"][-1]
    assert finished["target_reached"] is True
    assert finished["untrained"]["update"] == 0 and finished["final"]["update"] == 5
    progress = [e for e in events if e["event"] == "update"][-1]
    assert progress["steps_per_s"] > 0 and progress["eta_s"] is not None and progress["last_success"] == 0.98


def test_a_bad_target_is_refused_with_its_name(tmp_path):
    args = service_parser().parse_args(SMALL + ["--target-ratio", "0.5", "--run-dir", str(tmp_path)])
    with pytest.raises(ValueError, match="target_ratio"):
        LearnerService(args, EventLog("learner", Lines()), StopSignal())


def test_runner_shows_one_progress_line_and_the_final_report():
    update = {"event": "update", "version": 12, "env_steps": 49152, "steps_per_s": 4321.0, "eta_s": 95.0,
              "total_updates": 732, "last_success": 0.97, "last_ratio": 1.31, "wall_s": 11.0}
    line = summarise(json.dumps(update))
    for part in ("update 12/732", "49,152 env steps", "4,321 steps/s", "success 0.97", "steps/opt 1.31", "ETA"):
        assert part in line
    final = {"event": "finished", "target": "success >= 0.95", "target_reached": True, "wall_s": 190,
             "untrained": {"update": 0, "env_steps": 0, "success_rate": 0.9, "ratio_to_optimal": 27.6},
             "final": {"update": 200, "env_steps": 819200, "success_rate": 0.97, "ratio_to_optimal": 1.1}}
    report = summarise(json.dumps(final))
    assert "reached" in report and "untrained" in report and "27.60" in report and "819,200" in report
    assert summarise(json.dumps({"event": "weights", "version": 3})) is None


def test_the_shipped_deploy_file_keeps_the_busy_threads_within_two_cores(monkeypatch):
    """On a 2-core host the learner's update and the spectral worker's training, both always busy, fit
    the cores; the stop rule is the one the README names."""
    import yaml

    from spectral_worker.service import build_parser as spectral_parser
    from tests.conftest import ROOT

    doc = yaml.safe_load((ROOT / "deploy" / "process-compose.yaml").read_text())
    env = lambda name: dict(e.split("=", 1) for e in doc["processes"][name].get("environment", []))
    learner_env = env("learner")
    assert learner_env["EIGENHRL_LEARNER_TARGET_SUCCESS"] == "0.95"
    assert learner_env["EIGENHRL_LEARNER_TARGET_RATIO"] == "1.2"
    for name in [k for k in __import__("os").environ if k.startswith("EIGENHRL_")]:
        monkeypatch.delenv(name)
    for key, value in {**env("spectral")}.items():
        monkeypatch.setenv(key, value)
    spectral_threads = spectral_parser().parse_args([]).threads
    for key in env("spectral"):
        monkeypatch.delenv(key)
    for key, value in learner_env.items():
        monkeypatch.setenv(key, value)
    args = service_parser().parse_args([])
    learner_threads = fit_threads(args.threads, args.host_busy, cores=2)
    assert args.host_busy == spectral_threads and learner_threads + spectral_threads == 2

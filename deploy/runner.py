"""A small runner for process-compose files: ``python -m deploy up [-f FILE]``.

It starts the processes in dependency order (``process_started``,
``process_healthy`` through exec readiness probes, ``process_completed``,
``process_completed_successfully``), runs ``replicas`` copies with
``PC_REPLICA_NUM`` set, restarts on failure with backoff, ends the project
when a process with ``exit_on_end`` ends, and on SIGTERM/SIGINT shuts down in
reverse dependency order: the configured signal to each process group, then
SIGKILL after its timeout, so no child is left behind. Each process runs with
``bash -c`` like under process-compose; its output goes to ``log_location``
or, without one, to this runner's stdout prefixed by its name.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from plumbing.runtime import EventLog, StopSignal, format_duration

from .compose import Process, Project


SHOWN = ("version", "env_steps", "success_rate", "ratio_to_optimal", "mean_score", "mi", "usage_entropy", "actors",
         "actor", "error", "received", "trained", "dropped_stale")
CHATTY = ("weights", "applied", "eval")  # the progress line and the final report carry what matters of these


def summarise(line: str) -> str | None:
    """A short human line for a structured log line (None for the chattiest events)."""
    try:
        record = json.loads(line)
    except ValueError:
        return line.rstrip()
    event = record.get("event")
    if event in CHATTY:
        return None
    if event == "update" and "steps_per_s" in record:
        return progress_line(record)
    if event == "finished" and "final" in record:
        return final_report(record)
    parts = [f"{k}={_short(record[k])}" for k in SHOWN if k in record]
    return f"{event} " + " ".join(parts)


def progress_line(r: dict) -> str:
    """update, env steps, env-steps/s, success, steps/optimal (the last evaluation's) and the ETA of
    the step budget (the run stops sooner once it reaches its target)."""
    eta = r.get("eta_s")
    succ, ratio = r.get("last_success"), r.get("last_ratio")
    return (f"update {r['version']}/{r.get('total_updates', '?')}  {r['env_steps']:,} env steps  "
            f"{r['steps_per_s']:,.0f} steps/s  success {_short(succ) if succ is not None else '-'}  "
            f"steps/opt {_short(ratio) if ratio is not None else '-'}  "
            f"ETA <= {format_duration(eta) if eta is not None else '?'}  "
            f"({format_duration(r.get('wall_s', 0))} so far)")


def final_report(r: dict) -> str:
    rows = []
    for label in ("untrained", "final"):
        e = r.get(label)
        if e:
            rows.append(f"  {label:9s} update {e['update']:>4}  {e['env_steps']:>10,} env steps  "
                        f"success {e['success_rate']:.3f}  steps/opt {e['ratio_to_optimal']:.2f}")
    verdict = "reached" if r.get("target_reached") else "NOT reached"
    return (f"finished after {format_duration(r.get('wall_s', 0))} of training: target ({r.get('target')}) {verdict}\n"
            + "\n".join(rows))


def _short(v) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


@dataclass
class Instance:
    """One running (or finished) replica of a process."""

    spec: Process
    replica: int
    name: str
    popen: subprocess.Popen | None = None
    started: bool = False
    healthy: bool = False
    exit_code: int | None = None
    restarts: int = 0
    next_start: float = 0.0
    finished: bool = False  # exited and will not be restarted
    log_file: object = None
    probe_thread: threading.Thread | None = None
    probe_popen: subprocess.Popen | None = None  # the probe run in flight, if any
    stop_probe: threading.Event = field(default_factory=threading.Event)


class Runner:
    def __init__(self, project: Project, log: EventLog, stop: StopSignal, base_env: dict[str, str] | None = None,
                 follow: tuple[str, ...] = (), only: tuple[str, ...] = ()):
        self.project, self.log, self.stop = project, log, stop
        self.follow = set(follow)
        self.env = dict(os.environ if base_env is None else base_env)
        self.env.update(project.environment)
        # the venv's python first, so `python -m ...` commands find this installation
        self.env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), self.env.get("PATH", "")])
        self.order = project.order(only)
        self.instances: dict[str, list[Instance]] = {
            name: [Instance(project.processes[name], r,
                            name if project.processes[name].replicas == 1 else f"{name}-{r}")
                   for r in range(project.processes[name].replicas)] for name in self.order}
        self._wake = threading.Event()
        self._out = threading.Lock()
        self._progress_shown = False
        self.exit_code = 0

    # conditions -------------------------------------------------------------------
    def _satisfied(self, dep: str, condition: str) -> bool:
        insts = self.instances[dep]
        if condition == "process_started":
            return all(i.started for i in insts)
        if condition == "process_healthy":
            return all(i.healthy for i in insts)
        if condition == "process_completed":
            return all(i.finished for i in insts)
        return all(i.finished and i.exit_code == 0 for i in insts)

    def _ready_to_start(self, inst: Instance) -> bool:
        return all(self._satisfied(d, c) for d, c in inst.spec.depends_on.items())

    # starting and probing -------------------------------------------------------------
    def _start(self, inst: Instance) -> None:
        spec = inst.spec
        env = {**self.env, **spec.environment, "PC_REPLICA_NUM": str(inst.replica), "PC_PROC_NAME": inst.name}
        out = None
        if spec.log_location:
            path = Path(spec.log_location.replace("{replica}", str(inst.replica)))
            if spec.replicas > 1 and "{replica}" not in spec.log_location:
                path = path.with_name(f"{path.stem}-{inst.replica}{path.suffix}")
            path.parent.mkdir(parents=True, exist_ok=True)
            inst.log_file = out = open(path, "a", buffering=1)
        inst.popen = subprocess.Popen(["bash", "-c", spec.command], env=env, cwd=spec.working_dir,
                                      stdout=out or subprocess.PIPE, stderr=subprocess.STDOUT,
                                      start_new_session=True, text=True)
        if out is None or spec.name in self.follow:
            if out is not None:  # follow a logged process: tail its file
                threading.Thread(target=self._tail, args=(inst, Path(out.name)), daemon=True).start()
            else:
                threading.Thread(target=self._relay, args=(inst.name, inst.popen), daemon=True).start()
        inst.started, inst.healthy, inst.exit_code = True, False, None
        self.log("started", process=inst.name, pid=inst.popen.pid, restarts=inst.restarts)
        if spec.readiness is not None:
            inst.stop_probe = threading.Event()
            inst.probe_thread = threading.Thread(target=self._probe, args=(inst,), daemon=True)
            inst.probe_thread.start()

    def _relay(self, name: str, popen: subprocess.Popen) -> None:
        for line in popen.stdout:
            sys.stdout.write(f"[{name}] {line}")
            sys.stdout.flush()

    def _tail(self, inst: Instance, path: Path) -> None:
        with open(path) as f:
            f.seek(0, 2)
            while inst.popen is not None and (inst.popen.poll() is None or f.tell() < path.stat().st_size):
                line = f.readline()
                if not line:
                    time.sleep(0.2)
                    continue
                summary = summarise(line)
                if summary:
                    self._show(f"[{inst.name}] {summary}", summary.startswith("update "))

    def _show(self, text: str, progress: bool = False) -> None:
        """One line on stdout; on a terminal, progress lines overwrite each other."""
        with self._out:
            tty = sys.stdout.isatty()
            if self._progress_shown and not progress:
                sys.stdout.write("\n")
            if progress and tty:
                sys.stdout.write("\r" + text + "\x1b[K")
            else:
                sys.stdout.write(text + "\n")
            self._progress_shown = progress and tty
            sys.stdout.flush()

    def _run_probe(self, inst: Instance, probe, env: dict) -> bool:
        """One probe run; shutdown kills a probe still in flight, so none outlives the runner."""
        popen = subprocess.Popen(["bash", "-c", probe.command], env=env, cwd=probe.working_dir,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        inst.probe_popen = popen
        try:
            return popen.wait(probe.timeout) == 0
        except subprocess.TimeoutExpired:
            self._kill_group(popen)
            return False
        finally:
            inst.probe_popen = None

    @staticmethod
    def _kill_group(popen: subprocess.Popen) -> None:
        _killpg(popen.pid, signal.SIGKILL)
        popen.wait()

    def _probe(self, inst: Instance) -> None:
        probe, env = inst.spec.readiness, {**self.env, **inst.spec.environment, "PC_REPLICA_NUM": str(inst.replica)}
        if inst.stop_probe.wait(probe.initial_delay):
            return
        ok = bad = 0
        while not inst.stop_probe.is_set():
            passed = self._run_probe(inst, probe, env)
            ok, bad = (ok + 1, 0) if passed else (0, bad + 1)
            if ok >= probe.success_threshold and not inst.healthy:
                inst.healthy = True
                self.log("healthy", process=inst.name)
                self._wake.set()
            if bad == probe.failure_threshold:
                inst.healthy = False
                self.log("not_ready", process=inst.name, failures=bad)
            if inst.stop_probe.wait(probe.period):
                return

    # the loop -----------------------------------------------------------------------
    def run(self) -> int:
        self.log("up", file=str(self.project.path), processes=self.order)
        while not self.stop.is_set():
            now = time.monotonic()
            for name in self.order:
                for inst in self.instances[name]:
                    self._tend(inst, now)
            if all(i.finished for insts in self.instances.values() for i in insts):
                self.log("all_finished")
                break
            self._wake.wait(0.2)
            self._wake.clear()
        self.shutdown()
        return self.exit_code

    def _tend(self, inst: Instance, now: float) -> None:
        if inst.finished:
            return
        if inst.popen is None:
            if now >= inst.next_start and self._ready_to_start(inst):
                self._start(inst)
            return
        code = inst.popen.poll()
        if code is None:
            return
        inst.stop_probe.set()
        inst.exit_code, inst.healthy = code, False
        self.log("exited", process=inst.name, exit_code=code)
        spec = inst.spec
        again = spec.restart == "always" or (spec.restart == "on_failure" and code != 0)
        if again and (spec.max_restarts == 0 or inst.restarts < spec.max_restarts):
            inst.restarts += 1
            inst.popen, inst.next_start = None, now + spec.backoff
            self.log("restarting", process=inst.name, in_seconds=spec.backoff, restarts=inst.restarts)
            return
        inst.finished = True
        if code != 0:
            self.exit_code = 1
        if spec.exit_on_end:
            self.log("exit_on_end", process=inst.name, exit_code=code)
            self.stop.set()

    def shutdown(self) -> None:
        """Stop everything, dependents first; then any probe still in flight."""
        for name in reversed(self.order):
            insts = [i for i in self.instances[name] if i.popen is not None and i.popen.poll() is None]
            for inst in insts:
                inst.stop_probe.set()
                self._signal(inst, inst.spec.signal)
            for inst in insts:
                try:
                    inst.popen.wait(inst.spec.shutdown_timeout)
                except subprocess.TimeoutExpired:
                    self.log("kill", process=inst.name, after_seconds=inst.spec.shutdown_timeout)
                    self._signal(inst, signal.SIGKILL)
                    inst.popen.wait()
                self._signal(inst, signal.SIGKILL)  # whatever the process left in its group
                self.log("stopped", process=inst.name, exit_code=inst.popen.returncode)
        for insts in self.instances.values():
            for inst in insts:
                inst.stop_probe.set()
                probe = inst.probe_popen
                if probe is not None and probe.poll() is None:
                    self._kill_group(probe)
                if inst.log_file:
                    inst.log_file.close()
        self.log("down")

    @staticmethod
    def _signal(inst: Instance, sig: int) -> None:
        _killpg(inst.popen.pid, sig)


def _killpg(pid: int, sig: int) -> None:
    """Signal a process group that may already be gone."""
    try:
        os.killpg(pid, sig)
    except ProcessLookupError:
        pass

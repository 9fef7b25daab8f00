"""Reading a process-compose file: the subset this runner implements, strictly.

Any key outside that subset is refused with a message naming it, rather than
silently ignored, so a file never means something else here than under
process-compose.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import yaml

PROJECT_KEYS = {"version", "name", "log_location", "environment", "processes", "disable_env_expansion"}
PROCESS_KEYS = {"command", "environment", "depends_on", "readiness_probe", "availability", "replicas", "shutdown",
                "log_location", "disabled", "working_dir", "description"}
PROBE_KEYS = {"exec", "initial_delay_seconds", "period_seconds", "timeout_seconds", "success_threshold",
              "failure_threshold"}
EXEC_KEYS = {"command", "working_dir"}
AVAILABILITY_KEYS = {"restart", "backoff_seconds", "max_restarts", "exit_on_end"}
SHUTDOWN_KEYS = {"signal", "timeout_seconds"}
RESTARTS = ("no", "on_failure", "always")
CONDITIONS = ("process_started", "process_healthy", "process_completed", "process_completed_successfully")


class ComposeError(ValueError):
    """The file is not one this runner can run; the message says where and why."""


@dataclass
class Probe:
    command: str
    working_dir: str | None = None
    initial_delay: float = 0.0
    period: float = 10.0
    timeout: float = 1.0
    success_threshold: int = 1
    failure_threshold: int = 3


@dataclass
class Process:
    name: str
    command: str
    environment: dict[str, str] = field(default_factory=dict)
    depends_on: dict[str, str] = field(default_factory=dict)
    readiness: Probe | None = None
    restart: str = "no"
    backoff: float = 1.0
    max_restarts: int = 0  # 0: unlimited, as in process-compose
    exit_on_end: bool = False
    replicas: int = 1
    signal: int = 15
    shutdown_timeout: float = 10.0
    log_location: str | None = None
    working_dir: str | None = None
    disabled: bool = False


@dataclass
class Project:
    path: Path
    processes: dict[str, Process]
    environment: dict[str, str]
    log_location: str | None = None

    def order(self, only: tuple[str, ...] = ()) -> list[str]:
        """Enabled processes, dependencies first; with ``only``, those (enabled or not) and their dependencies."""
        unknown = [n for n in only if n not in self.processes]
        if unknown:
            raise ComposeError(f"{self.path}: no process named {', '.join(map(repr, unknown))} "
                               f"(it has {', '.join(self.processes)})")
        done: list[str] = []
        visiting: set[str] = set()

        def visit(name: str, chain: tuple[str, ...]) -> None:
            if name in done:
                return
            if name in visiting:
                raise ComposeError(f"{self.path}: dependency cycle {' -> '.join(chain + (name,))}")
            visiting.add(name)
            for dep in self.processes[name].depends_on:
                visit(dep, chain + (name,))
            visiting.discard(name)
            done.append(name)
        for name in only or [n for n, proc in self.processes.items() if not proc.disabled]:
            visit(name, ())
        return done


def _mapping(where: str, value) -> dict:
    if not isinstance(value, dict):
        raise ComposeError(f"{where}: expected a mapping, got {type(value).__name__}")
    return value


def _check_keys(where: str, mapping, allowed: set[str]) -> dict:
    _mapping(where, mapping)
    unknown = set(mapping) - allowed
    if unknown:
        raise ComposeError(f"{where}: {', '.join(sorted(map(str, unknown)))} not supported by this runner "
                           f"(supported: {', '.join(sorted(allowed))})")
    return mapping


def _env(where: str, value) -> dict[str, str]:
    if value is None:
        return {}
    if isinstance(value, list):
        out = {}
        for item in value:
            if not isinstance(item, str) or "=" not in item:
                raise ComposeError(f"{where}: entries must be 'NAME=value', got {item!r}")
            k, v = item.split("=", 1)
            out[k] = v
        return out
    raise ComposeError(f"{where}: expected a list of 'NAME=value'")


def _number(where: str, value, kind=float, minimum=0):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value < minimum:
        raise ComposeError(f"{where}: expected a number >= {minimum}, got {value!r}")
    return kind(value)


def _probe(where: str, raw) -> Probe:
    raw = _check_keys(where, raw, PROBE_KEYS)
    if "exec" not in raw:
        raise ComposeError(f"{where}: only exec probes are supported")
    ex = _check_keys(f"{where}.exec", raw["exec"], EXEC_KEYS)
    if not isinstance(ex.get("command"), str):
        raise ComposeError(f"{where}.exec.command: expected a string")
    return Probe(command=ex["command"], working_dir=ex.get("working_dir"),
                 initial_delay=_number(f"{where}.initial_delay_seconds", raw.get("initial_delay_seconds", 0)),
                 period=_number(f"{where}.period_seconds", raw.get("period_seconds", 10)),
                 timeout=_number(f"{where}.timeout_seconds", raw.get("timeout_seconds", 1)),
                 success_threshold=_number(f"{where}.success_threshold", raw.get("success_threshold", 1), int, 1),
                 failure_threshold=_number(f"{where}.failure_threshold", raw.get("failure_threshold", 3), int, 1))


def _process(where: str, name: str, raw) -> Process:
    raw = _check_keys(where, raw, PROCESS_KEYS)
    if not isinstance(raw.get("command"), str) or not raw["command"].strip():
        raise ComposeError(f"{where}.command: expected a non-empty string")
    deps = {}
    for dep, cond in _mapping(f"{where}.depends_on", raw.get("depends_on") or {}).items():
        cond = _check_keys(f"{where}.depends_on.{dep}", cond, {"condition"}).get("condition", "process_started")
        if cond not in CONDITIONS:
            raise ComposeError(f"{where}.depends_on.{dep}.condition: {cond!r} is not one of {', '.join(CONDITIONS)}")
        deps[dep] = cond
    av = _check_keys(f"{where}.availability", raw.get("availability") or {}, AVAILABILITY_KEYS)
    restart = av.get("restart", "no")
    if restart not in RESTARTS:
        raise ComposeError(f"{where}.availability.restart: {restart!r} is not one of {', '.join(RESTARTS)}")
    sd = _check_keys(f"{where}.shutdown", raw.get("shutdown") or {}, SHUTDOWN_KEYS)
    return Process(
        name=name, command=raw["command"], environment=_env(f"{where}.environment", raw.get("environment")),
        depends_on=deps, readiness=_probe(f"{where}.readiness_probe", raw["readiness_probe"])
        if "readiness_probe" in raw else None,
        restart=restart, backoff=_number(f"{where}.availability.backoff_seconds", av.get("backoff_seconds", 1)),
        max_restarts=_number(f"{where}.availability.max_restarts", av.get("max_restarts", 0), int),
        exit_on_end=bool(av.get("exit_on_end", False)),
        replicas=_number(f"{where}.replicas", raw.get("replicas", 1), int, 1),
        signal=_number(f"{where}.shutdown.signal", sd.get("signal", 15), int, 1),
        shutdown_timeout=_number(f"{where}.shutdown.timeout_seconds", sd.get("timeout_seconds", 10)),
        log_location=raw.get("log_location"), working_dir=raw.get("working_dir"),
        disabled=bool(raw.get("disabled", False)))


def load(path: Path, environ: dict[str, str] | None = None) -> Project:
    """Parse and check a process-compose file; ``$VAR``/``${VAR}`` expand from ``environ``."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ComposeError(f"cannot read {path}: {exc}") from exc
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ComposeError(f"{path}: not valid YAML: {exc}") from exc
    raw = _check_keys(str(path), raw, PROJECT_KEYS)
    if not raw.get("disable_env_expansion"):
        env = dict(os.environ if environ is None else environ)
        raw = _expand(raw, env)
    procs = _mapping(f"{path}: processes", raw.get("processes"))
    if not procs:
        raise ComposeError(f"{path}: no processes")
    processes = {name: _process(f"{path}: processes.{name}", name, p) for name, p in procs.items()}
    for name, p in processes.items():
        for dep in p.depends_on:
            if dep not in processes:
                raise ComposeError(f"{path}: processes.{name}.depends_on: unknown process {dep!r}")
            if processes[dep].disabled and not p.disabled:
                raise ComposeError(f"{path}: processes.{name} depends on disabled process {dep!r}")
            if p.depends_on[dep] == "process_healthy" and processes[dep].readiness is None:
                raise ComposeError(f"{path}: processes.{name} waits for {dep!r} to be healthy, but {dep!r} has "
                                   "no readiness_probe")
    project = Project(path, processes, _env(f"{path}: environment", raw.get("environment")), raw.get("log_location"))
    project.order()
    return project


_VAR = re.compile(r"\$\$|\$\{(\w+)\}|\$(\w+)")


def _expand(value, env: dict[str, str]):
    """Expand $VAR and ${VAR} as process-compose does (unset: empty; $$: a literal $)."""
    if isinstance(value, str):
        return _VAR.sub(lambda m: "$" if m.group(0) == "$$" else env.get(m.group(1) or m.group(2), ""), value)
    if isinstance(value, dict):
        return {k: _expand(v, env) for k, v in value.items()}
    if isinstance(value, list):
        return [_expand(v, env) for v in value]
    return value

"""Command-line flags and environment variables generated from config dataclasses.

Each setting is declared once, as a dataclass field made by :func:`setting`
(default, help text, choices). :func:`add_config_arguments` turns a config
class into one flag per field, and :func:`config_of` builds the class back
from the parsed flags, so its ``__post_init__`` is the one check of every
value. Every process takes its configs this way: the world
(``actors.fourrooms.WorldConfig``), training (``learner.config.TrainConfig``),
each service's own settings, and the spectral network's.

Environment variables (:func:`env_defaults`): a flag shared by every process
of a run, and meaning the same in each (the world, the run id, the Zenoh
session, telemetry), reads ``EIGENHRL_<FLAG>``; every other flag is the
process' own and reads ``EIGENHRL_<SCOPE>_<FLAG>``, for example
``EIGENHRL_LEARNER_EVAL_EVERY`` (updates) beside
``EIGENHRL_SPECTRAL_EVAL_EVERY`` (iterations). The unscoped name of a
process' own flag still works, with a deprecation warning that names the
scoped one. Flags win over both.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from collections.abc import Iterable, Mapping

from protocol.session import truthy

PREFIX = "EIGENHRL_"

# the flags that mean the same in every process of a run: read unscoped
SHARED = frozenset({"size", "mode", "obs", "layout", "max_steps", "run_id", "run_dir", "rerun", "zenoh_mode",
                    "connect", "listen", "multicast_scouting", "allow_remote"})

_TYPES = {"int": int, "float": float, "str": str, "bool": bool, "Path": str}


def setting(default, help: str, *, choices: Iterable | None = None):
    """A config field with its flag's help text (and choices)."""
    meta = {"help": help}
    if choices is not None:
        meta["choices"] = tuple(choices)
    return dataclasses.field(default=default, metadata=meta)


def require(config, checks: Mapping[str, bool], what: str = "") -> None:
    """ValueError naming every setting of ``config`` whose check is False, with its value."""
    bad = [name for name, ok in checks.items() if not ok]
    if bad:
        raise ValueError(f"invalid {what + ' ' if what else ''}setting(s): "
                         + ", ".join(f"{b}={getattr(config, b)!r}" for b in bad))


def _nullable(kind):
    def parse(raw: str):
        return None if str(raw).strip().lower() == "none" else kind(raw)
    parse.__name__ = kind.__name__  # argparse names the type in its errors
    return parse


def _kind(field: dataclasses.Field) -> tuple[type, bool, bool]:
    """(element type, nullable, is a tuple) from a field's annotation (a string under postponed evaluation)."""
    text = str(field.type).replace(" ", "")
    parts = text.split("|")
    nullable = "None" in parts
    base = next(p for p in parts if p != "None")
    if base.startswith("tuple["):
        return _TYPES[base[len("tuple["):].split(",")[0].rstrip("]")], nullable, True
    return _TYPES[base], nullable, False


def add_config_arguments(parser: argparse.ArgumentParser, cls, title: str, *, skip: Iterable[str] = (),
                         defaults: Mapping | None = None, prefix: str = "") -> argparse._ArgumentGroup:
    """One flag per field of the dataclass ``cls`` (``--<prefix>field-name``), in a group named ``title``.

    ``skip``: fields another group declares; ``defaults``: this parser's own defaults for some fields
    (e.g. the learner service's ``threads=0``); ``prefix``: for a class whose field names need context
    on the command line (``learner.stopping.Target``'s ``success`` is ``--target-success``)."""
    group = parser.add_argument_group(title)
    defaults = dict(defaults or {})
    for f in dataclasses.fields(cls):
        if f.name in skip or not f.init:
            continue
        default = defaults.get(f.name, f.default if f.default is not dataclasses.MISSING else f.default_factory())
        kind, nullable, many = _kind(f)
        dest = prefix + f.name
        flag, help_ = "--" + dest.replace("_", "-"), f.metadata.get("help", "")
        if kind is bool:
            group.add_argument(flag, dest=dest, action=argparse.BooleanOptionalAction, default=default, help=help_)
            continue
        parse = _nullable(kind) if nullable else kind
        kw = {"type": parse, "default": list(default) if many and default is not None else default, "help": help_}
        if many:
            kw["nargs"] = "+"
        if "choices" in f.metadata:
            kw["choices"] = f.metadata["choices"] + ((None,) if nullable else ())
        group.add_argument(flag, dest=dest, **kw)
    return group


def config_of(cls, args: argparse.Namespace, prefix: str = "", **overrides):
    """``cls`` from the parsed flags of its fields (lists back to tuples); ValueError names a bad value."""
    parsed = vars(args)
    values = {f.name: parsed[prefix + f.name] for f in dataclasses.fields(cls) if f.init and prefix + f.name in parsed}
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
    return cls(**{**values, **overrides})


def env_name(scope: str | None, dest: str) -> str:
    """The environment variable of flag ``dest`` in process ``scope`` (module doc)."""
    if scope is None or dest in SHARED:
        return PREFIX + dest.upper()
    return f"{PREFIX}{scope.upper()}_{dest.upper()}"


def env_defaults(parser: argparse.ArgumentParser, scope: str | None = None, env: Mapping[str, str] | None = None,
                 warn=None) -> None:
    """Let every ``--some-flag`` default to its environment variable (:func:`env_name`).

    Values are parsed by the flag's own type, so a bad value fails the same way a bad flag does.
    The unscoped name of a scoped flag is still read, after the scoped one, with a warning."""
    env = os.environ if env is None else env
    warn = warn or (lambda text: print(f"warning: {text}", file=sys.stderr))
    for action in parser._actions:  # argparse has no public iterator over actions
        if not action.option_strings or action.dest == "help":
            continue
        name = env_name(scope, action.dest)
        if name not in env:
            old = PREFIX + action.dest.upper()
            if old == name or old not in env:
                continue
            warn(f"{old} is deprecated for {parser.prog}, whose flag {action.option_strings[0]} it sets; "
                 f"use {name} (the unscoped name reaches every process of the run)")
            name = old
        action.default = _parse_env(parser, action, name, env[name])


def _parse_env(parser: argparse.ArgumentParser, action: argparse.Action, name: str, raw: str):
    if action.nargs == 0:  # store_true, store_false, --flag/--no-flag
        return truthy(raw)
    try:
        if action.nargs in ("+", "*"):
            value = [action.type(v) if action.type else v for v in raw.split()]
        else:
            value = action.type(raw) if action.type else raw
    except (TypeError, ValueError) as exc:
        parser.error(f"environment {name}={raw!r}: {exc}")
    if action.choices is not None and value not in action.choices:
        parser.error(f"environment {name}={raw!r}: must be one of {', '.join(map(str, action.choices))}")
    return value

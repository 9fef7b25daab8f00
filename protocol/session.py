"""Zenoh session settings from flags and environment.

One :class:`ZenohSettings` per process. Defaults are the embedded, single-host
run: clients connect to a router at ``tcp/127.0.0.1:7447``, the router listens
there, multicast scouting is off and every endpoint must be on loopback unless
``--allow-remote`` (``EIGENHRL_ALLOW_REMOTE=1``) says otherwise, so nothing is
exposed to the network by accident. Flags override environment variables:

    EIGENHRL_RUN_ID             run id (key prefix)
    EIGENHRL_ZENOH_MODE         router | peer | client
    EIGENHRL_ZENOH_CONNECT      comma-separated endpoints to connect to
    EIGENHRL_ZENOH_LISTEN       comma-separated endpoints to listen on (ignored by clients)
    EIGENHRL_ZENOH_SCOUTING     1 to enable multicast scouting
    EIGENHRL_ALLOW_REMOTE       1 to allow non-loopback endpoints
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import os
from dataclasses import dataclass, field
from collections.abc import Mapping


DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
MODES = ("router", "peer", "client")
_LOCAL_NAMES = {"localhost", "localhost.localdomain", "ip6-localhost"}


class ConfigError(ValueError):
    """A session setting is invalid; the message names it."""


def _split(value: str | None) -> tuple[str, ...]:
    return tuple(v.strip() for v in (value or "").split(",") if v.strip())


def truthy(value) -> bool:
    """A yes/no setting written as text (a flag's argument, an environment variable): 1, true, yes or on."""
    return str(value or "").strip().lower() in ("1", "true", "yes", "on")


def endpoint_host(endpoint: str) -> str:
    """The host part of a Zenoh locator such as ``tcp/127.0.0.1:7447`` or ``tcp/[::1]:7447``."""
    proto, sep, rest = endpoint.partition("/")
    if not sep or proto not in ("tcp", "udp", "tls", "quic", "ws") or not rest:
        raise ConfigError(f"endpoint {endpoint!r}: expected <tcp|udp|tls|quic|ws>/<host>:<port>")
    rest = rest.split("#", 1)[0]
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit() or not 0 <= int(port) < 65536:
        raise ConfigError(f"endpoint {endpoint!r}: missing or invalid port")
    return host[1:-1] if host.startswith("[") and host.endswith("]") else host


def is_loopback(endpoint: str) -> bool:
    host = endpoint_host(endpoint)
    if host in _LOCAL_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class ZenohSettings:
    mode: str = "client"
    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    listen: tuple[str, ...] = ()
    multicast_scouting: bool = False
    allow_remote: bool = False
    extra: Mapping[str, object] = field(default_factory=dict)  # raw zenoh config paths → JSON values

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"zenoh mode must be one of {', '.join(MODES)}; got {self.mode!r}")
        if self.mode == "client" and not self.connect:
            raise ConfigError("zenoh client mode needs at least one --connect endpoint (a router)")
        for kind, eps in (("connect", self.connect), ("listen", self.listen)):
            for ep in eps:
                if not self.allow_remote and not is_loopback(ep):
                    raise ConfigError(
                        f"{kind} endpoint {ep!r} is not on loopback; pass --allow-remote "
                        "(EIGENHRL_ALLOW_REMOTE=1) to use other hosts")

    def to_config(self):
        """A ``zenoh.Config`` for these settings (imports zenoh)."""
        import zenoh

        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        for path, value in self.extra.items():
            conf.insert_json5(path, json.dumps(value))
        return conf

    def open(self):
        """Open a zenoh session with these settings."""
        import zenoh

        return zenoh.open(self.to_config())


def add_session_arguments(parser: argparse.ArgumentParser, *, default_mode: str = "client") -> None:
    g = parser.add_argument_group("zenoh session")
    g.add_argument("--run-id", default=None, help="run id, the key prefix shared by one run's processes "
                   "(env EIGENHRL_RUN_ID; default 'default')")
    g.add_argument("--zenoh-mode", choices=MODES, default=None, help=f"env EIGENHRL_ZENOH_MODE; default {default_mode}")
    g.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="endpoint to connect to, repeatable "
                        f"(env EIGENHRL_ZENOH_CONNECT; clients default {DEFAULT_ENDPOINT})")
    g.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="endpoint to listen on, repeatable "
                        f"(env EIGENHRL_ZENOH_LISTEN; the router defaults to {DEFAULT_ENDPOINT})")
    g.add_argument("--multicast-scouting", action="store_true", default=None,
                   help="enable multicast scouting (env EIGENHRL_ZENOH_SCOUTING; off by default)")
    g.add_argument("--allow-remote", action="store_true", default=None,
                   help="allow endpoints that are not on loopback (env EIGENHRL_ALLOW_REMOTE)")


def settings_from(args: argparse.Namespace | None = None, env: Mapping[str, str] | None = None,
                  *, default_mode: str = "client") -> ZenohSettings:
    """Settings from parsed flags, falling back to the environment, then defaults."""
    env = os.environ if env is None else env
    get = (lambda name: getattr(args, name, None)) if args is not None else (lambda name: None)
    mode = get("zenoh_mode") or env.get("EIGENHRL_ZENOH_MODE") or default_mode
    connect = tuple(get("connect") or ()) or _split(env.get("EIGENHRL_ZENOH_CONNECT"))
    listen = tuple(get("listen") or ())
    if listen and mode == "client":
        raise ConfigError("--listen: a client session does not listen; use --zenoh-mode peer or router")
    if not listen and mode != "client":  # the variable serves the router while clients share the environment
        listen = _split(env.get("EIGENHRL_ZENOH_LISTEN"))
    if not connect and mode == "client":
        connect = (DEFAULT_ENDPOINT,)
    if not listen and mode == "router":
        listen = (DEFAULT_ENDPOINT,)
    scouting = get("multicast_scouting")
    remote = get("allow_remote")
    return ZenohSettings(
        mode=mode, connect=connect, listen=listen,
        multicast_scouting=truthy(env.get("EIGENHRL_ZENOH_SCOUTING")) if scouting is None else scouting,
        allow_remote=truthy(env.get("EIGENHRL_ALLOW_REMOTE")) if remote is None else remote,
    )


def run_id_from(args: argparse.Namespace | None = None, env: Mapping[str, str] | None = None) -> str:
    env = os.environ if env is None else env
    return getattr(args, "run_id", None) or env.get("EIGENHRL_RUN_ID") or "default"

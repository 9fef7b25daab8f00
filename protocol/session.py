"""Zenoh session settings from flags and environment.

One :class:`ZenohSettings` per process. Defaults are the embedded, single-host
run: clients connect to a router at ``tcp/127.0.0.1:7447``, the router listens
there, multicast scouting is off and every endpoint must be on loopback unless
``--allow-remote`` (``EIGENHRL_ALLOW_REMOTE=1``) says otherwise, so nothing is
exposed to the network by accident. A non-loopback endpoint must moreover be
``tls/`` or ``quic/`` (``--tls-root-ca``, ``--tls-cert``, ``--tls-key``)
unless ``--allow-plaintext-remote`` accepts that weights, chunks and
credentials cross the network in clear.

``--credentials FILE`` authenticates the session with the user and password
in FILE (protocol/access.py); a router given its own credentials also reads
the dictionary ``users.txt`` beside them and enforces the run's access
rules (``protocol.access.access_control``). Flags override environment
variables:

    EIGENHRL_RUN_ID                  run id (key prefix)
    EIGENHRL_ZENOH_MODE              router | peer | client
    EIGENHRL_ZENOH_CONNECT           comma-separated endpoints to connect to
    EIGENHRL_ZENOH_LISTEN            comma-separated endpoints to listen on (ignored by clients)
    EIGENHRL_ZENOH_SCOUTING          1 to enable multicast scouting
    EIGENHRL_ALLOW_REMOTE            1 to allow non-loopback endpoints
    EIGENHRL_ALLOW_PLAINTEXT_REMOTE  1 to allow them without TLS
    EIGENHRL_ZENOH_CREDENTIALS       this process' credentials file
    EIGENHRL_ZENOH_TLS_ROOT_CA       CA certificate that signs the router's (clients)
    EIGENHRL_ZENOH_TLS_CERT          this process' certificate (the router's; a client's for mutual TLS)
    EIGENHRL_ZENOH_TLS_KEY           its private key
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path


DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
MODES = ("router", "peer", "client")
ENCRYPTED = ("tls", "quic")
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
    allow_plaintext_remote: bool = False
    credentials: str | None = None  # a credentials file (protocol/access.py)
    run_id: str = "default"  # a router with credentials enforces this run's access rules
    tls: Mapping[str, str] = field(default_factory=dict)  # root_ca, cert, key: certificate files
    extra: Mapping[str, object] = field(default_factory=dict)  # raw zenoh config paths → JSON values

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"zenoh mode must be one of {', '.join(MODES)}; got {self.mode!r}")
        if self.mode == "client" and not self.connect:
            raise ConfigError("zenoh client mode needs at least one --connect endpoint (a router)")
        for kind, eps in (("connect", self.connect), ("listen", self.listen)):
            for ep in eps:
                if is_loopback(ep):
                    continue
                if not self.allow_remote:
                    raise ConfigError(
                        f"{kind} endpoint {ep!r} is not on loopback; pass --allow-remote "
                        "(EIGENHRL_ALLOW_REMOTE=1) to use other hosts")
                if ep.split("/", 1)[0] not in ENCRYPTED and not self.allow_plaintext_remote:
                    raise ConfigError(
                        f"{kind} endpoint {ep!r} leaves this host unencrypted: weights, chunks and credentials "
                        "would cross the network in clear; use tls/<host>:<port> with --tls-root-ca, --tls-cert "
                        "and --tls-key, or pass --allow-plaintext-remote (EIGENHRL_ALLOW_PLAINTEXT_REMOTE=1) "
                        "to accept that")
        unknown = set(self.tls) - {"root_ca", "cert", "key"}
        if unknown or ("cert" in self.tls) != ("key" in self.tls):
            raise ConfigError("TLS: give --tls-cert and --tls-key together (and --tls-root-ca for the CA); "
                              f"got {sorted(self.tls)}")

    def to_config(self):
        """A ``zenoh.Config`` for these settings (imports zenoh)."""
        import zenoh

        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        for path, value in self._security().items():
            conf.insert_json5(path, json.dumps(value))
        for path, value in self.extra.items():
            conf.insert_json5(path, json.dumps(value))
        return conf

    def _security(self) -> dict:
        """Config paths for authentication, access control and TLS (module doc)."""
        from .access import access_control, load_credentials

        out: dict = {}
        if self.credentials:
            auth = load_credentials(Path(self.credentials))
            if self.mode == "router":
                users = Path(self.credentials).parent / "users.txt"
                if not users.is_file() or users.stat().st_mode & 0o077:
                    raise ConfigError(f"router credentials: {users} must exist beside them, with mode 0600")
                auth["dictionary_file"] = str(users)
                out["access_control"] = access_control(self.run_id)
            out["transport/auth/usrpwd"] = auth
        side = "listen" if self.mode == "router" else "connect"
        if "root_ca" in self.tls:
            out["transport/link/tls/root_ca_certificate"] = str(self.tls["root_ca"])
        if "cert" in self.tls:
            out[f"transport/link/tls/{side}_certificate"] = str(self.tls["cert"])
            out[f"transport/link/tls/{side}_private_key"] = str(self.tls["key"])
            if self.mode != "router":
                out["transport/link/tls/enable_mtls"] = True
        return out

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
                   help="allow endpoints that are not on loopback, over TLS (env EIGENHRL_ALLOW_REMOTE)")
    g.add_argument("--allow-plaintext-remote", action="store_true", default=None,
                   help="also allow them unencrypted (tcp, udp, ws): weights, chunks and credentials cross the "
                        "network in clear (env EIGENHRL_ALLOW_PLAINTEXT_REMOTE)")
    g.add_argument("--credentials", default=None, metavar="FILE",
                   help="authenticate with the user and password in FILE, mode 0600; a router also enforces the "
                        "run's access rules (protocol/access.py; env EIGENHRL_ZENOH_CREDENTIALS)")
    for name, what in (("root-ca", "CA certificate that signs the router's"), ("cert", "this process' certificate"),
                       ("key", "this process' private key")):
        g.add_argument(f"--tls-{name}", default=None, metavar="FILE",
                       help=f"TLS: {what} (env EIGENHRL_ZENOH_TLS_{name.upper().replace('-', '_')})")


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
    def flag(name: str, variable: str) -> bool:
        value = get(name)
        return truthy(env.get(variable)) if value is None else value

    tls = {k: get(f"tls_{k}") or env.get(f"EIGENHRL_ZENOH_TLS_{k.upper()}") for k in ("root_ca", "cert", "key")}
    return ZenohSettings(
        mode=mode, connect=connect, listen=listen,
        multicast_scouting=flag("multicast_scouting", "EIGENHRL_ZENOH_SCOUTING"),
        allow_remote=flag("allow_remote", "EIGENHRL_ALLOW_REMOTE"),
        allow_plaintext_remote=flag("allow_plaintext_remote", "EIGENHRL_ALLOW_PLAINTEXT_REMOTE"),
        credentials=get("credentials") or env.get("EIGENHRL_ZENOH_CREDENTIALS") or None,
        run_id=run_id_from(args, env), tls={k: v for k, v in tls.items() if v},
    )


def run_id_from(args: argparse.Namespace | None = None, env: Mapping[str, str] | None = None) -> str:
    env = os.environ if env is None else env
    return getattr(args, "run_id", None) or env.get("EIGENHRL_RUN_ID") or "default"

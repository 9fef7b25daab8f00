"""Who may do what on a run's keys: the roles' access rules and their credentials files.

The secured deploy profile (``deploy/process-compose.secured.yaml``) turns on
Zenoh's own mechanisms: user/password authentication of every session
against the router (``transport/auth/usrpwd``) and the router's access
control (``access_control``, default deny, built for the run by
:func:`access_control`). Each process is given its role's credentials file
(``--credentials``, env ``EIGENHRL_ZENOH_CREDENTIALS``): ``{"user",
"password"}``, mode 0600 (``python -m plumbing.credentials init`` writes
them, with the router's dictionary ``users.txt`` beside them). A session
without valid credentials cannot connect at all.

What each role may do (``eigenhrl/<run>/`` left out; anything else is denied):

============  ==========================================  ====================================
role          puts (publishes)                            also
============  ==========================================  ====================================
actor         ``traj/*``, ``edges/*``                     gets weights/policy, asks its ``now``
learner       ``weights/policy``                          gets traj/*, weights/spectral
spectral      ``weights/spectral``                        gets edges/*
probe         nothing                                     asks ``health/*``
============  ==========================================  ====================================

Every role but the probe declares its own liveliness token
(``alive/<role>/*``), answers its ``health/<name>`` and may put its own
``metrics/*`` and ``heartbeat/*``; the learner and the actors follow each
other's tokens. (A session's own puts still reach its own subscribers: that
never leaves the process.)

Across hosts (deploy/learner-host.yaml, deploy/actor-host.yaml) each host
has a router, and every router enforces the table above on the sessions of
its own host. The link between two routers is a relay: it carries anything
on the run's keys, both ways, because what reaches it was already checked
by the router that admitted its sender. The run's hub (the learner host's
router) admits a relay that authenticates with the router's credentials;
the router that joins the hub recognises it by the hub's Zenoh id,
:func:`hub_zid` (Zenoh's user/password authentication goes one way, from
the session that connects to the one that listens).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from .keys import Keys

ROLES = ("router", "learner", "actor", "spectral", "probe")


def _rule(rule_id: str, keys: list[str], messages: list[str], flows: list[str]) -> dict:
    return {"id": rule_id, "permission": "allow", "messages": messages, "flows": flows, "key_exprs": keys}


def _asks(role: str, keys: list[str]) -> list[dict]:
    return [_rule(f"{role}-asks", keys, ["query"], ["ingress"]),
            _rule(f"{role}-is-answered", keys, ["reply", "declare_queryable"], ["egress"])]


RELAYED = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable", "liveliness_token",
           "declare_liveliness_subscriber", "liveliness_query"]


def hub_zid(run_id: str) -> str:
    """The Zenoh id of a run's hub router: fixed by the run id, so that a joining router knows it (module doc).

    Zenoh refuses an id with a leading 0, so the top bit of the 128 is set."""
    digest = int(hashlib.sha256(f"eigenhrl-hub/{run_id}".encode()).hexdigest()[:32], 16)
    return f"{digest | 1 << 127:032x}"


def access_control(run_id: str) -> dict:
    """The router's ``access_control`` config for one run: default deny, then what the module doc's table says,
    and the relay between routers."""
    k = Keys(run_id)
    root = k.root
    allowed = {  # role -> (keys it puts, keys it subscribes to, its queryables, keys it asks, tokens it follows)
        "actor": ([f"{root}/traj/*", f"{root}/edges/*"], [k.weights()], [f"{root}/health/*"], [k.weights_now()],
                  [k.alive_all("learner")]),
        "learner": ([k.weights()], [k.all("traj"), k.weights("spectral")], [k.weights_now(), k.health("learner")],
                    [k.weights_now("spectral")], [k.alive_all("actor")]),
        "spectral": ([k.weights("spectral")], [k.all("edges")], [k.weights_now("spectral"), k.health("spectral")],
                     [], []),
    }
    rules, policies = [], []
    for role, (puts, subs, answers, asks, follows) in allowed.items():
        own = [f"{root}/metrics/*", f"{root}/heartbeat/*"]
        # ingress: what the role's session sends the router; egress: what the router sends it
        mine = [
            _rule(f"{role}-puts", puts + own, ["put"], ["ingress"]),
            # a declared publisher sends only once it has seen a subscriber's declaration
            _rule(f"{role}-sees-subscribers", puts + own, ["declare_subscriber"], ["egress"]),
            _rule(f"{role}-subscribes", subs, ["declare_subscriber"], ["ingress"]),
            _rule(f"{role}-receives", subs, ["put"], ["egress"]),
            _rule(f"{role}-answers", answers, ["declare_queryable", "reply"], ["ingress"]),
            _rule(f"{role}-is-asked", answers, ["query"], ["egress"]),
            _rule(f"{role}-token", [f"{root}/alive/{role}/*"], ["liveliness_token"], ["ingress"]),
        ]
        if asks:
            mine += _asks(role, asks)
        if follows:
            mine += [_rule(f"{role}-follows", follows, ["declare_liveliness_subscriber", "liveliness_query"],
                           ["ingress"]),
                     _rule(f"{role}-sees", follows, ["liveliness_token"], ["egress"])]
        rules += mine
        policies.append({"rules": [r["id"] for r in mine], "subjects": [role]})
    probe = _asks("probe", [k.all("health")])
    rules += probe
    policies.append({"rules": [r["id"] for r in probe], "subjects": ["probe"]})
    subjects = [{"id": role, "usernames": [role]} for role in ROLES if role != "router"]
    rules.append(_rule("relay", [f"{root}/**"], RELAYED, ["ingress", "egress"]))
    # another host's router, authenticated with the router's credentials; the hub, by its id
    subjects += [{"id": "router", "usernames": ["router"]}, {"id": "hub", "zids": [hub_zid(run_id)]}]
    policies.append({"rules": ["relay"], "subjects": ["router", "hub"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def load_credentials(path: Path) -> dict:
    """``{"user", "password"}`` from a credentials file; ValueError naming the file and what is wrong."""
    path = Path(path)
    try:
        creds = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"credentials {path}: {exc}") from exc
    if not (isinstance(creds, dict) and isinstance(creds.get("user"), str) and isinstance(creds.get("password"), str)):
        raise ValueError(f"credentials {path}: expected {{\"user\": ..., \"password\": ...}}")
    if path.stat().st_mode & 0o077:
        raise ValueError(f"credentials {path}: readable by others (mode {path.stat().st_mode & 0o777:o}); "
                         "it must be 0600")
    return {"user": creds["user"], "password": creds["password"]}

"""``python -m plumbing.credentials init``: fresh credentials for every role of a secured run.

Writes ``runs/<run-id>/secrets/`` (mode 0700): ``<role>.json`` for each of
protocol.access.ROLES, with its user and a fresh random password, and
``users.txt``, the router's dictionary of them; every file is created with
mode 0600. ``rules`` prints the router's access-control rules for the run
(protocol/access.py says what they allow).
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import sys
from pathlib import Path

from protocol.access import ROLES, access_control

def secrets_dir(run_id: str, runs: Path = Path("runs")) -> Path:
    return Path(runs) / run_id / "secrets"


def _write_private(path: Path, text: str) -> None:
    """``text`` into a new file readable by its owner alone (0600 from the start, not chmod-ed after)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(path, 0o600)  # an existing file keeps its mode through O_CREAT


def init(folder: Path) -> dict[str, Path]:
    """Fresh credentials for every role in ``folder`` (created 0700); returns each role's file."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    users, files = [], {}
    for role in ROLES:
        password = secrets.token_urlsafe(24)
        files[role] = folder / f"{role}.json"
        _write_private(files[role], json.dumps({"user": role, "password": password}) + "\n")
        users.append(f"{role}:{password}")
    _write_private(folder / "users.txt", "\n".join(users) + "\n")
    return files


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m plumbing.credentials",
                                description="Credentials and access rules of a secured run (module doc).")
    p.add_argument("command", choices=["init", "rules"],
                   help="init: write fresh credentials into runs/<run-id>/secrets/; rules: print the router's rules")
    p.add_argument("--run-id", default=os.environ.get("EIGENHRL_RUN_ID", "default"),
                   help="env EIGENHRL_RUN_ID; default 'default'")
    p.add_argument("--runs", type=Path, default=Path("runs"), help="the runs folder")
    args = p.parse_args(argv)
    if args.command == "rules":
        print(json.dumps(access_control(args.run_id), indent=2))
        return 0
    files = init(secrets_dir(args.run_id, args.runs))
    print(json.dumps({"event": "credentials", "folder": str(secrets_dir(args.run_id, args.runs)),
                      "roles": sorted(files)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

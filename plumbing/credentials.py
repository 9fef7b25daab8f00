"""``python -m plumbing.credentials init``: fresh credentials for every role of a secured run.

Writes ``runs/<run-id>/secrets/`` (mode 0700): ``<role>.json`` for each of
protocol.access.ROLES, with its user and a fresh random password, and
``users.txt``, the router's dictionary of them; every file is created with
mode 0600. ``rules`` prints the router's access-control rules for the run
(protocol/access.py says what they allow).

For a run across hosts (deploy/learner-host.yaml), ``init --keep --tls-for
ENDPOINT`` keeps credentials already there (the actor hosts hold copies of
them) and adds what TLS needs: a CA (``ca.pem``, ``ca.key``) and the hub
router's certificate for ENDPOINT's host (``router.pem``, ``router.key``),
made with the ``openssl`` command; a certificate made for another host is
made again. The actor hosts need a copy of the folder (the CA's key may stay
behind); on them ``check`` says whether it is complete and private.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import os
import secrets
import subprocess
import sys
from pathlib import Path

from protocol.access import ROLES, access_control, load_credentials
from protocol.session import endpoint_host

# what a host that joins the hub needs of the learner host's folder
JOINING = ("actor.json", "router.json", "probe.json", "users.txt", "ca.pem")

def secrets_dir(run_id: str, runs: Path = Path("runs")) -> Path:
    return Path(runs) / run_id / "secrets"


def _write_private(path: Path, text: str) -> None:
    """``text`` into a new file readable by its owner alone (0600 from the start, not chmod-ed after)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(path, 0o600)  # an existing file keeps its mode through O_CREAT


def init(folder: Path, keep: bool = False) -> dict[str, Path]:
    """Fresh credentials for every role in ``folder`` (created 0700); returns each role's file. With ``keep``,
    a complete set already there stays as it is."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    existing = {role: folder / f"{role}.json" for role in ROLES}
    if keep and (folder / "users.txt").is_file() and all(p.is_file() for p in existing.values()):
        return existing
    users, files = [], {}
    for role in ROLES:
        password = secrets.token_urlsafe(24)
        files[role] = folder / f"{role}.json"
        _write_private(files[role], json.dumps({"user": role, "password": password}) + "\n")
        users.append(f"{role}:{password}")
    _write_private(folder / "users.txt", "\n".join(users) + "\n")
    return files


def _openssl(folder: Path, *args: str) -> None:
    try:
        subprocess.run(["openssl", *args], cwd=folder, check=True, capture_output=True, text=True, timeout=120)
    except FileNotFoundError:
        raise SystemExit("error: --tls-for needs the openssl command, which is not on the PATH") from None
    except subprocess.CalledProcessError as exc:
        raise SystemExit(f"error: openssl {args[0]} failed: {exc.stderr.strip()[-500:]}") from None


def tls_for(folder: Path, endpoint: str) -> dict[str, Path]:
    """A CA (kept if there) and the hub router's certificate for ``endpoint``'s host, signed by it (module doc)."""
    host = endpoint_host(endpoint)
    try:
        san = f"IP:{ipaddress.ip_address(host)}"
    except ValueError:
        san = f"DNS:{host}"
    folder = Path(folder)
    files = {name: folder / name for name in ("ca.pem", "ca.key", "router.pem", "router.key")}
    if not (files["ca.pem"].is_file() and files["ca.key"].is_file()):
        _openssl(folder, "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem",
                 "-days", "365", "-subj", "/CN=eigenhrl run CA")
        files["router.pem"].unlink(missing_ok=True)  # signed by a CA that is gone
    made_for = folder / "router.host"
    if not files["router.pem"].is_file() or not made_for.is_file() or made_for.read_text().strip() != san:
        _openssl(folder, "req", "-newkey", "rsa:2048", "-nodes", "-keyout", "router.key", "-out", "router.csr",
                 "-subj", f"/CN={host}")
        (folder / "san.ext").write_text(f"subjectAltName={san}\n")
        _openssl(folder, "x509", "-req", "-in", "router.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
                 "-CAcreateserial", "-out", "router.pem", "-days", "365", "-extfile", "san.ext")
        for leftover in ("router.csr", "san.ext", "ca.srl"):
            (folder / leftover).unlink(missing_ok=True)
        _write_private(made_for, san + "\n")
    for path in files.values():
        os.chmod(path, 0o600)
    return files


def check(folder: Path) -> list[str]:
    """What a joining host's copy of the folder lacks or leaves readable by others (empty: complete)."""
    problems = []
    for name in JOINING:
        path = Path(folder) / name
        if not path.is_file():
            problems.append(f"{path} is missing")
        elif path.stat().st_mode & 0o077:
            problems.append(f"{path} is readable by others (mode {path.stat().st_mode & 0o777:o}; it must be 0600)")
        elif name.endswith(".json"):
            try:
                load_credentials(path)
            except ValueError as exc:
                problems.append(str(exc))
    return problems


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m plumbing.credentials",
                                description="Credentials and access rules of a secured run (module doc).")
    p.add_argument("command", choices=["init", "rules", "check"],
                   help="init: write fresh credentials into runs/<run-id>/secrets/; rules: print the router's rules; "
                        "check: is a copy of the folder complete and private (an actor host's)")
    p.add_argument("--keep", action="store_true", help="init: keep a complete set of credentials already there")
    p.add_argument("--tls-for", default=None, metavar="ENDPOINT",
                   help="init: also a CA and the hub router's certificate for ENDPOINT's host (tls/<address>:<port>)")
    p.add_argument("--run-id", default=os.environ.get("EIGENHRL_RUN_ID", "default"),
                   help="env EIGENHRL_RUN_ID; default 'default'")
    p.add_argument("--runs", type=Path, default=Path("runs"), help="the runs folder")
    args = p.parse_args(argv)
    if args.command == "rules":
        print(json.dumps(access_control(args.run_id), indent=2))
        return 0
    folder = secrets_dir(args.run_id, args.runs)
    if args.command == "check":
        problems = check(folder)
        for problem in problems:
            print(f"error: {problem}", file=sys.stderr)
        if problems:
            print(f"error: copy {folder}/ from the learner host (it writes it) to this host, as it is "
                  "(scp -rp keeps the modes)", file=sys.stderr)
            return 2
        print(json.dumps({"event": "credentials_checked", "folder": str(folder)}))
        return 0
    if args.tls_for is not None and not args.tls_for.strip():
        print("error: --tls-for: empty endpoint; set EIGENHRL_HUB_ENDPOINT to this host's tls/<address>:<port>",
              file=sys.stderr)
        return 2
    files = init(folder, keep=args.keep)
    try:
        tls = tls_for(folder, args.tls_for) if args.tls_for else {}
    except ValueError as exc:
        print(f"error: --tls-for: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({"event": "credentials", "folder": str(folder), "roles": sorted(files),
                      "tls": sorted(p.name for p in tls.values())}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Does the web viewer render a run? Load it in a headless browser, screenshot it, collect console errors.

Needs the ``playwright`` Python package and a Chromium. ``playwright install
chromium`` downloads one from Playwright's CDN, which this project's
machines cannot reach; a distribution's package works (Debian:
``apt-get install chromium-headless-shell``), found through
``EIGENHRL_CHROMIUM`` or on the PATH.

    python -m deploy.webcheck URL OUT.png [--wait 25] [--tabs]

``--tabs`` also clicks through the blueprint's tabs (plumbing/blueprint.py),
one screenshot each (OUT-<tab>.png). Console errors of resources the
browser could not reach (fonts, the viewer's update check) are reported apart:
offline, they are expected.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from pathlib import Path

OFFLINE = ("ERR_NAME_NOT_RESOLVED", "ERR_INTERNET_DISCONNECTED", "Failed to fetch", "ERR_CONNECTION_REFUSED")
VIEWPORT = {"width": 1400, "height": 900}
SCREENSHOT_TIMEOUT_MS = 120_000  # software rendering of a full run can take long to settle a frame
# where the tab strip's labels sit in the viewer at VIEWPORT's size (the viewer draws on a canvas: no DOM to click)
TAB_Y, TAB_X = 50, {"learning": 245, "options": 325, "spectral": 405, "service health": 507, "images": 602,
                    "logs": 673, "other": 735}


def chromium() -> str | None:
    """The Chromium to drive: $EIGENHRL_CHROMIUM, else one on the PATH."""
    found = os.environ.get("EIGENHRL_CHROMIUM")
    if found:
        return found
    return next((p for name in ("chromium-headless-shell", "chromium", "chromium-browser", "google-chrome")
                 if (p := shutil.which(name))), None)


def available() -> str | None:
    """None if a check can run here, else why not."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the playwright package is not installed"
    return None if chromium() else "no Chromium found (EIGENHRL_CHROMIUM or chromium-headless-shell on the PATH)"


def check(url: str, out: Path, wait_s: float = 25.0, tabs: bool = False) -> dict:
    """Load ``url``, wait ``wait_s`` for the viewer to load and draw, screenshot it to ``out``.

    Returns {"screenshots": [paths], "errors": [console errors], "offline": [errors of unreachable resources]}.
    """
    from playwright.sync_api import sync_playwright

    errors: list[str] = []
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    shots = []
    with sync_playwright() as p:
        # software GL: these machines have no GPU for the browser
        browser = p.chromium.launch(executable_path=chromium(), args=[
            "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox"])
        try:
            page = browser.new_page(viewport=VIEWPORT)
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(url)
            time.sleep(wait_s)
            page.screenshot(path=str(out), timeout=SCREENSHOT_TIMEOUT_MS)
            shots.append(out)
            for name, x in (TAB_X.items() if tabs else ()):
                page.mouse.click(x, TAB_Y)
                time.sleep(3)
                path = out.with_name(f"{out.stem}-{name.replace(' ', '-')}{out.suffix}")
                page.screenshot(path=str(path), timeout=SCREENSHOT_TIMEOUT_MS)
                shots.append(path)
        finally:
            browser.close()
    offline = [e for e in errors if any(o in e for o in OFFLINE)]
    return {"screenshots": shots, "errors": [e for e in errors if e not in offline], "offline": offline}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.webcheck", description=__doc__.split("\n\n")[0])
    p.add_argument("url")
    p.add_argument("out", type=Path)
    p.add_argument("--wait", type=float, default=25.0, help="seconds to let the viewer load and draw")
    p.add_argument("--tabs", action="store_true", help="also screenshot every tab of the blueprint")
    args = p.parse_args(argv)
    why = available()
    if why:
        print(f"error: {why}", file=sys.stderr)
        return 2
    result = check(args.url, args.out, args.wait, args.tabs)
    for path in result["screenshots"]:
        print(path)
    print(f"{len(result['offline'])} errors of unreachable resources (offline)")
    for e in result["errors"]:
        print(f"console error: {e[:300]}")
    return 1 if result["errors"] else 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Headless Chromium for the dashboard's browser tests and its documentation screenshot.

Debian's system ``chromium`` driven by Playwright (never Playwright's downloaded browsers), in
a fresh empty profile, with background networking, updates and sync off, so a run touches no
network and leaves nothing behind::

    python -m waveman.dashboard.browser --out docs/img/dashboard.png --source sim:SCRIPT.toml [dashboard options]
"""

from __future__ import annotations

import argparse
import contextlib
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Iterator

from .cli import build_dashboard, register
from .server import make_server

CHROMIUM = "/usr/bin/chromium"

CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run")


def chromium_missing() -> str | None:
    """Why the browser cannot run here, or None."""
    if not Path(CHROMIUM).exists():
        return f"{CHROMIUM} is missing (install Debian's chromium: apt-get install -y chromium)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the playwright Python package is not installed"
    return None


@contextlib.contextmanager
def open_browser(viewport: tuple[int, int] = (1500, 960)) -> Iterator:
    """A Playwright browser context on the system Chromium in a new empty ``--user-data-dir``."""
    from playwright.sync_api import sync_playwright

    profile = tempfile.mkdtemp(prefix="waveman-chromium-")
    try:
        with sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(
                profile, executable_path=CHROMIUM, headless=True, args=list(CHROMIUM_FLAGS),
                viewport={"width": viewport[0], "height": viewport[1]})
            try:
                yield ctx
            finally:
                ctx.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    """Serve the dashboard (any ``waveman dashboard`` options), wait for decisions, save a screenshot."""
    ap = argparse.ArgumentParser(prog="python -m waveman.dashboard.browser", description=main.__doc__)
    ap.add_argument("--out", type=Path, default=Path("docs/img/dashboard.png"))
    ap.add_argument("--decisions", type=int, default=2, help="decisions to wait for before the shot")
    ap.add_argument("--timeout-s", type=float, default=60.0)
    ap.add_argument("--min-points", type=int, default=3, help="points the shot frame must hold")
    ours, rest = ap.parse_known_args(argv)
    why = chromium_missing()
    if why:
        print(f"screenshot: {why}", file=sys.stderr)
        return 2
    parser = argparse.ArgumentParser(prog="waveman")
    register(parser.add_subparsers())
    args = parser.parse_args(["dashboard", *rest])
    dash, cleanup = build_dashboard(args)
    server = make_server(dash, "127.0.0.1", args.port)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    while not server.started:
        if not thread.is_alive():
            raise RuntimeError("the dashboard server did not start")
        time.sleep(0.05)
    try:
        with open_browser() as ctx:
            page = ctx.new_page()
            page.goto(f"http://127.0.0.1:{args.port}/")
            # after the decisions, shoot a frame in which the radar sees someone
            page.wait_for_function(f"window.waveman.stats.decisions >= {ours.decisions} && window.waveman.frame "
                                   f"&& window.waveman.frame.n >= {ours.min_points} && window.waveman.link "
                                   f"&& window.waveman.frame.rd && window.waveman.frame.rd.peak > 0",
                                   timeout=ours.timeout_s * 1e3)
            page.wait_for_timeout(80)  # the next animation frame has drawn it
            ours.out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(ours.out), full_page=True)
    finally:
        server.should_exit = True
        thread.join(10)
        cleanup()
    print(f"wrote {ours.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

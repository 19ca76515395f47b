"""Headless Chromium that opens a report page: for its test (tests/process/test_report_page.py)
and its benchmark (benchmarks/report.py).

Debian's package (/usr/bin/chromium, which .ci/run installs) or Playwright's own download,
driven by Playwright. Started with the flags a closed network needs: without the background
networking ones Chromium keeps dialling Google's hosts and waits on the refusals.
"""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

from flightstack.core import codec

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync"]
CHROMIUM_ENV = "MPCGPS_CHROMIUM"
"""Names a Chromium binary to use instead of looking for one."""


def chromium_binary() -> str | None:
    """The Chromium to drive: $MPCGPS_CHROMIUM, Debian's, or None for Playwright's own."""
    for candidate in (os.environ.get(CHROMIUM_ENV), shutil.which("chromium"),
                      shutil.which("chromium-browser")):
        if candidate and Path(candidate).is_file():
            return candidate
    return None


def why_no_browser() -> str | None:
    """None when a browser can be driven, else the one-line reason (a test skips with it)."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright is not installed: pip install -e '.[test]'"
    if chromium_binary() is None:
        from playwright.sync_api import sync_playwright

        with sync_playwright() as pw:
            if not Path(pw.chromium.executable_path).is_file():
                return ("no Chromium: install Debian's (apt-get install chromium), set "
                        f"{CHROMIUM_ENV}, or run `playwright install chromium`")
    return None


def open_times_s(page_path: Path, times: int) -> list[tuple[float, float, float]]:
    """(first paint, drawn, scene) seconds, each of times fresh openings of the page in one
    headless Chromium: from the navigation's start to the first paint and to the page's
    ``data-ready`` (what it opened showing is drawn); then from scrolling to its 3-D view to
    ``data-scene-drawn`` (NaN for a page without one)."""
    from playwright.sync_api import sync_playwright

    samples = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium_binary(), args=CHROMIUM_FLAGS)
        try:
            for _ in range(times):
                page = browser.new_page(viewport={"width": 1280, "height": 900})
                page.goto(Path(page_path).resolve().as_uri())
                page.wait_for_selector("body[data-ready='1']", state="attached",
                                       timeout=120_000)
                paint_ms, ready_ms = page.evaluate(
                    "[performance.getEntriesByName('first-paint')[0]?.startTime ?? NaN,"
                    " Number(document.body.dataset.drawnMs)]")
                scene_s = math.nan
                if page.locator("#scene-3d").count():
                    scrolled_ms = page.evaluate(
                        "document.getElementById('scene-3d').scrollIntoView(); performance.now()")
                    page.wait_for_selector("body[data-scene-drawn='1']", state="attached",
                                           timeout=120_000)
                    scene_ms = page.evaluate("Number(document.body.dataset.sceneMs)")
                    scene_s = codec.seconds_from_ms(max(scene_ms - scrolled_ms, 0.0))
                samples.append((codec.seconds_from_ms(paint_ms), codec.seconds_from_ms(ready_ms),
                                scene_s))
                page.close()
        finally:
            browser.close()
    return samples

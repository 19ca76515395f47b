"""Headless Chromium for the tests that open a report page (tests/process/test_report_page.py).

Debian's package (/usr/bin/chromium, which .ci/run installs) or Playwright's own download,
driven by Playwright. Started with the flags a closed network needs: without the background
networking ones Chromium keeps dialling Google's hosts and waits on the refusals.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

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
    """None when a browser can be driven, else the one-line reason a test skips with."""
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

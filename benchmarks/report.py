"""Report benchmark (``mpcgps bench report``): the page of a 20-flight evaluation.

A real evaluation (``mpcgps evaluate`` of tests/data/policy_cylinder.onnx in the forest's test
worlds, 20 flights of at most 120 s; 4 of 20 s with ``--quick``) writes its folder; then the
rows time what a reader waits for: writing report.html from the folder (groundstation/report,
median of 3), its size, and its opening in headless Chromium (groundstation/report/browser.py),
from the navigation's start to the first paint and to what the page opened showing drawn (its
tables; the 3-D view below them is drawn when scrolled to), and then the 3-D view from the
scroll to it, each a fresh page, beside a page of plotly.js alone (the library's own loading,
the floor under the page's).
On request only: it flies the evaluation first and needs a Chromium.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from benchmarks.stats import Row

SECTION = "report page (mpcgps report)"
POLICY = Path(__file__).resolve().parents[1] / "tests" / "data" / "policy_cylinder.onnx"
OPEN_TARGET_S = 2.0
"""Issue N: the page of a 20-flight evaluation opens in under 2 s ..."""
SIZE_TARGET_MB = 10.0
"""... and is at most 10 MB."""


@dataclass(frozen=True)
class ReportBenchConfig:
    """The evaluation behind the page and how often each figure is measured."""

    flights: int = 20
    """Test flights of the evaluation, each in a forest of its own (the issue's 20)."""
    max_duration_s: float = 120.0
    """Cap of each flight, simulated seconds (the evaluation's default)."""
    writes: int = 3
    """Times the page is written from the folder."""
    opens: int = 5
    """Fresh pages opened in one Chromium."""
    jobs: int = 2
    """Flights in the air at once while the evaluation flies."""


def run(config: ReportBenchConfig) -> list[Row]:
    """Rows: page written, its size, first paint and drawn in Chromium."""
    from flightstack.core.scenario import resolve_scenario
    from groundstation.report.browser import open_times_s, why_no_browser
    from groundstation.report.page import report_folder
    from groundstation.testflights import EvaluationConfig
    from groundstation.testflights import run as evaluate

    reason = why_no_browser()
    if reason:
        raise RuntimeError(f"report benchmark: {reason}")
    with tempfile.TemporaryDirectory(prefix="mpcgps-bench-report-") as tmp:
        out = Path(tmp)
        evaluate(EvaluationConfig(POLICY, resolve_scenario(world="forest"), config.flights,
                                  config.max_duration_s, out=out, jobs=config.jobs))
        writes = []
        for _ in range(config.writes):
            t0 = time.perf_counter()
            page = report_folder(out)
            writes.append(time.perf_counter() - t0)
        size_mb = page.stat().st_size / 1e6
        opened = open_times_s(page, config.opens)
        bare = out / "plotly-only.html"
        bare.write_text(_plotly_only_page())
        library = open_times_s(bare, config.opens)
    what = f"{config.flights}-flight forest evaluation (at most {config.max_duration_s:g} s each)"
    return [
        Row("report: page written from the folder", "s", writes, section=SECTION,
            higher_is_better=False, note=f"{what}: tlogs read, worlds, 3-D meshes, HTML"),
        Row("report: page size", "MB", [size_mb], target=SIZE_TARGET_MB,
            higher_is_better=False, section=SECTION, note="plotly.js (4.6 MB) included"),
        Row("report: opened in Chromium, first paint", "s", [p for p, _, _ in opened],
            higher_is_better=False, section=SECTION,
            note="headless Chromium (software WebGL), a fresh page each time"),
        Row("report: opened in Chromium, its first screen drawn", "s",
            [d for _, d, _ in opened], target=OPEN_TARGET_S, higher_is_better=False,
            section=SECTION, note="from the navigation's start to the page's data-ready, "
            "1280 x 900 px"),
        Row("report: its 3-D view drawn once scrolled to", "s", [v for _, _, v in opened],
            higher_is_better=False, section=SECTION,
            note="from the scroll to the first flight's scene and time panels drawn"),
        Row("peer: a page of plotly.js alone, opened", "s", [d for _, d, _ in library],
            higher_is_better=False, section=SECTION,
            note="the same plotly.js and nothing else: what the library's own loading costs "
                 "in this browser, the floor under the report's figure"),
    ]


def _plotly_only_page() -> str:
    """An HTML page holding plotly.js and a script that says it ran (data-drawn-ms)."""
    from plotly.offline import get_plotlyjs

    return ("<!DOCTYPE html><html><head><meta charset=\"utf-8\"></head><body>"
            f"<script>{get_plotlyjs()}</script><script>document.body.dataset.drawnMs = "
            "String(performance.now()); document.body.dataset.ready = '1';</script>"
            "</body></html>")

"""The report page of a real evaluation, opened in headless Chromium.

Two forest flights of the trained cylinder policy over MAVLink write report.html (mpcgps
evaluate does); the page is then opened offline, with every request that is not the file
itself refused: it loads with no console error, draws a 3-D view that is not blank (when it is
on screen: below the first screen, once scrolled to), shows the JSON's own figures, and draws
another flight when it is chosen.
"""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from flightstack.core.scenario import resolve_scenario
from groundstation.report.browser import CHROMIUM_FLAGS, chromium_binary, why_no_browser
from groundstation.report.cli import main as report_main
from groundstation.report.page import report_line
from groundstation.testflights import EvaluationConfig, run

POLICY = Path(__file__).resolve().parents[1] / "data" / "policy_cylinder.onnx"


@pytest.fixture(scope="module")
def evaluation(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("evaluation")
    run(EvaluationConfig(POLICY, resolve_scenario(world="forest"), 2, 6.0, out=out,
                         instance=9, seed=7))
    return out


@pytest.fixture(scope="module")
def browser():
    reason = why_no_browser()
    if reason:
        pytest.skip(reason)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        chromium = pw.chromium.launch(executable_path=chromium_binary(), args=CHROMIUM_FLAGS)
        yield chromium
        chromium.close()


@pytest.fixture(scope="module")
def opened(evaluation, browser):
    """The evaluation's page, drawn: (page, console errors, requests refused)."""
    page = browser.new_page(viewport={"width": 1280, "height": 1000})
    errors, refused = [], []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    target = (evaluation / "report.html").as_uri()

    def only_the_file(route):
        if route.request.url == target:
            route.continue_()
        else:
            refused.append(route.request.url)
            route.abort()

    page.route("**/*", only_the_file)
    page.goto(target)
    page.wait_for_selector("body[data-ready='1']", state="attached", timeout=60_000)
    yield page, errors, refused
    page.close()


def test_the_page_loads_offline_with_no_console_error(opened):
    page, errors, refused = opened
    assert errors == []
    assert refused == []  # self-contained: nothing fetched but the file


def test_the_3d_view_is_drawn(opened):
    from PIL import Image

    page, _, _ = opened
    page.locator("#scene-3d").scroll_into_view_if_needed()
    page.wait_for_selector("body[data-scene-drawn='1']", state="attached", timeout=60_000)
    shot = Image.open(io.BytesIO(page.locator("#scene-3d").screenshot())).convert("RGB")
    colours = np.unique(np.asarray(shot).reshape(-1, 3), axis=0)
    assert len(colours) > 64  # shaded obstacles, a path and axes, not a blank box
    title = page.evaluate("document.getElementById('scene-3d').layout.title.text")
    assert title == "flight 0, forest seed 7"
    traces = page.evaluate("document.getElementById('scene-3d').data.map(t => t.type)")
    assert "mesh3d" in traces and "scatter3d" in traces


def test_the_page_shows_the_json_figures(opened, evaluation):
    page, _, _ = opened
    saved = json.loads((evaluation / "evaluation.json").read_text())
    cells = page.evaluate("""() => Array.from(document.querySelectorAll('#rows tr[data-row]'))
        .map(r => Object.fromEntries(Array.from(r.querySelectorAll('td'))
                                     .map(td => [td.dataset.key, td.textContent])))""")
    assert len(cells) == len(saved["flights"]) == 2
    for shown, flight in zip(cells, saved["flights"], strict=True):
        assert int(shown["index"]) == flight["index"] and int(shown["seed"]) == flight["seed"]
        assert shown["ending"] == flight["ending"]
        assert float(shown["duration_s"]) == pytest.approx(flight["duration_s"], abs=0.051)
        assert float(shown["progress_m"]) == pytest.approx(flight["progress_m"], abs=0.051)
        assert float(shown["altitude_min_m"]) == pytest.approx(flight["altitude_min_m"],
                                                               abs=0.0051)
    estimates = page.evaluate("""() => Array.from(document.querySelectorAll('td[data-estimate]'))
        .map(td => [td.dataset.estimate, td.dataset.key, td.textContent])""")
    assert {(name, key) for name, key, _ in estimates} >= {
        ("duration_s", k) for k in ("mean", "std", "low", "high", "flights")}
    for name, key, text in estimates:
        assert float(text) == pytest.approx(saved[name][key], abs=0.0051)


def test_a_3d_view_below_the_first_screen_is_drawn_when_scrolled_to(evaluation, browser):
    """On a screen the tables fill, the page is ready with its 3-D view not yet drawn (its
    WebGL set-up waits for the reader), and draws it once it is scrolled into view."""
    page = browser.new_page(viewport={"width": 1280, "height": 200})
    try:
        page.goto((evaluation / "report.html").as_uri())
        page.wait_for_selector("body[data-ready='1']", state="attached", timeout=60_000)
        assert page.evaluate("document.getElementById('scene-3d').data === undefined")
        assert page.evaluate("document.body.dataset.sceneDrawn") is None
        page.locator("#scene-3d").scroll_into_view_if_needed()
        page.wait_for_selector("body[data-scene-drawn='1']", state="attached", timeout=60_000)
        assert page.evaluate("document.getElementById('scene-3d').layout.title.text") == (
            "flight 0, forest seed 7")
    finally:
        page.close()


def test_choosing_another_flight_draws_it(opened):
    page, errors, _ = opened
    page.select_option("#scene-select", "1")
    page.wait_for_function("document.getElementById('scene-3d').layout.title.text"
                           " === 'flight 1, forest seed 8'", timeout=30_000)
    chosen = page.evaluate("document.querySelector('tr.chosen').dataset.scene")
    assert chosen == "1" and errors == []


def test_report_rewrites_the_page_and_refuses_a_folder_of_nothing(evaluation, tmp_path,
                                                                   capsys):
    out = tmp_path / "again.html"
    assert report_main([str(evaluation), "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip() == f"report: {out}"
    assert out.read_bytes() == (evaluation / "report.html").read_bytes()
    assert report_main([str(tmp_path)]) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith("mpcgps report: ") and "not an evaluation" in error
    assert "\n" not in error


def test_a_command_whose_folder_cannot_be_read_says_so_and_keeps_its_results(evaluation,
                                                                              tmp_path):
    copy = tmp_path / "evaluation"
    shutil.copytree(evaluation, copy)
    (world,) = copy.glob("tlogs/flight_01_*/world.json")
    world.unlink()
    line = report_line(copy)
    assert line.startswith("report: not written: ") and str(world) in line and "\n" not in line
    assert (copy / "evaluation.json").is_file()

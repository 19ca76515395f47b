"""One self-contained HTML page from a Report (groundstation/report/sources.py).

plotly.js is written into the page, so it opens with no network; it comes after the tables, which
show while the browser is still reading it. The figures are plotly's JSON
in ``<script type="application/json">`` elements. When the page loads it draws the figures at
its top (training, table) and the first scene only if the scene is on screen: otherwise once the
reader scrolls to it (the 3-D view's WebGL set-up is most of a page's drawing, and an evaluation's
tables fill the first screen), or chooses a flight; another scene when it is chosen (one WebGL
view at a time: a browser allows only a few). ``data-ready`` on ``<body>`` says that what the page
opened showing is drawn (``data-drawn-ms``: when, from the navigation's start), and
``data-scene-drawn`` (``data-scene-ms``) that a scene is. Every figure in the tables is the
source JSON's value, written with the column's format; the cell keeps the key it came from
(``data-key``) so a reader, or a test, can trace it back.
"""

from __future__ import annotations

import html
import math
from pathlib import Path

from flightstack.core.files import atomic_write
from groundstation.report.figures import (
    scene_figure,
    table_figure,
    timeline_figure,
    training_figure,
)
from groundstation.report.sources import Column, Report

REPORT_FILE = "report.html"
"""The page's name in the folder it reports on."""

STYLE = """
body { font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 1200px;
       color: #222; padding: 0 1em; }
h1 { font-size: 1.4em; } h2 { font-size: 1.15em; margin-top: 1.6em; }
table { border-collapse: collapse; font-size: 0.9em; }
th, td { border-bottom: 1px solid #ddd; padding: 0.25em 0.6em; text-align: right; }
th { background: #f4f4f4; } td.text { text-align: left; }
tr.scene-row { cursor: pointer; } tr.scene-row:hover, tr.chosen { background: #eef4fb; }
.crash { color: #d62728; font-weight: 600; }
.provenance { color: #555; font-size: 0.85em; font-family: monospace; }
"""

SCRIPT = """
const figures = JSON.parse(document.getElementById('report-figures').textContent);
const config = {responsive: true, displaylogo: false};
function draw(id, fig) { return Plotly.react(id, fig.data, fig.layout, config); }
let sceneShown = null;
function showScene(i) {
  document.querySelectorAll('tr.scene-row').forEach(
    r => r.classList.toggle('chosen', Number(r.dataset.scene) === i));
  const select = document.getElementById('scene-select');
  if (select) select.value = String(i);
  sceneShown = Promise.all([draw('scene-3d', figures.scenes[i]),
                            draw('scene-timeline', figures.timelines[i])]).then(() => {
    document.body.dataset.sceneMs = String(performance.now());
    document.body.dataset.sceneDrawn = '1';
  });
  return sceneShown;
}
function sceneOnScreen() {
  // The first scene, drawn now if it is on screen, else once it comes into view: resolves with
  // its drawing, or at once when it is not on screen as the page opens.
  return new Promise(opened => {
    const observer = new IntersectionObserver(entries => {
      const visible = entries.some(e => e.isIntersecting);
      if (visible) {
        observer.disconnect();
        opened(sceneShown || showScene(0));
      } else {
        opened(null);
      }
    });
    observer.observe(document.getElementById('scene-3d'));
  });
}
const drawn = [];
if (figures.training) drawn.push(draw('training-figure', figures.training));
if (figures.table) drawn.push(draw('table-figure', figures.table));
if (figures.scenes.length) {
  drawn.push(sceneOnScreen());
  document.getElementById('scene-select').addEventListener(
    'change', e => showScene(Number(e.target.value)));
  document.querySelectorAll('tr.scene-row').forEach(
    r => r.addEventListener('click', () => showScene(Number(r.dataset.scene))));
}
Promise.all(drawn).then(() => {
  document.body.dataset.drawnMs = String(performance.now());
  document.body.dataset.ready = '1';
});
"""


def write_report(report: Report, out: Path) -> Path:
    """The page for report at out, written whole or not at all."""
    return atomic_write(Path(out), lambda f: f.write(page(report).encode()))


def page(report: Report) -> str:
    """The page's HTML."""
    from plotly.offline import get_plotlyjs

    figures = {"scenes": [scene_figure(s) for s in report.scenes],
               "timelines": [timeline_figure(s) for s in report.scenes],
               "training": training_figure(report.training) if report.training else None,
               "table": table_figure(report.rows) if report.kind == "table" else None}
    parts = [f"<h1>{_e(report.title)}</h1>", _provenance(report)]
    if report.estimates:
        parts.append(_estimates(report.estimates))
    if report.survival:
        parts.append(_survival(report.survival))
    if figures["training"] is not None:
        parts.append('<h2>Training, per iteration</h2><div id="training-figure"></div>')
    if figures["table"] is not None:
        parts.append('<h2>Test-flight duration beside the paper\'s</h2>'
                     '<div id="table-figure"></div>')
    parts.append(_rows_table(report))
    if report.scenes:
        parts.append(_scene_section(report))
    if report.links:
        parts.append("<h2>Reports this one leads to</h2><ul>" + "".join(
            f'<li><a href="{_e(href)}">{_e(text)}</a></li>' for text, href in report.links)
            + "</ul>")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{_e(report.title)}</title><style>{STYLE}</style></head>\n<body>\n"
            + "\n".join(parts) + f"\n<script>{get_plotlyjs()}</script>"
            + '\n<script type="application/json" id="report-figures">'
            + _figures_json(figures) + f"</script>\n<script>{SCRIPT}</script>\n</body></html>\n")


def _figures_json(figures: dict) -> str:
    """The figures as one JSON object, safe inside a <script> element."""
    def one(fig) -> str:
        return "null" if fig is None else fig.to_json()

    text = ('{"scenes": [' + ",".join(one(f) for f in figures["scenes"]) + '], "timelines": ['
            + ",".join(one(f) for f in figures["timelines"]) + '], "training": '
            + one(figures["training"]) + ', "table": ' + one(figures["table"]) + "}")
    return text.replace("</", "<\\/")


def _e(text: object) -> str:
    return html.escape(str(text))


def _provenance(report: Report) -> str:
    lines = [f"source: {report.source}"]
    lines += [f"{key}: {value}" for key, value in report.header.items()]
    return '<p class="provenance">' + "<br>".join(_e(line) for line in lines) + "</p>"


ESTIMATE_NAMES = {"duration_s": "duration, s", "progress_m": "progress along the task, m"}


def _estimates(estimates: dict[str, dict]) -> str:
    """Mean, per-flight std and 95 % interval of each figure."""
    rows = []
    for name, e in estimates.items():
        cells = "".join(f'<td data-estimate="{name}" data-key="{key}">{_number(e.get(key))}</td>'
                        for key in ("mean", "std", "low", "high", "flights"))
        rows.append(f'<tr><td class="text">{_e(ESTIMATE_NAMES.get(name, name))}</td>{cells}</tr>')
    return ('<h2>Over all flights</h2><table id="estimates"><tr><th></th><th>mean</th>'
            "<th>std over flights</th><th>95 % interval, low</th><th>high</th><th>flights</th>"
            "</tr>" + "".join(rows) + "</table>")


def _survival(survival: tuple[tuple[str, dict], ...]) -> str:
    """A robustness sweep's figures, a row for all starts and one per axis value, as
    ``mpcgps robustness`` prints them (flying T s: neither crashed, stalled nor ended by T)."""
    keys = [k for k in survival[0][1] if k.startswith("survive_")]
    columns = [(f"flying {k.removeprefix('survive_').removesuffix('s')} s", k, "{:.0%}")
               for k in keys] + [("10 s progress", "progress_10s_share", "{:.0%}"),
                                 ("mean s", "duration_mean_s", "{:.1f}"),
                                 ("mean m", "progress_mean_m", "{:.1f}"),
                                 ("flights", "flights", "{}")]
    head = "".join(f"<th>{_e(h)}</th>" for h, _, _ in columns)
    rows = "".join(
        f'<tr data-survival="{_e(name)}"><td class="text">{_e(name)}</td>'
        + "".join(f'<td data-key="{key}">{_e(fmt.format(figures[key]))}</td>'
                  for _, key, fmt in columns) + "</tr>"
        for name, figures in survival)
    return (f'<h2>Survival over the starts</h2><table id="survival"><tr><th></th>{head}</tr>'
            f"{rows}</table>")


def _number(value: object) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return "-" if math.isnan(value) else f"{value:.2f}"
    return _e(value)


def _rows_table(report: Report) -> str:
    """One row per flight, iteration or cell; a row with a scene shows it when clicked."""
    head = "".join(f"<th>{_e(c.heading)}</th>" for c in report.columns)
    rows = []
    clickable = len(report.scenes) == len(report.rows)
    for i, record in enumerate(report.rows):
        attrs = f' class="scene-row" data-scene="{i}"' if clickable else ""
        cells = "".join(_cell(c, record) for c in report.columns)
        rows.append(f'<tr data-row="{i}"{attrs}>{cells}</tr>')
    what = {"training run": "Iterations", "table": "Cells"}.get(report.kind, "Flights")
    hint = " (click one to show it below)" if clickable and report.scenes else ""
    return (f"<h2>{what}{hint}</h2><table id=\"rows\"><tr>{head}</tr>" + "".join(rows)
            + "</table>")


def _cell(column: Column, record: dict) -> str:
    value = record.get(column.key)
    try:
        text = "-" if value is None else column.fmt.format(value)
    except (TypeError, ValueError):
        text = str(value)
    kind = "text" if isinstance(value, str) else "number"
    crash = " crash" if column.key == "ending" and record.get("crash_text") else ""
    return f'<td class="{kind}{crash}" data-key="{_e(column.key)}">{_e(text)}</td>'


def _scene_section(report: Report) -> str:
    options = "".join(f'<option value="{i}">{_e(s.title)}</option>'
                      for i, s in enumerate(report.scenes))
    return ("<h2>In its world: the path in 3-D (drag to turn, scroll to zoom), then altitude, "
            "speed and the nearest obstacle against time</h2>"
            f'<label>shown: <select id="scene-select">{options}</select></label>'
            '<div id="scene-3d"></div><div id="scene-timeline"></div>')


def report_folder(folder: Path, out: Path | None = None) -> Path:
    """Read folder (sources.read_folder) and write its page, by default folder/report.html."""
    from groundstation.report.sources import read_folder

    folder = Path(folder)
    return write_report(read_folder(folder), out or folder / REPORT_FILE)


def report_line(folder: Path) -> str:
    """'report: PATH' once the folder's page is written, or 'report: not written: WHY' for a
    folder it cannot read: the command that flew or trained has its results written already,
    and a page it cannot make does not undo them (``mpcgps report`` makes it later)."""
    from flightstack.core.errors import ConfigError

    try:
        return f"report: {report_folder(folder)}"
    except (ConfigError, OSError) as exc:
        return f"report: not written: {exc}"


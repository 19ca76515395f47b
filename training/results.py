"""``mpcgps results``: docs/results.md's figures, rendered from the stored result files.

``mpcgps results [--check]`` · ``mpcgps results add NAME FILE``

docs/results.md is prose written by hand around generated blocks (docs/design.md §8)::

    <!-- results: NAME [NAME ...] -->
    ...rendered from docs/results/NAME.json: never edited by hand...
    <!-- end results -->

Each NAME is a stored result file ``docs/results/NAME.json``: the JSON that ``mpcgps
evaluate``, ``robustness``, ``table``, ``bench`` or ``px4-suite`` wrote, holding the command
that made it, its commit, date and machine (flightstack/core/provenance.py). A block renders its
files by their ``format``: a table's cells in the paper's layout with their intervals,
evaluations and robustness sweeps as one row per file, a benchmark run as its rows, a run of
PX4's tests as its cases; under every block, the command, commit, date and machine of each file.
``mpcgps results`` rewrites every block;
``--check`` only compares, and exits 1 naming the stale blocks (the test suite runs it);
``add`` copies a command's JSON into docs/results/ after checking that it names its command,
commit, date and machine.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from flightstack.core.files import atomic_write
from flightstack.core.help import HelpFormatter, description

ROOT = Path(__file__).resolve().parents[1]
"""The repository."""
DOC = ROOT / "docs" / "results.md"
STORE = ROOT / "docs" / "results"
BLOCK = re.compile(r"(<!-- results: (?P<names>[a-z0-9 _-]+) -->\n)(?P<body>.*?)"
                   r"(<!-- end results -->)", re.S)
"""A generated block of docs/results.md: its opening marker, body and closing marker."""
PROVENANCE = ("command", "commit", "date_utc", "machine")
"""What every stored result file must hold."""


class ResultsError(ValueError):
    """A result file that cannot be stored or rendered, or a block naming a missing file."""


def load(name: str, store: Path = STORE) -> dict:
    """docs/results/NAME.json; ResultsError if missing or not a result file."""
    path = store / f"{name}.json"
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ResultsError(f"{path}: cannot read a result file ({exc})") from exc
    missing = [k for k in PROVENANCE if k not in data]
    if missing or "format" not in data:
        raise ResultsError(f"{path}: not a result file (no {', '.join(missing or ['format'])})")
    return data


# ---- rendering ----------------------------------------------------------------------------------


def _estimate(e: dict, digits: int = 1) -> str:
    f = f"{{:.{digits}f}}"
    return (f"{f.format(e['mean'])} ± {f.format(e['std'])} "
            f"[{f.format(e['low'])}, {f.format(e['high'])}]")


def _endings(counts: dict, cap_s: float) -> str:
    names = {"reached the cap": f"reached the {cap_s:g} s cap"}
    return ", ".join(f"{n} {names.get(e, e)}" for e, n in counts.items() if n)


def _cap(data: dict) -> float:
    return float(data["config"]["max_duration_s"])


def _worlds(w: dict) -> str:
    return f"{w['split']} {w['first_seed']}–{w['last_seed']}"


def render_evaluations(files: dict[str, dict]) -> str:
    """One row per evaluation: worlds, flights, duration and progress with intervals, endings."""
    lines = ["| result | world | world seeds | flights | duration s | progress m | "
             "along-task speed | endings |", "|---|---|---|---|---|---|---|---|"]
    for name, d in files.items():
        lines.append(f"| {name} | {d['config']['world']} | {_worlds(d['worlds'])} | "
                     f"{len(d['flights'])} | {_estimate(d['duration_s'])} | "
                     f"{_estimate(d['progress_m'])} | {d['along_task_share']['mean']:.0%} | "
                     f"{_endings(d['endings'], _cap(d))} |")
    return "\n".join(lines)


def render_robustness(files: dict[str, dict]) -> str:
    """One row per sweep: starts, the share still flying after 10 s (and 60 s), early
    progress, mean duration and progress."""
    first = next(iter(files.values()))["all"]
    shown = [k for k in first if k.startswith("survive_")]
    lines = ["| result | world seeds | starts | "
             + " | ".join(f"flying after {k.removeprefix('survive_').removesuffix('s')} s"
                          for k in shown)
             + " | progress in the first 10 s | mean s | mean m |",
             "|---|---|---|" + "---|" * (len(shown) + 3)]
    for name, d in files.items():
        a = d["all"]
        lines.append(f"| {name} | {_worlds(d['worlds'])} | {a['flights']} | "
                     + " | ".join(f"{a[k]:.0%}" for k in shown)
                     + f" | {a['progress_10s_m']:.1f} m ({a['progress_10s_share']:.0%} of the "
                       f"task speed's) | {a['duration_mean_s']:.1f} | {a['progress_mean_m']:.1f} |")
    return "\n".join(lines)


def render_tables(files: dict[str, dict]) -> str:
    """Every table's cells in the paper's layout (training/table/report.py)."""
    from training.table import report  # matplotlib: only to render a table
    from training.table.grid import Cell

    parts = []
    for d in files.values():
        results = {Cell(c["task"], c["model_error"], c["variant"], c["seed"]): c["result"]
                   for c in d["cells"]}
        parts.append(report.tables_markdown(results))
    return "\n".join(parts).rstrip("\n")


def render_bench(files: dict[str, dict]) -> str:
    """A benchmark run's rows: median, p10, p90 over its repetitions, the target."""
    lines = ["| section | benchmark | median | p10 | p90 | unit | target | met |",
             "|---|---|---|---|---|---|---|---|"]
    for d in files.values():
        for r in d["rows"]:
            target = "" if r.get("target") is None else (
                (">= " if r.get("higher_is_better", True) else "<= ") + f"{r['target']:g}")
            met = {None: "", True: "yes", False: "**no**"}[r.get("ok")]
            lines.append(f"| {r.get('section', '')} | {r['name']} | {r['median']:.4g} | "
                         f"{r['p10']:.4g} | {r['p90']:.4g} | {r['unit']} | {target} | {met} |")
    return "\n".join(lines)


def render_px4_suite(files: dict[str, dict]) -> str:
    """A run of PX4's own MAVSDK tests (``mpcgps px4-suite``): each case's outcome and time,
    then the counts."""
    lines = ["| result | case | outcome | s | why |", "|---|---|---|---|---|"]
    totals = []
    for name, d in files.items():
        for c in d["cases"]:
            outcome = c["outcome"] if c["outcome"] == "passed" else f"**{c['outcome']}**"
            why = c["reason"].replace("|", "\\|")
            lines.append(f"| {name} | `{c['case']}` | {outcome} | {c['seconds']:.0f} | {why} |")
        counts = ", ".join(f"{n} {k}" for k, n in d["counts"].items() if n)
        totals.append(f"{name}: {len(d['cases'])} cases (marker `{d['marker']}`, airframe "
                      f"{d.get('airframe', 'quad')}, `--speed {d['speed']:g}`, world "
                      f"{d['world']}): {counts}.")
    return "\n".join(lines) + "\n\n" + "\n".join(totals)


RENDERERS = {"mpcgps-evaluation/2": render_evaluations,
             "mpcgps-robustness/2": render_robustness,
             "mpcgps-table/2": render_tables,
             "mpcgps-bench/2": render_bench,
             "mpcgps-px4-suite/1": render_px4_suite}
"""A result file's format -> the function that renders a block of such files."""


def provenance_lines(files: dict[str, dict]) -> str:
    """Under a block: each file's command, commit, date and machine."""
    lines = []
    for name, d in files.items():
        m = d["machine"]
        lines.append(f"- `{name}`: `{d['command']}` — commit {d['commit'][:12]}, "
                     f"{d['date_utc'][:16].replace('T', ' ')} UTC, {m.get('cpu_model') or '?'} "
                     f"({m.get('cpu_count')} CPUs), Python {m.get('python', '?')}")
    return "\n".join(lines)


def render_block(names: list[str], store: Path = STORE) -> str:
    """The body of a block naming these result files (all of one format)."""
    files = {name: load(name, store) for name in names}
    formats = {d["format"] for d in files.values()}
    if len(formats) != 1 or (fmt := formats.pop()) not in RENDERERS:
        raise ResultsError(f"block {' '.join(names)}: the files' formats {sorted(formats)} "
                           f"are not one of {', '.join(RENDERERS)}")
    return f"{RENDERERS[fmt](files)}\n\n{provenance_lines(files)}\n"


def rendered(text: str, store: Path = STORE) -> str:
    """docs/results.md's text with every block rendered anew."""
    return BLOCK.sub(lambda m: m.group(1) + render_block(m.group("names").split(), store)
                     + m.group(4), text)


# ---- the command --------------------------------------------------------------------------------


def add(name: str, source: Path, store: Path = STORE) -> Path:
    """Store a command's result JSON as docs/results/NAME.json, checked first."""
    if not re.fullmatch(r"[a-z0-9_-]+", name):
        raise ResultsError(f"result name {name!r}: use lower-case letters, digits, - and _")
    try:
        text = Path(source).read_text()
        data = json.loads(text)
    except (OSError, ValueError) as exc:
        raise ResultsError(f"{source}: cannot read a result file ({exc})") from exc
    missing = [k for k in (*PROVENANCE, "format") if k not in data]
    if missing:
        raise ResultsError(f"{source}: not a result file (no {', '.join(missing)})")
    if data["format"] not in RENDERERS:
        raise ResultsError(f"{source}: format {data['format']!r} is not one of "
                           f"{', '.join(RENDERERS)}")
    return atomic_write(store / f"{name}.json", lambda f: f.write(text.encode()))


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mpcgps results", description=description(__doc__),
                                formatter_class=HelpFormatter)
    p.add_argument("action", nargs="?", choices=("render", "add"), default="render",
                   help="render docs/results.md (default) or add a result file")
    p.add_argument("name", nargs="?", help="add: the stored file's name (docs/results/NAME.json)")
    p.add_argument("file", nargs="?", type=Path, help="add: the command's JSON to store")
    p.add_argument("--check", action="store_true",
                   help="compare only: exit 1 if docs/results.md is not what the files render")
    return p


def main(argv: list[str] | None = None) -> int:
    """Render, check or add; 2 for a bad file or name, 1 for a stale document."""
    p = parser()
    args = p.parse_args(argv)
    try:
        if args.action == "add":
            if args.name is None or args.file is None:
                p.error("add needs NAME and FILE")
            print(f"stored {add(args.name, args.file)}")
            return 0
        text = DOC.read_text()
        new = rendered(text)
    except ResultsError as exc:
        print(f"mpcgps results: {exc}", file=sys.stderr)
        return 2
    if args.check:
        stale = [m.group("names") for m, n in zip(BLOCK.finditer(text), BLOCK.finditer(new),
                                                   strict=True) if m.group(0) != n.group(0)]
        if stale:
            print(f"mpcgps results: {DOC} is stale in the blocks of {'; '.join(stale)} "
                  "(run mpcgps results)", file=sys.stderr)
            return 1
        print(f"{DOC}: every block is what its files render")
        return 0
    if new != text:
        DOC.write_text(new)
    print(f"rendered {len(BLOCK.findall(text))} blocks in {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

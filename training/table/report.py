"""Table 1 written out: Markdown in the paper's layout, CSV and JSON per cell, a bar chart.

Per (task, model error, variant) the seeds' figures are pooled (flightstack/core/intervals.py):
training crashes as the seeds' counts; the test flights' duration and progress as the mean over
seeds of each seed's flight mean, ± the standard deviation over all their flights (the paper's
± is its flights' std), with a 95 % interval from a bootstrap over seeds and flights; and the
ratio of our mean to the paper's with its 95 % interval, the paper's own sampling error
included. A cell is marked above (below) the paper only where that interval lies wholly above
(below) 1.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from flightstack.core.files import atomic_write  # noqa: E402
from flightstack.core.intervals import (  # noqa: E402
    Ratio,
    estimate,
    flights_estimate,
    ratio_estimate,
)
from flightstack.core.registry import MODEL_ERRORS, VARIANTS, WORLDS, task_names  # noqa: E402
from groundstation.outcome import ENDINGS  # noqa: E402
from training.table.grid import Cell, PaperCell, paper_figures  # noqa: E402

COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
          "tab:pink", "tab:gray", "tab:olive", "tab:cyan")
"""One colour per variant in every panel, by its place in the registry (the paper's three
first: blue, orange, green)."""


def variant_color(variant: str) -> str:
    """The colour of a registered variant's bars."""
    return COLORS[VARIANTS.names().index(variant) % len(COLORS)]


def in_paper_order(results: dict[Cell, dict]) -> list[tuple[Cell, dict]]:
    """(cell, result) pairs in the paper's order."""
    return sorted(results.items(), key=lambda item: item[0].order)


def pooled(results: list[dict], paper: PaperCell) -> dict | None:
    """The seeds of one (task, model error, variant) together; None if none finished."""
    ok = [r for r in results if "error" not in r]
    if not ok:
        return None
    durations = [r["durations_s"] for r in ok]
    duration = estimate(durations)
    ratio = (None if paper.duration_mean_s is None else
             ratio_estimate(durations, paper.duration_mean_s, paper.duration_std_s))
    return {"seeds": len(ok), "failed": len(results) - len(ok),
            "training_seeds": [r["cell"]["seed"] for r in ok],
            "crashes": [r["training_crashes"] for r in ok],
            "rollouts": [r["training_rollouts"] for r in ok],
            "env_steps": [r.get("training_env_steps") for r in ok],
            "training_wall_s": [r["wall_s"]["training"] for r in ok],
            "duration_s": duration.as_dict(),
            "progress_m": estimate([r["progress_m"] for r in ok]).as_dict(),
            "ratio_to_paper": None if ratio is None else ratio.as_dict(),
            "versus_paper": None if ratio is None else versus(ratio),
            "seed_means_s": [r["duration_mean_s"] for r in ok],
            "ground": [r["endings"].get("ground", 0) for r in ok],
            "endings": {e: sum(r["endings"].get(e, 0) for r in ok) for e in ENDINGS
                        if any(r["endings"].get(e, 0) for r in ok)}}


def versus(ratio: Ratio) -> str:
    """'above', 'below' or 'not distinguished' from the paper, by the ratio's interval."""
    if ratio.low > 1.0:
        return "above"
    if ratio.high < 1.0:
        return "below"
    return "not distinguished"


def groups(results: dict[Cell, dict]) -> dict[tuple[str, str, str], dict | None]:
    """(task, model error, variant) -> pooled figures, for every group with a cell."""
    by_group: dict[tuple[str, str, str], list[dict]] = {}
    for cell, result in in_paper_order(results):
        by_group.setdefault((cell.task, cell.model_error, cell.variant), []).append(result)
    return {key: pooled(rs, paper_figures(key)) for key, rs in by_group.items()}


def _ours_crashes(g: dict | None) -> str:
    return "failed" if g is None else " / ".join(str(c) for c in g["crashes"])


def _training_size(g: dict | None) -> str:
    if g is None:
        return "failed"
    return " / ".join(f"{n} ({'?' if s is None else f'{s:,}'} steps, {w / 60:.0f} min)"
                      for n, s, w in zip(g["rollouts"], g["env_steps"], g["training_wall_s"],
                                         strict=True))


def _estimate_text(e: dict) -> str:
    return f"{e['mean']:.1f} ± {e['std']:.1f} [{e['low']:.1f}, {e['high']:.1f}]"


def _ours_duration(g: dict | None) -> str:
    if g is None:
        return "failed"
    text = _estimate_text(g["duration_s"])
    return f"**{text}**" if g["versus_paper"] == "above" else text


def _ours_progress(g: dict | None) -> str:
    return "failed" if g is None else _estimate_text(g["progress_m"])


def _ratio(g: dict | None) -> str:
    if g is None or g["ratio_to_paper"] is None:
        return "N/A" if g is not None else "failed"
    r = g["ratio_to_paper"]
    return f"{r['ratio']:.2f}x [{r['low']:.2f}, {r['high']:.2f}] {g['versus_paper']}"


def _endings(g: dict | None) -> str:
    if g is None:
        return "failed"
    return ", ".join(f"{n} {'cap' if e == 'reached the cap' else e}"
                     for e, n in g["endings"].items())


def _seed_means(g: dict | None) -> str:
    if g is None:
        return "failed"
    return " / ".join(f"{m:.1f}" for m in g["seed_means_s"])


def _paper_crashes(key) -> str:
    c = paper_figures(key).crashes
    return "N/A" if c is None else str(c)


def _paper_duration(key) -> str:
    p = paper_figures(key)
    if p.duration_mean_s is None:
        return "N/A"
    return f"{p.duration_mean_s:.1f} ± {p.duration_std_s:.1f}"


def markdown(results: dict[Cell, dict], header: str) -> str:
    """Table 1 as a document: a title, the header line, then tables_markdown."""
    return f"# Table 1, reproduced\n\n{header}\n\n{tables_markdown(results)}"


def tables_markdown(results: dict[Cell, dict]) -> str:
    """Both halves of Table 1 (the tasks run), our rows under the paper's in each."""
    g = groups(results)
    lines = []
    for task in task_names():
        columns = [(e, v) for e in MODEL_ERRORS.names() for v in VARIANTS.names()
                   if (task, e, v) in g]
        if not columns:
            continue
        spec = WORLDS[task]
        lines += [f"**{spec.title or task}** ({task} → {spec.test_world})", ""]
        lines.append("| | " + " | ".join(f"{MODEL_ERRORS[e].title}: {VARIANTS[v].title}"
                                            for e, v in columns) + " |")
        lines.append("|---" * (len(columns) + 1) + "|")
        rows = [("training crashes, paper", lambda k: _paper_crashes(k)),
                ("training crashes, ours", lambda k: _ours_crashes(g[k])),
                ("test flight s, paper", lambda k: _paper_duration(k)),
                ("test flight s, ours", lambda k: _ours_duration(g[k])),
                ("progress m, ours", lambda k: _ours_progress(g[k])),
                ("test flights ended, ours", lambda k: _endings(g[k])),
                ("ours / paper", lambda k: _ratio(g[k]))]
        if any(g[(task, e, v)] is not None and g[(task, e, v)]["seeds"] > 1
               for e, v in columns):
            rows.append(("per training seed, s", lambda k: _seed_means(g[k])))
        if any(g[(task, e, v)] is not None and None not in g[(task, e, v)]["env_steps"]
               for e, v in columns):
            rows.insert(2, ("training rollouts (steps, wall), ours",
                            lambda k: _training_size(g[k])))
        for label, cell_text in rows:
            lines.append(f"| {label} | " + " | ".join(cell_text((task, e, v))
                                                     for e, v in columns) + " |")
        lines.append("")
    lines.append("Ours: training crashes per training seed; test flights: mean ± per-flight "
                 "std [95 % interval over seeds and flights]; progress: distance made good "
                 "along the task; ended: how the flights ended, every seed's together (cap: "
                 "flew to the time limit); ours / paper: the ratio of the means with its 95 % "
                 "interval (the paper's sampling error included): above or below the paper "
                 "only where the interval excludes 1 (bold: above).")
    return "\n".join(lines) + "\n"


CSV_FIELDS = ("task", "model_error", "variant", "seed", "training_crashes", "training_rollouts",
              "training_env_steps",
              "duration_mean_s", "duration_std_s", "duration_low_s", "duration_high_s",
              "progress_mean_m", "progress_std_m", "ground", "paper_crashes",
              "paper_duration_mean_s", "paper_duration_std_s", "training_wall_s",
              "test_flights_wall_s", "folder", "error")


def csv_text(results: dict[Cell, dict]) -> str:
    """One row per cell (seed), the paper's figures beside ours; the interval over its
    flights."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, CSV_FIELDS, lineterminator="\n")
    writer.writeheader()
    for cell, r in in_paper_order(results):
        paper = cell.paper
        row = {"task": cell.task, "model_error": cell.model_error, "variant": cell.variant,
               "seed": cell.seed, "paper_crashes": paper.crashes,
               "paper_duration_mean_s": paper.duration_mean_s,
               "paper_duration_std_s": paper.duration_std_s,
               "folder": f"cells/{cell.name}", "error": r.get("error", "")}
        if "error" not in r:
            duration = flights_estimate(r["durations_s"])
            made = flights_estimate(r["progress_m"])
            row.update({"training_crashes": r["training_crashes"],
                        "training_rollouts": r["training_rollouts"],
                        "training_env_steps": r.get("training_env_steps"),
                        "duration_mean_s": round(duration.mean, 3),
                        "duration_std_s": round(duration.std, 3),
                        "duration_low_s": round(duration.low, 3),
                        "duration_high_s": round(duration.high, 3),
                        "progress_mean_m": round(made.mean, 3),
                        "progress_std_m": round(made.std, 3),
                        "ground": r["endings"].get("ground", 0),
                        "training_wall_s": r["wall_s"]["training"],
                        "test_flights_wall_s": r["wall_s"]["test_flights"]})
        writer.writerow(row)
    return buffer.getvalue()


def plot(results: dict[Cell, dict], path: Path) -> Path:
    """Grouped bars per task: ours (mean over seeds, spread as error bar) per model error and
    variant, the paper's figure as a black tick on each bar."""
    g = groups(results)
    tasks = [t for t in task_names() if any(k[0] == t for k in g)]
    variants, errors = VARIANTS.names(), MODEL_ERRORS.names()
    fig, axes = plt.subplots(len(tasks), 1, figsize=(10, 3.6 * len(tasks)), squeeze=False)
    width = 0.8 / len(variants)
    for ax, task in zip(axes[:, 0], tasks, strict=True):
        for j, variant in enumerate(variants):
            xs, ys, errs, paper_x, paper_y = [], [], [], [], []
            for i, error in enumerate(errors):
                key = (task, error, variant)
                if key not in g:
                    continue
                x = i + (j - (len(variants) - 1) / 2) * width
                if g[key] is not None:
                    xs.append(x)
                    d = g[key]["duration_s"]
                    ys.append(d["mean"])
                    errs.append([[d["mean"] - d["low"]], [d["high"] - d["mean"]]])
                if paper_figures(key).duration_mean_s is not None:
                    paper_x.append(x)
                    paper_y.append(paper_figures(key).duration_mean_s)
            yerr = np.hstack(errs) if errs else None
            ax.bar(xs, ys, width * 0.9, yerr=yerr, capsize=3, color=variant_color(variant))
            ax.scatter(paper_x, paper_y, marker="_", s=300, color="black", zorder=3)
        ax.set_xticks(range(len(errors)), [MODEL_ERRORS[e].title for e in errors])
        ax.set_ylabel("mean test flight (s)")
        ax.set_title(f"{WORLDS[task].title or task}: bars ours (95 % interval), black ticks "
                     "the paper's")
        handles = [Patch(color=variant_color(v), label=VARIANTS[v].title) for v in variants]
        handles.append(Line2D([], [], color="black", marker="_", markersize=14,
                              linestyle="none", label="paper"))
        ax.legend(handles=handles, fontsize=8, loc="upper right")
    fig.tight_layout()
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110))
    plt.close(fig)
    return path


def group_records(results: dict[Cell, dict]) -> list[dict]:
    """Per (task, model error, variant): the pooled figures and the table's text of each, as
    table.json stores them for the report page (groundstation/report)."""
    records = []
    for key, g in groups(results).items():
        task, model_error, variant = key
        records.append({"task": task, "model_error": model_error, "variant": variant,
                        "seeds": 0 if g is None else g["seeds"],
                        "paper": paper_figures(key).__dict__,
                        "duration_s": None if g is None else g["duration_s"],
                        "ratio_to_paper": None if g is None else g["ratio_to_paper"],
                        "versus_paper": "failed" if g is None else g["versus_paper"] or "N/A",
                        "crashes_text": _ours_crashes(g), "paper_crashes": _paper_crashes(key),
                        "duration_text": _ours_duration(g).strip("*"),
                        "paper_duration_text": _paper_duration(key),
                        "ratio_text": _ratio(g), "progress_text": _ours_progress(g)})
    return records


def write(results: dict[Cell, dict], out: Path, header: str, meta: dict) -> dict[str, Path]:
    """table.md, table.csv, table.json (with group_records) and table.png in out."""
    md = markdown(results, header)
    cells = [{**cell.__dict__, "name": cell.name, "folder": f"cells/{cell.name}",
              "paper": cell.paper.__dict__, "result": r}
             for cell, r in in_paper_order(results)]
    paths = {"md": out / "table.md", "csv": out / "table.csv", "json": out / "table.json",
             "png": out / "table.png"}
    atomic_write(paths["md"], lambda f: f.write(md.encode()))
    atomic_write(paths["csv"], lambda f: f.write(csv_text(results).encode()))
    payload = {**meta, "cells": cells, "groups": group_records(results)}
    atomic_write(paths["json"], lambda f: f.write(json.dumps(payload, indent=2).encode()))
    plot(results, paths["png"])
    return paths

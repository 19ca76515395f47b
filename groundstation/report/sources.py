"""What a folder holds, read into the records a report page shows (groundstation/report/page.py).

Four kinds of folder, told apart by the file that names them:

- ``evaluation.json`` (``mpcgps evaluate``) and ``robustness.json`` (``mpcgps robustness``): one
  scene per flight, its world read from the ``world.json`` the vehicle flew
  (``tlogs/<flight>/world.json``), its path from the GCS link's ``.tlog``
  (groundstation/flighttrack.py) from the takeover recorded in ``flight_NN.json`` to the
  flight's end;
- ``metrics.jsonl`` (``mpcgps train``, docs/design.md §5): the training curves per iteration and
  one scene per iteration with its rollouts (``iter_KK/rollouts/*.npz``) in the run's
  ``world.json``;
- ``table.json`` (``mpcgps table``): the pooled cells beside the paper's, no scene.

Every figure shown is the JSON's own value, so the page and the file it came from agree.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightstack.core.errors import ConfigError
from flightstack.core.geometry import signed_distance
from flightstack.core.layout import STATE
from flightstack.core.world import World
from flightstack.core.worldfile import load_world
from groundstation.flighttrack import read_track
from groundstation.outcome import CRASH_ENDINGS

MAX_POINTS = 1200
"""Samples kept per path: a 120 s flight at the GCS link's rate thinned to about 10 Hz."""
NEAREST_SEARCH_M = 20.0
"""Obstacles farther than this from the vehicle are not looked for (the nearest is NaN)."""


@dataclass(frozen=True, eq=False)
class FlownPath:
    """One flight or rollout: where it went and how close it came to the obstacles."""

    label: str
    """'flight 3, forest seed 100003' or 'c04 s1': names the path in legends."""
    t_s: np.ndarray
    """Time (n,) since the takeover or the rollout's start, s."""
    p_ned_m: np.ndarray
    """Positions (n, 3), local NED, m."""
    v_ned_m_s: np.ndarray
    """Velocities (n, 3), local NED, m/s."""
    nearest_m: np.ndarray
    """Signed distance (n,) to the nearest obstacle, the ground left out, m (NaN: none near)."""
    ending: str
    """How it ended, in groundstation/outcome.py's words ('tree', 'reached the cap', ...)."""
    crashed: bool


@dataclass(frozen=True)
class Scene:
    """A world and the paths flown in it."""

    title: str
    world: World
    paths: tuple[FlownPath, ...]


@dataclass(frozen=True)
class Column:
    """A column of a table on the page: its heading, the record's key, its number format."""

    heading: str
    key: str
    fmt: str = "{}"


@dataclass(frozen=True)
class Report:
    """Everything one page shows, read from one folder."""

    kind: str
    """'evaluation', 'robustness', 'training run' or 'table'."""
    title: str
    source: Path
    """The JSON file the figures come from."""
    header: dict
    """Provenance shown at the top (command, commit, date) where the file records it."""
    estimates: dict[str, dict]
    """Name -> flights_estimate dict (mean, std, low, high, n) of the figures."""
    columns: tuple[Column, ...]
    rows: tuple[dict, ...]
    """One record per flight, rollout iteration or table cell, in the JSON's own values."""
    scenes: tuple[Scene, ...]
    training: tuple[dict, ...] = ()
    """metrics.jsonl's lines, for a training run."""
    links: tuple[tuple[str, str], ...] = ()
    """(text, relative path) of other reports this one leads to."""
    survival: tuple[tuple[str, dict], ...] = ()
    """A robustness sweep's survival figures (groundstation/robustness.py ``survival``): over
    all starts, then per value of each axis, as robustness.json holds them."""


FLIGHT_COLUMNS = (Column("flight", "index"), Column("world", "world"), Column("seed", "seed"),
                  Column("duration s", "duration_s", "{:.1f}"),
                  Column("progress m", "progress_m", "{:.1f}"),
                  Column("speed share", "along_task_share", "{:.0%}"),
                  Column("lowest m", "altitude_min_m", "{:.2f}"),
                  Column("highest m", "altitude_max_m", "{:.2f}"),
                  Column("ending", "ending"))
START_COLUMNS = (Column("speed m/s", "speed_m_s", "{:g}"),
                 Column("altitude m", "altitude_m", "{:g}"),
                 Column("heading deg", "heading_deg", "{:+g}"),
                 Column("vertical m/s", "vertical_m_s", "{:g}"))
TRAINING_COLUMNS = (Column("iteration", "iteration"), Column("rollouts", "rollouts"),
                    Column("crashes", "crashes"),
                    Column("task cost", "task_cost_mean", "{:.1f}"),
                    Column("KL(p||pi)", "kl_mean", "{:.3g}"),
                    Column("policy crashes", "policy_crashes"),
                    Column("policy flights", "policy_flights"))
TABLE_COLUMNS = (Column("task", "task"), Column("model error", "model_error"),
                 Column("variant", "variant"), Column("seeds", "seeds"),
                 Column("training crashes", "crashes_text"),
                 Column("paper crashes", "paper_crashes"),
                 Column("duration s, ours", "duration_text"),
                 Column("duration s, paper", "paper_duration_text"),
                 Column("ratio to paper [95 %]", "ratio_text"),
                 Column("versus paper", "versus_paper"),
                 Column("progress m", "progress_text"))


def read_folder(folder: Path) -> Report:
    """The report of an evaluation, robustness, training-run or table folder; ConfigError
    naming what is missing otherwise."""
    folder = Path(folder)
    if (folder / "evaluation.json").is_file():
        return _flights_report(folder, "evaluation")
    if (folder / "robustness.json").is_file():
        return _flights_report(folder, "robustness")
    if (folder / "table.json").is_file():
        return _table_report(folder)
    if (folder / "metrics.jsonl").is_file():
        return _run_report(folder)
    raise ConfigError(f"{folder}: no evaluation.json, robustness.json, table.json or "
                      "metrics.jsonl there: not an evaluation, robustness, table or run folder")


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: not readable as JSON ({exc})") from exc


def _header(summary: dict) -> dict:
    return {k: summary[k] for k in ("command", "commit", "date_utc") if k in summary}


def _flights_report(folder: Path, kind: str) -> Report:
    source = folder / f"{kind}.json"
    summary = _read_json(source)
    flights = summary.get("flights", [])
    scenes = tuple(_flight_scene(folder, f) for f in flights)
    survival: tuple[tuple[str, dict], ...] = ()
    if kind == "evaluation":
        estimates = {k: summary[k] for k in ("duration_s", "progress_m") if k in summary}
        columns = FLIGHT_COLUMNS
    else:
        estimates = {}
        columns = FLIGHT_COLUMNS[:1] + START_COLUMNS + FLIGHT_COLUMNS[3:]
        survival = _survival(source, summary)
    config = summary.get("config", {})
    title = (f"{kind} of {Path(config.get('policy', '?')).name} in {config.get('world', '?')}: "
             f"{len(flights)} flights")
    return Report(kind, title, source, _header(summary), estimates, columns, tuple(flights),
                  scenes, survival=survival)


def _survival(source: Path, summary: dict) -> tuple[tuple[str, dict], ...]:
    """robustness.json's survival figures, over all starts then per axis value; a file
    without them, or with a row that lacks one of the all-starts row's figures, is refused."""
    rows = [("all starts", summary.get("all"))] + [
        (f"{axis} = {value}", figures) for axis, by_value in summary.get("axes", {}).items()
        for value, figures in by_value.items()]
    wanted = set(rows[0][1]) if isinstance(rows[0][1], dict) else set()
    for name, figures in rows:
        if not wanted or not isinstance(figures, dict) or not wanted <= set(figures):
            raise ConfigError(f"{source}: no survival figures for {name!r} (a robustness "
                              "sweep's file has them for all starts and each axis value)")
    return tuple(rows)


def _flight_scene(folder: Path, flight: dict) -> Scene:
    """The flight's world and path; ConfigError naming the file that is missing or wrong."""
    tlog = folder / flight["tlog"] if flight.get("tlog") else None
    world_path = (tlog.parent if tlog else folder / "tlogs") / "world.json"
    if tlog is None:
        raise ConfigError(f"{folder}: flight {flight['index']} has no tlog recorded")
    world = load_world(world_path)
    record = _read_json(folder / f"flight_{flight['index']:02d}.json")
    track = read_track(tlog, int(record["takeover_usec"])).until(flight["duration_s"])
    label = f"flight {flight['index']}, {flight['world']} seed {flight['seed']}"
    path = flown_path(label, world, track.t_s, track.p_ned_m, track.v_ned_m_s,
                      flight["ending"], flight["ending"] in CRASH_ENDINGS)
    return Scene(label, world, (path,))


def flown_path(label: str, world: World, t_s: np.ndarray, p_ned_m: np.ndarray,
               v_ned_m_s: np.ndarray, ending: str, crashed: bool) -> FlownPath:
    """A FlownPath thinned to MAX_POINTS (its last sample kept: where it ended), with the
    distance to the nearest obstacle at each sample."""
    keep = np.unique(np.r_[np.linspace(0, len(t_s) - 1, min(len(t_s), MAX_POINTS))
                           .astype(int), len(t_s) - 1]) if len(t_s) else np.arange(0)
    p = np.asarray(p_ned_m, dtype=np.float64)[keep]
    return FlownPath(label, np.asarray(t_s, dtype=np.float64)[keep], p,
                     np.asarray(v_ned_m_s, dtype=np.float64)[keep], nearest_obstacle_m(world, p),
                     ending, crashed)


def nearest_obstacle_m(world: World, p_ned_m: np.ndarray) -> np.ndarray:
    """Signed distance (n,) from each point to the nearest cylinder, wall or ceiling within
    NEAREST_SEARCH_M (flightstack/core/geometry.py; the ground left out: altitude has its own
    panel); NaN where none is that near."""
    out = np.full(len(p_ned_m), math.nan)
    for i, point in enumerate(p_ned_m):
        cylinders, walls = world.obstacles_near(point[0], point[1], NEAREST_SEARCH_M)
        d = signed_distance(np.ascontiguousarray(point), cylinders, walls, world.ceiling_m,
                            False)
        out[i] = d if d <= NEAREST_SEARCH_M else math.nan
    return out


def _run_report(folder: Path) -> Report:
    from groundstation.rollout import Rollout

    source = folder / "metrics.jsonl"
    try:
        metrics = tuple(json.loads(line) for line in source.read_text().splitlines()
                        if line.strip())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{source}: not readable as JSON lines ({exc})") from exc
    world = load_world(folder / "world.json")
    scenes = []
    for iteration in sorted(folder.glob("iter_*/rollouts")):
        paths = []
        for npz in sorted(iteration.glob("*.npz")):
            r = Rollout.load(npz)
            ending = "crash" if r.crashed else "end of rollout"
            paths.append(flown_path(npz.stem, world, r.t - r.t[0], r.x[:, STATE.p_ned],
                                    r.x[:, STATE.v_ned], ending, bool(r.crashed)))
        scenes.append(Scene(f"{iteration.parent.name}: {len(paths)} rollouts", world,
                            tuple(paths)))
    links = tuple((f"evaluation in {p.parent.name}/", f"{p.parent.name}/report.html")
                  for p in sorted(folder.glob("*/evaluation.json")))
    return Report("training run", f"training run {folder.name}: {len(metrics)} iterations",
                  source, {}, {}, TRAINING_COLUMNS, metrics, tuple(scenes), metrics, links)


def _table_report(folder: Path) -> Report:
    source = folder / "table.json"
    table = _read_json(source)
    rows = tuple(table.get("groups", ()))
    links = tuple((f"{c['name']} test flights", f"{c['folder']}/evaluation/report.html")
                  for c in table.get("cells", ())
                  if (folder / c["folder"] / "evaluation" / "evaluation.json").is_file())
    title = f"Table 1, reproduced: {len(rows)} cells from {len(table.get('cells', ()))} runs"
    return Report("table", title, source, _header(table), {}, TABLE_COLUMNS, rows, (),
                  links=links)

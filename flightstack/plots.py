"""Plots as PNG files: training progress per iteration, top-down views of flights, and one
test flight's path, altitude and speed. Each says what is better where it can, and its legends
name every mark.

Figures are drawn on matplotlib's Agg canvas directly (no pyplot, no display, no global
backend switch), so plotting works headless and from any thread. Files are written through a
temporary name and renamed, so a run folder never holds a half-written PNG.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from numbers import Real
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PatchCollection
from matplotlib.figure import Figure
from matplotlib.legend_handler import HandlerTuple
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Polygon
from matplotlib.ticker import MaxNLocator

from flightstack.core.files import atomic_write
from flightstack.core.geometry import wall_footprint_en
from flightstack.core.world import World

MARGIN_M = 2.0
"""Space shown around the flight paths in a top-down view."""
EMPTY_VIEW_M = 5.0
"""Half-size of the view around the world's start when there are no paths."""
DPI = 120
"""Resolution of the PNG files."""
MAP_HEIGHT_IN = 6.0
"""Height of a top-down map's figure row."""
MAP_WIDTH_IN = (2.0, 9.0)
"""Narrowest and widest map: a map's width follows its shape (equal scale) within these."""
LEGEND_W_IN = 2.2
"""Room for the legend beside a top-down map."""
FLIGHT_MAP_MIN_W_IN = 2.8
"""Narrowest map column of a test flight's figure: as wide as its legend above the map."""
TIME_PANELS_W_IN = 7.5
"""Width of a test flight's altitude and speed panels, legends included."""
PATH_SWATCHES = 6
"""Paths whose colours the legend's path entry shows side by side."""
CRASH_ZORDER = 10
"""Above every other artist, legends (zorder 5) included: a crash is never hidden."""
CYLINDER_STYLE = {"facecolor": "0.6", "edgecolor": "0.2"}
"""How cylinders (trees, pillars) are drawn, on the map and in its legend."""
WALL_STYLE = {"facecolor": "0.4", "edgecolor": "0.2", "linewidth": 1.5}
"""How walls are drawn, on the map and in its legend."""


def plot_progress(metrics: Sequence[dict], path: str | Path) -> Path:
    """Training progress per iteration as a PNG (``progress_figure``); returns its path."""
    return _save(progress_figure(metrics), path)


def progress_figure(metrics: Sequence[dict]) -> Figure:
    """Mean task cost (lower is better), KL(p‖π) between the MPC's trajectories and the
    policy (docs/algorithm.md; the metrics' ``kl_mean``) and crashes per iteration, on one
    integer iteration axis; crashes as whole counts.

    Each row of ``metrics`` (metrics.jsonl) may lack any key: a row without ``iteration`` is
    placed at its index, and a value that is missing, None or not finite is left out of its
    panel. A panel without values says so; a crash panel whose counts are all 0 says "no
    crashes" on a 0..1 axis rather than a range about 0.
    """
    iterations = [row.get("iteration", i) for i, row in enumerate(metrics)]
    fig = Figure(figsize=(7.0, 7.5), layout="constrained")
    cost_ax, kl_ax, crash_ax = fig.subplots(3, 1, sharex=True)
    x, y = _series(iterations, metrics, "task_cost_mean")
    cost_ax.plot(x, y, marker="o", label="mean task cost of the iteration's rollouts")
    _label(cost_ax, "task cost (lower is better)", bool(x))
    x, y = _series(iterations, metrics, "kl_mean")
    kl_ax.plot(x, y, marker="o", color="tab:purple",
               label="mean KL(p‖π): trajectories vs the policy")
    _label(kl_ax, "KL(p‖π) (lower is better)", bool(x))
    x, y = _series(iterations, metrics, "crashes")
    crash_ax.bar(x, y, color="tab:red", label="rollouts that crashed")
    _label(crash_ax, "crashes (count)", bool(x))
    if x and not any(y):
        crash_ax.text(0.5, 0.5, "no crashes", transform=crash_ax.transAxes, ha="center")
    crash_ax.set_ylim(0, max([1.0, *y]) * 1.1)
    crash_ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    crash_ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    crash_ax.set_xlabel("iteration")
    fig.suptitle("training progress")
    return fig


def _label(ax, what: str, has_data: bool) -> None:
    """Axis label, grid and legend of a progress panel; a note in place of an empty one."""
    ax.set_ylabel(what)
    ax.grid(alpha=0.3)
    if has_data:
        ax.legend(loc="upper right", fontsize="small")
    else:
        ax.text(0.5, 0.5, f"no {what.split(' (')[0]} yet", transform=ax.transAxes,
                ha="center")


def _series(iterations: list, metrics: Sequence[dict], key: str) -> tuple[list, list]:
    """(iterations, values) of the rows whose ``key`` holds a finite number."""
    points = [(i, float(row[key])) for i, row in zip(iterations, metrics, strict=True)
              if isinstance(row.get(key), Real) and math.isfinite(row[key])]
    return [p[0] for p in points], [p[1] for p in points]


def plot_top_down(world: World, paths: Sequence[np.ndarray], path: str | Path,
                  title: str = "", crashed: Sequence[bool] | None = None,
                  path_label: str = "flight") -> Path:
    """Flight paths from above as a PNG (``top_down_figure``); returns its path."""
    return _save(top_down_figure(world, paths, title, crashed, path_label), path)


def top_down_figure(world: World, paths: Sequence[np.ndarray], title: str = "",
                    crashed: Sequence[bool] | None = None,
                    path_label: str = "flight") -> Figure:
    """Flight paths seen from above (east right, north up) among the obstacles near them.

    ``paths`` are (n, 3) local NED positions (``PolicyFlight.positions``), each in its own
    colour; each starts with a dot, and a crashed one (``crashed[i]``) ends with a red x drawn
    above everything else. Cylinders are drawn as circles, walls as their footprint (segment
    and thickness, as ``World.walls`` stores them). ``path_label`` names what a path is
    ("training rollout", "policy flight") in the legend, which stands beside the map so that it
    covers no mark; the figure is as wide as the map's shape needs.
    """
    paths = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in paths]
    crashed = [False] * len(paths) if crashed is None else list(crashed)
    if len(crashed) != len(paths):
        raise ValueError(f"{len(crashed)} crash flags for {len(paths)} paths")
    north_lim, east_lim = _view(world, paths)
    fig = Figure(figsize=(_map_width_in(north_lim, east_lim) + LEGEND_W_IN + 1.0,
                          MAP_HEIGHT_IN + 1.0), layout="constrained")
    ax = fig.subplots()
    lines, crashes = [], []
    for p, hit in zip(paths, crashed, strict=True):
        line, = ax.plot(p[:, 1], p[:, 0], linewidth=1.2)
        lines.append(line)
        ax.plot(p[0, 1], p[0, 0], "o", color=line.get_color(), markersize=3)
        if hit:
            crashes.append(_crash_mark(ax, p[-1, 1], p[-1, 0]))
    marks = []
    if lines:
        marks = [(tuple(lines[:PATH_SWATCHES]), _path_text(path_label, len(lines))),
                 (Line2D([], [], linestyle="none", marker="o", color="0.35", markersize=4),
                  "start (in the path's colour)")]
    marks += [(crashes[0], "crash")] if crashes else []
    ax.set_title(title or f"{world.name}: {len(paths)} flights, {sum(crashed)} crashed")
    _fill_map(fig, ax, world, north_lim, east_lim, marks)
    return fig


def plot_flight(world: World, t_s: np.ndarray, p_ned_m: np.ndarray, v_ned_m_s: np.ndarray,
                path: str | Path, title: str, crashed: bool) -> Path:
    """One test flight as a PNG (``flight_figure``); returns its path."""
    return _save(flight_figure(world, t_s, p_ned_m, v_ned_m_s, title, crashed), path)


def flight_figure(world: World, t_s: np.ndarray, p_ned_m: np.ndarray, v_ned_m_s: np.ndarray,
                  title: str, crashed: bool) -> Figure:
    """One test flight: top-down path (left), altitude and speeds against time (right).

    t_s (n,) is time since takeover, p_ned_m and v_ned_m_s (n, 3) local NED (the GCS link's
    LOCAL_POSITION_NED). The title should say how the flight ended; the legends, outside the
    panels (above the map, right of the others) so that they cover no mark, say what each
    line is. A flight that sinks shows it in the altitude panel at once, one that meets a tree
    or a wall ends with the red x beside it (on the map and on the altitude line), drawn above
    everything else. The map's column is as wide as the map's shape needs, and the map fills
    it, so that no empty band stands between the panels.
    """
    t_s = np.asarray(t_s, dtype=np.float64).reshape(-1)
    p = np.asarray(p_ned_m, dtype=np.float64).reshape(-1, 3)
    v = np.asarray(v_ned_m_s, dtype=np.float64).reshape(-1, 3)
    north_lim, east_lim = _view(world, [p] if len(p) else [])
    map_w_in = max(_map_width_in(north_lim, east_lim), FLIGHT_MAP_MIN_W_IN)
    fig = Figure(figsize=(map_w_in + TIME_PANELS_W_IN, MAP_HEIGHT_IN + 1.0),
                 layout="constrained")
    grid = fig.add_gridspec(2, 2, width_ratios=(map_w_in, TIME_PANELS_W_IN))
    top = fig.add_subplot(grid[:, 0])
    height_ax = fig.add_subplot(grid[0, 1])
    speed_ax = fig.add_subplot(grid[1, 1], sharex=height_ax)
    if len(p):
        top.plot(p[:, 1], p[:, 0], color="tab:blue", linewidth=1.2, label="path")
        top.plot(p[0, 1], p[0, 0], "o", color="tab:blue", markersize=4, label="takeover")
        if crashed:
            _crash_mark(top, p[-1, 1], p[-1, 0])
    height_ax.plot(t_s, -p[:, 2], color="tab:green", label="altitude above ground")
    height_ax.axhline(0.0, color="0.3", linewidth=1.0, label="ground")
    if crashed and len(p):
        _crash_mark(height_ax, t_s[-1], -p[-1, 2])
    height_ax.set_ylabel("altitude (m)")
    height_ax.set_ylim(bottom=min(-0.1, float(np.min(-p[:, 2], initial=0.0))))
    _legend_outside(height_ax)
    height_ax.grid(alpha=0.3)
    speed_ax.plot(t_s, np.hypot(v[:, 0], v[:, 1]), color="tab:blue",
                  label="horizontal speed")
    speed_ax.plot(t_s, v[:, 2], color="tab:orange", label="vertical velocity\n(down +)")
    speed_ax.axhline(0.0, color="0.3", linewidth=1.0, label="0 m/s")
    speed_ax.set_xlabel("time since takeover (s)")
    speed_ax.set_ylabel("m/s")
    _legend_outside(speed_ax)
    speed_ax.grid(alpha=0.3)
    fig.suptitle(title)
    _fill_map(fig, top, world, north_lim, east_lim,
              list(zip(*top.get_legend_handles_labels(), strict=True)), legend_above=True)
    return fig


def _map_width_in(north_lim: tuple, east_lim: tuple) -> float:
    """Width of a map MAP_HEIGHT_IN tall at equal scale, within MAP_WIDTH_IN."""
    aspect = (east_lim[1] - east_lim[0]) / max(north_lim[1] - north_lim[0], 1e-9)
    return float(np.clip(MAP_HEIGHT_IN * aspect, *MAP_WIDTH_IN))


def _fill_map(fig: Figure, ax, world: World, north_lim: tuple, east_lim: tuple,
              marks: list[tuple], legend_above: bool = False) -> None:
    """Finish a top-down map: at equal scale, filling the box the figure's layout gives it (the
    view grows along one axis, never shrinks, so no blank band stands beside the map), with
    the obstacles of the view it ends with and a legend of ``marks`` (handle, label) and the
    obstacle kinds beside it (or above it).

    The box is known only once laid out, and the view changes the tick labels and so the box
    a little: hence a few layout passes, each view computed from the one asked for."""
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.grid(alpha=0.3)
    view = (north_lim, east_lim)
    for last in (False, False, False, True):
        ax.set_xlim(*view[1])
        ax.set_ylim(*view[0])
        for collection in list(ax.collections):
            collection.remove()
        kinds = draw_obstacles(ax, world, *view)
        _legend_outside(ax, marks + [(h, h.get_label()) for h in kinds], legend_above)
        if not last:
            fig.draw_without_rendering()
            view = _equal_scale_view(fig, ax, north_lim, east_lim)


def _equal_scale_view(fig: Figure, ax, north_lim: tuple, east_lim: tuple) -> tuple[tuple, tuple]:
    """(north, east) limits holding the given ones at one scale (m per inch) on both axes of
    the laid-out ``ax``: the tighter axis keeps its range, the other grows about its centre."""
    box = ax.get_position()
    width_in, height_in = box.width * fig.get_figwidth(), box.height * fig.get_figheight()
    m_per_in = max((east_lim[1] - east_lim[0]) / width_in,
                   (north_lim[1] - north_lim[0]) / height_in)
    centre_n, centre_e = 0.5 * sum(north_lim), 0.5 * sum(east_lim)
    half_n, half_e = 0.5 * m_per_in * height_in, 0.5 * m_per_in * width_in
    return (centre_n - half_n, centre_n + half_n), (centre_e - half_e, centre_e + half_e)


def _crash_mark(ax, x: float, y: float):
    """The red x where a flight crashed, drawn above every other artist (legends too)."""
    mark, = ax.plot(x, y, "x", color="red", markersize=10, markeredgewidth=2.5,
                    zorder=CRASH_ZORDER, clip_on=False, label="crash")
    return mark


def _path_text(path_label: str, count: int) -> str:
    """The paths' legend entry: '12 training rollouts, told apart by colour'."""
    plural = "" if count == 1 else "s"
    return f"{count} {path_label}{plural}" + (", told apart by colour" if count > 1 else "")


def _legend_outside(ax, entries: list[tuple] | None = None, above: bool = False) -> None:
    """The axes' legend of (handle, label) ``entries`` (default: its labelled artists) outside
    it, where it can cover no mark: beside it on the right, or ``above`` it. A tuple handle
    shows its lines' colours side by side."""
    if entries is None:
        entries = list(zip(*ax.get_legend_handles_labels(), strict=True))
    if entries:
        handles, labels = zip(*entries, strict=True)
        ax.legend(handles, labels, loc="lower left" if above else "upper left",
                  bbox_to_anchor=(0.0, 1.02) if above else (1.02, 1.0), borderaxespad=0.0,
                  fontsize="small", handler_map={tuple: HandlerTuple(ndivide=None, pad=0.0)})


def _view(world: World, paths: list[np.ndarray]) -> tuple[tuple, tuple]:
    """(north limits, east limits) of the paths plus MARGIN_M, or around the world's start."""
    if not paths:
        n, e = world.start.north_m, world.start.east_m
        return (n - EMPTY_VIEW_M, n + EMPTY_VIEW_M), (e - EMPTY_VIEW_M, e + EMPTY_VIEW_M)
    points = np.concatenate(paths)
    low = points[:, :2].min(axis=0) - MARGIN_M
    high = points[:, :2].max(axis=0) + MARGIN_M
    # At least a third as wide as long, so that a long straight flight shows its surroundings.
    half = max(high[1] - low[1], (high[0] - low[0]) / 3.0) / 2.0
    middle = (low[1] + high[1]) / 2.0
    return (low[0], high[0]), (middle - half, middle + half)


def draw_obstacles(ax, world: World, north_lim: tuple, east_lim: tuple) -> list[Patch]:
    """Cylinders and walls of ``world.obstacles_near`` the view's centre, covering the view;
    returns a legend entry for each kind drawn."""
    centre_n, centre_e = 0.5 * sum(north_lim), 0.5 * sum(east_lim)
    radius_m = 0.5 * math.hypot(north_lim[1] - north_lim[0], east_lim[1] - east_lim[0])
    cylinders, walls = world.obstacles_near(centre_n, centre_e, radius_m)
    # One collection per kind: a forest view holds hundreds of trees, and an artist each
    # takes seconds to draw.
    ax.add_collection(PatchCollection(
        [Circle((east_m, north_m), r_m) for north_m, east_m, r_m, _height_m in cylinders],
        **CYLINDER_STYLE), autolim=False)
    ax.add_collection(PatchCollection(
        [Polygon(wall_footprint_en(from_n, from_e, to_n, to_e, thickness_m), closed=True)
         for from_n, from_e, to_n, to_e, _height_m, thickness_m in walls],
        **WALL_STYLE), autolim=False)
    entries = []
    if len(cylinders):
        entries.append(Patch(**CYLINDER_STYLE, label="tree or pillar (cylinder)"))
    if len(walls):
        entries.append(Patch(**WALL_STYLE, label="wall"))
    return entries


def _save(fig: Figure, path: str | Path) -> Path:
    """Render to PNG at ``path`` (parents created), written whole or not at all."""
    FigureCanvasAgg(fig)
    return atomic_write(Path(path), lambda f: fig.savefig(f, format="png", dpi=DPI))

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
from matplotlib.patches import Circle, Polygon
from matplotlib.ticker import MaxNLocator

from flightstack.core.files import atomic_write
from flightstack.core.world import World

MARGIN_M = 2.0
"""Space shown around the flight paths in a top-down view."""
EMPTY_VIEW_M = 5.0
"""Half-size of the view around the world's start when there are no paths."""
DPI = 120
"""Resolution of the PNG files."""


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
                  title: str = "", crashed: Sequence[bool] | None = None) -> Path:
    """Flight paths seen from above (east right, north up) among the obstacles near them.

    ``paths`` are (n, 3) local NED positions (``PolicyFlight.positions``); each starts with a
    dot, and a crashed one (``crashed[i]``) ends with an x. Cylinders are drawn as circles,
    walls as their footprint (segment and thickness, as ``World.walls`` stores them).
    Returns the PNG's path.
    """
    paths = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in paths]
    crashed = [False] * len(paths) if crashed is None else list(crashed)
    if len(crashed) != len(paths):
        raise ValueError(f"{len(crashed)} crash flags for {len(paths)} paths")
    north_lim, east_lim = _view(world, paths)
    fig = Figure(figsize=(7.0, 7.0), layout="constrained")
    ax = fig.subplots()
    draw_obstacles(ax, world, north_lim, east_lim)
    for i, (p, hit) in enumerate(zip(paths, crashed, strict=True)):
        line, = ax.plot(p[:, 1], p[:, 0], linewidth=1.2)
        ax.plot(p[0, 1], p[0, 0], "o", color=line.get_color(), markersize=3,
                label="start" if i == 0 else None)
        if hit:
            ax.plot(p[-1, 1], p[-1, 0], "x", color="red", markersize=9, markeredgewidth=2,
                    label="crash" if not any(crashed[:i]) else None)
    ax.set_xlim(*east_lim)
    ax.set_ylim(*north_lim)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.grid(alpha=0.3)
    if paths:
        ax.legend(loc="upper right")
    ax.set_title(title or f"{world.name}: {len(paths)} flights, {sum(crashed)} crashed")
    return _save(fig, path)


def plot_flight(world: World, t_s: np.ndarray, p_ned_m: np.ndarray, v_ned_m_s: np.ndarray,
                path: str | Path, title: str, crashed: bool) -> Path:
    """One test flight: top-down path (left), altitude and speeds against time (right).

    t_s (n,) is time since takeover, p_ned_m and v_ned_m_s (n, 3) local NED (the GCS link's
    LOCAL_POSITION_NED). The title should say how the flight ended; the legends say what
    each line is. A flight that sinks shows it in the altitude panel at once, one that meets
    a tree or a wall ends with the red x beside it. Returns the PNG's path.
    """
    t_s = np.asarray(t_s, dtype=np.float64).reshape(-1)
    p = np.asarray(p_ned_m, dtype=np.float64).reshape(-1, 3)
    v = np.asarray(v_ned_m_s, dtype=np.float64).reshape(-1, 3)
    fig = Figure(figsize=(12.0, 7.0), layout="constrained")
    grid = fig.add_gridspec(2, 2, width_ratios=(1.0, 1.3))
    top = fig.add_subplot(grid[:, 0])
    height_ax = fig.add_subplot(grid[0, 1])
    speed_ax = fig.add_subplot(grid[1, 1], sharex=height_ax)
    north_lim, east_lim = _view(world, [p] if len(p) else [])
    draw_obstacles(top, world, north_lim, east_lim)
    if len(p):
        top.plot(p[:, 1], p[:, 0], color="tab:blue", linewidth=1.2, label="path")
        top.plot(p[0, 1], p[0, 0], "o", color="tab:blue", markersize=4, label="takeover")
        if crashed:
            top.plot(p[-1, 1], p[-1, 0], "x", color="red", markersize=10, markeredgewidth=2,
                     label="crash")
        top.legend(loc="upper right")
    top.set_xlim(*east_lim)
    top.set_ylim(*north_lim)
    top.set_aspect("equal")
    top.set_xlabel("east (m)")
    top.set_ylabel("north (m)")
    top.grid(alpha=0.3)
    height_ax.plot(t_s, -p[:, 2], color="tab:green", label="altitude above ground")
    height_ax.axhline(0.0, color="0.3", linewidth=1.0, label="ground")
    height_ax.set_ylabel("altitude (m)")
    height_ax.set_ylim(bottom=min(-0.1, float(np.min(-p[:, 2], initial=0.0))))
    height_ax.legend(loc="best")
    height_ax.grid(alpha=0.3)
    speed_ax.plot(t_s, np.hypot(v[:, 0], v[:, 1]), color="tab:blue",
                  label="horizontal speed")
    speed_ax.plot(t_s, v[:, 2], color="tab:orange", label="vertical velocity (down +)")
    speed_ax.axhline(0.0, color="0.3", linewidth=1.0)
    speed_ax.set_xlabel("time since takeover (s)")
    speed_ax.set_ylabel("m/s")
    speed_ax.legend(loc="best")
    speed_ax.grid(alpha=0.3)
    fig.suptitle(title)
    return _save(fig, path)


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


def draw_obstacles(ax, world: World, north_lim: tuple, east_lim: tuple) -> None:
    """Cylinders and walls of ``world.obstacles_near`` the view's centre, covering the view."""
    centre_n, centre_e = 0.5 * sum(north_lim), 0.5 * sum(east_lim)
    radius_m = 0.5 * math.hypot(north_lim[1] - north_lim[0], east_lim[1] - east_lim[0])
    cylinders, walls = world.obstacles_near(centre_n, centre_e, radius_m)
    # One collection per kind: a forest view holds hundreds of trees, and an artist each
    # takes seconds to draw.
    ax.add_collection(PatchCollection(
        [Circle((east_m, north_m), r_m) for north_m, east_m, r_m, _height_m in cylinders],
        facecolor="0.6", edgecolor="0.2"))
    ax.add_collection(PatchCollection(
        [Polygon(_wall_footprint_en(from_n, from_e, to_n, to_e, thickness_m), closed=True)
         for from_n, from_e, to_n, to_e, _height_m, thickness_m in walls],
        facecolor="0.4", edgecolor="0.2", linewidth=1.5))


def _wall_footprint_en(from_n: float, from_e: float, to_n: float, to_e: float,
                       thickness_m: float) -> np.ndarray:
    """The wall's rectangle (4, 2) in (east, north): the segment widened by the thickness."""
    start = np.array([from_e, from_n])
    end = np.array([to_e, to_n])
    along = (end - start) / max(float(np.linalg.norm(end - start)), 1e-9)
    side = 0.5 * thickness_m * np.array([-along[1], along[0]])
    return np.array([start + side, end + side, end - side, start - side])


def _save(fig: Figure, path: str | Path) -> Path:
    """Render to PNG at ``path`` (parents created), written whole or not at all."""
    FigureCanvasAgg(fig)
    return atomic_write(Path(path), lambda f: fig.savefig(f, format="png", dpi=DPI))

"""The report page's plotly figures, from groundstation/report/sources.py's records.

Shown in east, north and altitude (x, y, z of the 3-D view, so the ground is flat and up is up);
the records stay in local NED. Every mark has a legend entry or a label on it: the obstacles,
each path, where it started, where it ended and how (the ending's name written at the spot).
"""

from __future__ import annotations

import math

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from flightstack.core.geometry import wall_footprint_en
from groundstation.report.sources import FlownPath, Scene

PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf",
           "#bcbd22", "#7f7f7f")
"""Path colours (plotly's default order, red left out: red is a crash)."""
CRASH_COLOR = "#d62728"
CYLINDER_SIDES = 14
"""Sides of the polygon a cylinder is drawn as."""
OBSTACLE_MARGIN_M = 6.0
"""Obstacles this near a path are drawn."""


def path_color(i: int) -> str:
    """The colour of the scene's path i, the same in the 3-D view and the time panels."""
    return PALETTE[i % len(PALETTE)]


def scene_figure(scene: Scene) -> go.Figure:
    """The world's obstacles near the paths and every path in 3-D; the ending named at the
    spot for a scene of one flight, and for every crash (a scene of many rollouts would
    otherwise be written over with 'end of rollout')."""
    fig = go.Figure()
    cylinders, walls = _obstacles_near_paths(scene)
    if len(cylinders):
        fig.add_trace(_cylinders_mesh(cylinders))
    if len(walls):
        fig.add_trace(_walls_mesh(walls))
    named = len(scene.paths) == 1
    for i, path in enumerate(scene.paths):
        if len(path.t_s) == 0:
            continue
        east, north, up = path.p_ned_m[:, 1], path.p_ned_m[:, 0], -path.p_ned_m[:, 2]
        color = path_color(i)
        fig.add_trace(go.Scatter3d(
            x=east, y=north, z=up, mode="lines", line={"color": color, "width": 5},
            name=path.label, legendgroup=path.label,
            customdata=np.c_[path.t_s, np.hypot(path.v_ned_m_s[:, 0], path.v_ned_m_s[:, 1])],
            hovertemplate=("t %{customdata[0]:.1f} s<br>east %{x:.1f} m, north %{y:.1f} m<br>"
                           "altitude %{z:.2f} m, speed %{customdata[1]:.2f} m/s"
                           f"<extra>{path.label}</extra>")))
        fig.add_trace(go.Scatter3d(
            x=east[-1:], y=north[-1:], z=up[-1:], mode="markers+text",
            marker={"size": 7 if path.crashed else 5, "symbol": "x" if path.crashed else "circle",
                    "color": CRASH_COLOR if path.crashed else color},
            text=[path.ending if named or path.crashed else ""], textposition="top center",
            name=f"end: {path.ending}",
            legendgroup=path.label, showlegend=False,
            hovertemplate=f"{path.label}: {path.ending} at t %{{customdata:.1f}} s<extra></extra>",
            customdata=path.t_s[-1:]))
    start = [p.p_ned_m[0] for p in scene.paths if len(p.t_s)]
    if start:
        s = np.array(start)
        fig.add_trace(go.Scatter3d(x=s[:, 1], y=s[:, 0], z=-s[:, 2], mode="markers",
                                   marker={"size": 4, "color": "black", "symbol": "diamond"},
                                   name="start", hovertemplate="start<extra></extra>"))
    fig.update_layout(
        scene={"xaxis_title": "east m", "yaxis_title": "north m", "zaxis_title": "altitude m",
               "aspectmode": "manual", "aspectratio": _aspect(scene),
               "camera": {"eye": {"x": 0.95, "y": -0.85, "z": 0.5}}},
        margin={"l": 0, "r": 0, "t": 30, "b": 0}, height=620, title=scene.title,
        legend={"orientation": "h", "y": -0.02})
    return fig


def timeline_figure(scene: Scene) -> go.Figure:
    """Altitude, speed over the ground and the nearest obstacle against time, per path."""
    fig = make_subplots(rows=3, cols=1, shared_xaxes=True, vertical_spacing=0.06,
                        subplot_titles=("altitude", "speed over the ground",
                                        "nearest obstacle surface, from the vehicle's centre"))
    for i, path in enumerate(scene.paths):
        color = path_color(i)
        speed = np.hypot(path.v_ned_m_s[:, 0], path.v_ned_m_s[:, 1])
        for row, values in enumerate((-path.p_ned_m[:, 2], speed, path.nearest_m), start=1):
            fig.add_trace(go.Scatter(x=path.t_s, y=values, mode="lines", name=path.label,
                                     legendgroup=path.label, showlegend=row == 1,
                                     line={"color": color, "width": 1.5}), row=row, col=1)
        _ending_marks(fig, path, (-path.p_ned_m[:, 2], speed, path.nearest_m))
    fig.update_yaxes(title_text="m", row=1, col=1)
    fig.update_yaxes(title_text="m/s", row=2, col=1)
    fig.update_yaxes(title_text="m", row=3, col=1, rangemode="tozero")
    fig.update_xaxes(title_text="time since takeover, s", row=3, col=1)
    fig.update_layout(height=620, margin={"l": 60, "r": 20, "t": 40, "b": 40},
                      legend={"orientation": "h", "y": -0.12}, hovermode="x unified")
    return fig


def _ending_marks(fig: go.Figure, path: FlownPath, panels: tuple) -> None:
    """The ending at the last sample of each panel, red x for a crash."""
    if len(path.t_s) == 0:
        return
    for row, values in enumerate(panels, start=1):
        fig.add_trace(go.Scatter(
            x=path.t_s[-1:], y=values[-1:], mode="markers", legendgroup=path.label,
            showlegend=False, name=f"end: {path.ending}",
            marker={"symbol": "x" if path.crashed else "circle", "size": 9,
                    "color": CRASH_COLOR if path.crashed else "black"},
            hovertemplate=f"{path.label}: {path.ending}<extra></extra>"), row=row, col=1)


def training_figure(metrics: tuple[dict, ...]) -> go.Figure:
    """Task cost and KL(p||pi) per iteration (lower is better) and crashes as counts."""
    it = [m["iteration"] for m in metrics]
    fig = make_subplots(rows=1, cols=3, horizontal_spacing=0.08,
                        subplot_titles=("task cost (lower is better)",
                                        "KL(p || pi), mean over conditions (lower is better)",
                                        "crashes"))
    fig.add_trace(go.Scatter(x=it, y=[m.get("task_cost_mean") for m in metrics],
                             mode="lines+markers", name="task cost of the rollouts"), 1, 1)
    fig.add_trace(go.Scatter(x=it, y=[m.get("kl_mean") for m in metrics], mode="lines+markers",
                             name="KL(p || pi)"), 1, 2)
    fig.add_trace(go.Bar(x=it, y=[m.get("crashes", 0) for m in metrics],
                         name="training rollouts crashed"), 1, 3)
    fig.add_trace(go.Bar(x=it, y=[m.get("policy_crashes", 0) for m in metrics],
                         name="policy flights crashed"), 1, 3)
    fig.update_xaxes(title_text="iteration", dtick=1, tick0=1)
    fig.update_yaxes(title_text="count", rangemode="tozero", dtick=1, row=1, col=3)
    fig.update_layout(height=380, margin={"l": 50, "r": 20, "t": 50, "b": 40},
                      legend={"orientation": "h", "y": -0.25}, barmode="group")
    return fig


def table_figure(rows: tuple[dict, ...]) -> go.Figure:
    """Each cell's mean test-flight duration with its 95 % interval, beside the paper's mean
    ± std."""
    names = [f"{r['task']} / {r['model_error']} / {r['variant']}" for r in rows]
    ours = [r.get("duration_s") for r in rows]
    fig = go.Figure()
    fig.add_trace(go.Scatter(
        x=names, y=[o["mean"] if o else None for o in ours], mode="markers",
        marker={"size": 10}, name="ours: mean, 95 % interval",
        error_y={"type": "data", "symmetric": False,
                 "array": [o["high"] - o["mean"] if o else None for o in ours],
                 "arrayminus": [o["mean"] - o["low"] if o else None for o in ours]}))
    paper = [r.get("paper") or {} for r in rows]
    fig.add_trace(go.Scatter(
        x=names, y=[p.get("duration_mean_s") for p in paper], mode="markers",
        marker={"size": 10, "symbol": "diamond-open", "color": "black"},
        name="paper: mean ± std of its flights",
        error_y={"type": "data", "array": [p.get("duration_std_s") for p in paper]}))
    fig.update_yaxes(title_text="test-flight duration, s", rangemode="tozero")
    fig.update_layout(height=440, margin={"l": 60, "r": 20, "t": 30, "b": 120},
                      legend={"orientation": "h", "y": 1.08})
    return fig


def _obstacles_near_paths(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Cylinders (n, 4) and walls (m, 6) within OBSTACLE_MARGIN_M of a path (of the start
    when there is none), each once."""
    world = scene.world
    points = [p.p_ned_m[:, :2] for p in scene.paths if len(p.t_s)]
    points = (np.concatenate(points) if points
              else np.array([[world.start.north_m, world.start.east_m]]))
    cylinders, walls = {}, {}
    last = None
    for north, east in points:
        if last is not None and math.hypot(north - last[0], east - last[1]) < 1.0:
            continue
        last = (north, east)
        near_c, near_w = world.obstacles_near(north, east, OBSTACLE_MARGIN_M)
        for c in near_c:
            cylinders.setdefault(tuple(np.round(c, 3)), c)
        for w in near_w:
            walls.setdefault(tuple(np.round(w, 3)), w)
    return (np.array(list(cylinders.values())).reshape(-1, 4),
            np.array(list(walls.values())).reshape(-1, 6))


def _cylinders_mesh(cylinders: np.ndarray) -> go.Mesh3d:
    """Every cylinder as one mesh: sides and top of a CYLINDER_SIDES-gon prism each."""
    k = CYLINDER_SIDES
    angle = 2 * np.pi * np.arange(k) / k
    xs, ys, zs, faces = [], [], [], []
    for index, (north, east, radius, height) in enumerate(cylinders):
        base = index * (2 * k + 1)
        ring_e, ring_n = east + radius * np.cos(angle), north + radius * np.sin(angle)
        xs += [*ring_e, *ring_e, east]
        ys += [*ring_n, *ring_n, north]
        zs += [0.0] * k + [height] * k + [height]
        for j in range(k):
            a, b = base + j, base + (j + 1) % k
            faces += [(a, b, b + k), (a, b + k, a + k), (a + k, b + k, base + 2 * k)]
    return _mesh(xs, ys, zs, faces, "#8a8a8a", f"obstacles near the path ({len(cylinders)})")


def _walls_mesh(walls: np.ndarray) -> go.Mesh3d:
    """Every wall as one mesh of boxes."""
    xs, ys, zs, faces = [], [], [], []
    box = ((0, 1, 2), (0, 2, 3), (4, 5, 6), (4, 6, 7), (0, 1, 5), (0, 5, 4),
           (1, 2, 6), (1, 6, 5), (2, 3, 7), (2, 7, 6), (3, 0, 4), (3, 4, 7))
    for index, (from_n, from_e, to_n, to_e, height, thickness) in enumerate(walls):
        corners = wall_footprint_en(from_n, from_e, to_n, to_e, thickness)
        for z in (0.0, height):
            for c in corners:
                xs.append(c[0])
                ys.append(c[1])
                zs.append(z)
        faces += [tuple(8 * index + v for v in f) for f in box]
    return _mesh(xs, ys, zs, faces, "#5a5a5a", f"walls ({len(walls)})")


def _mesh(xs, ys, zs, faces, color: str, name: str) -> go.Mesh3d:
    f = np.array(faces, dtype=np.int32).reshape(-1, 3)
    return go.Mesh3d(x=np.array(xs, np.float32), y=np.array(ys, np.float32),
                     z=np.array(zs, np.float32), i=f[:, 0], j=f[:, 1], k=f[:, 2],
                     color=color, opacity=1.0, flatshading=True, name=name, showlegend=True,
                     hoverinfo="name")


def _aspect(scene: Scene) -> dict:
    """Proportions of the 3-D box: true to scale across the ground, the height drawn a third
    as long as the longer side so a long flight's few metres of altitude stay visible."""
    points = [p.p_ned_m for p in scene.paths if len(p.t_s)]
    if not points:
        return {"x": 1, "y": 1, "z": 0.4}
    p = np.concatenate(points)
    east = max(float(np.ptp(p[:, 1])) + 2 * OBSTACLE_MARGIN_M, 1.0)
    north = max(float(np.ptp(p[:, 0])) + 2 * OBSTACLE_MARGIN_M, 1.0)
    longest = max(east, north)
    return {"x": east / longest, "y": north / longest, "z": 0.33}

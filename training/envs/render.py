"""An environment's picture (``render_mode="rgb_array"``): the vehicle in its world from above
and from the side, with its path so far and its laser fan, as an RGB array for Gymnasium's
``RecordVideo`` (matplotlib's Agg canvas; the obstacles drawn as flightstack/plots.py draws
them)."""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from flightstack.core.geometry import laser_directions_body
from flightstack.core.layout import LASER_MAX_RANGE_M, STATE, ObservationLayout
from flightstack.core.quaternion import quat_to_matrix
from flightstack.core.world import World
from flightstack.plots import draw_obstacles

VIEW_HALF_M = 8.0
"""Half the width of the top view and of the side view's horizontal axis, m."""
SIZE_IN = (8.0, 4.0)
"""The figure, inches (640 x 320 pixels at DPI)."""
DPI = 80


def draw_views(world: World, states: np.ndarray, observation: np.ndarray,
               layout: ObservationLayout, t_s: float, crash: str) -> np.ndarray:
    """(height, width, 3) uint8: top view (east right, north up) centred on the vehicle with
    the obstacles, the path and the laser fan's returns; side view (north right, altitude up)
    with the ground, the path and the vehicle."""
    p = states[:, STATE.p_ned]
    n, e, d = p[-1]
    fig = Figure(figsize=SIZE_IN, dpi=DPI, layout="constrained")
    top, side = fig.subplots(1, 2)
    north_lim, east_lim = (n - VIEW_HALF_M, n + VIEW_HALF_M), (e - VIEW_HALF_M, e + VIEW_HALF_M)
    draw_obstacles(top, world, north_lim, east_lim)
    beams_ned = laser_directions_body() @ quat_to_matrix(states[-1, STATE.q_wxyz]).T
    for beam, r_m in zip(beams_ned, observation[layout.ranges], strict=True):
        top.plot([e, e + r_m * beam[1]], [n, n + r_m * beam[0]], linewidth=0.6, zorder=1,
                 color="tab:red" if r_m < LASER_MAX_RANGE_M else "0.85")
    top.plot(p[:, 1], p[:, 0], color="tab:blue", linewidth=1.2, zorder=2)
    top.plot(e, n, "o", color="black", markersize=4, zorder=3)
    top.set(xlim=east_lim, ylim=north_lim, aspect="equal", xlabel="east (m)",
            ylabel="north (m)", title="from above")
    side.axhspan(-1.0, 0.0, color="0.55")
    side.plot(p[:, 0], -p[:, 2], color="tab:blue", linewidth=1.2)
    side.plot(n, -d, "o", color="black", markersize=4)
    side.set(xlim=north_lim, ylim=(-0.5, max(4.0, -d + 1.0)), xlabel="north (m)",
             ylabel="altitude (m)", title="from the side")
    fig.suptitle(f"t = {t_s:.2f} s" + (f"  crashed: {crash}" if crash else ""), fontsize=9)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()

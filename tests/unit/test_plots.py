"""The flight figures' marks: a crash is drawn above everything and outside every legend,
every legend entry is named and every mark has one, and the maps keep one scale and fill
their space."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PatchCollection
from matplotlib.colors import to_rgba
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from flightstack.core.worlds import make_world
from flightstack.plots import flight_figure, top_down_figure

T_S = np.linspace(0.0, 4.0, 41)
VEERS_EAST = np.column_stack([1.5 * T_S, 0.6 * T_S ** 2, -1.5 + 0.02 * T_S])
"""North at 1.5 m/s, then east: the path ends at the top right of its view, where a legend
in the upper right corner stood over the crash."""


def _drawn(fig):
    FigureCanvasAgg(fig)
    fig.canvas.draw()
    return fig, fig.canvas.get_renderer()


def _flight(path=VEERS_EAST, crashed=True, world="cylinder"):
    v = np.gradient(path, T_S, axis=0)
    return _drawn(flight_figure(make_world(world), T_S, path, v, "a flight", crashed))


def _top_down(world="cylinder", crashed=(True, False, True)):
    paths = [VEERS_EAST * [1.0, sign, 1.0] + [0.0, offset, 0.0]
             for sign, offset in zip((1.0, -1.0, 0.5), (0.0, 0.3, -0.2), strict=True)]
    return _drawn(top_down_figure(make_world(world), paths[:len(crashed)], "flights",
                                  list(crashed), "training rollout"))


def _crash_marks(fig):
    return [line for ax in fig.axes for line in ax.lines
            if line.get_marker() == "x" and to_rgba(line.get_color()) == to_rgba("red")]


def _handles(legend):
    """The marks the legend draws (every line of a several-colour entry), not its frame."""
    return [a for a in legend.findobj(lambda a: isinstance(a, Line2D | Patch))
            if a is not legend.legendPatch]


@pytest.mark.parametrize("figure", [_flight, _top_down])
def test_a_crash_is_drawn_above_everything_and_outside_every_legend(figure):
    fig, renderer = figure()
    marks = _crash_marks(fig)
    assert marks, "the figure marks its crashes"
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    assert legends
    for mark in marks:
        others = [a for ax in fig.axes for a in ax.get_children() if a not in marks]
        assert mark.get_zorder() > max(a.get_zorder() for a in others)
        x, y = mark.axes.transData.transform(np.column_stack(mark.get_data())[-1])
        extent = mark.get_window_extent(renderer)  # the x's drawn size
        assert extent.contains(x, y)
        for legend in legends:
            box = legend.get_window_extent(renderer)
            assert not box.contains(x, y) and not box.overlaps(extent)


def test_a_flight_without_a_crash_has_no_crash_mark_or_entry():
    fig, _ = _flight(crashed=False)
    assert not _crash_marks(fig)
    labels = [t.get_text() for ax in fig.axes if ax.get_legend()
              for t in ax.get_legend().get_texts()]
    assert "crash" not in labels


@pytest.mark.parametrize("figure", [_flight, _top_down, lambda: _top_down("hallway"),
                                    lambda: _flight(world="hallway")])
def test_every_legend_entry_is_named_and_every_mark_has_one(figure):
    fig, _ = figure()
    for ax in fig.axes:
        legend = ax.get_legend()
        assert legend is not None
        labels = [t.get_text() for t in legend.get_texts()]
        assert all(label.strip() and not label.startswith("_") for label in labels)
        handles = _handles(legend)
        for line in ax.lines:  # a line by its colour, a marker by its kind
            assert any(isinstance(h, Line2D) and h.get_marker() == line.get_marker()
                       and h.get_linestyle() == line.get_linestyle()
                       and (line.get_marker() != "None"
                            or to_rgba(h.get_color()) == to_rgba(line.get_color()))
                       for h in handles), line
        for collection in ax.collections:
            if isinstance(collection, PatchCollection) and len(collection.get_paths()):
                face = tuple(collection.get_facecolor()[0])
                assert any(isinstance(h, Patch) and tuple(h.get_facecolor()) == face
                           for h in handles)


def test_the_top_down_legend_names_the_paths_starts_crashes_and_obstacles():
    fig, _ = _top_down(crashed=(True, False, True))
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert labels == ["3 training rollouts, told apart by colour",
                      "start (in the path's colour)", "crash", "tree or pillar (cylinder)"]
    shown = {to_rgba(h.get_color()) for h in _handles(fig.axes[0].get_legend())
             if isinstance(h, Line2D) and h.get_linestyle() == "-"}
    drawn = {to_rgba(line.get_color()) for line in fig.axes[0].lines
             if line.get_linestyle() == "-"}
    assert len(drawn) == 3 and shown == drawn  # every path's colour in the paths' entry
    fig, _ = _top_down("hallway", crashed=(False,))
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert labels == ["1 training rollout", "start (in the path's colour)", "wall"]


@pytest.mark.parametrize("figure", [_flight, _top_down,
                                    lambda: _flight(VEERS_EAST * [1.0, 0.02, 1.0], False)])
def test_a_map_keeps_one_scale_shows_every_path_and_fills_its_box(figure):
    fig, renderer = figure()
    ax = fig.axes[0]
    box = ax.get_window_extent(renderer)
    (e0, e1), (n0, n1) = ax.get_xlim(), ax.get_ylim()
    assert (e1 - e0) / box.width == pytest.approx((n1 - n0) / box.height, rel=0.01)
    for line in ax.lines:
        east, north = line.get_data()
        assert e0 <= np.min(east) and np.max(east) <= e1
        assert n0 <= np.min(north) and np.max(north) <= n1
    slot = ax.get_position(original=True)
    assert ax.get_position().width == pytest.approx(slot.width)  # no blank band beside it
    assert ax.get_position().height == pytest.approx(slot.height)

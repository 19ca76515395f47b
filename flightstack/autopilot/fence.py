"""The geofence: inclusion and exclusion polygons and circles, and when the vehicle breaches it.

Built from the fence plan (flightstack/autopilot/mission.py, which checks its grammar) as PX4's
navigator reads it (src/modules/navigator/geofence.cpp): consecutive NAV_FENCE_POLYGON_VERTEX_*
items form one polygon of param1 vertices, each NAV_FENCE_CIRCLE_* item a circle of radius param1
(inside: closer than the radius, so a circle of radius 0 holds no point), a return point is kept
in the plan and not used. As PX4's ``Geofence::_updateFence`` does, an area that does not allow
home is dropped when the plan arrives, and so is one that does not allow the vehicle's position
while it flies with a GF_ACTION (``usable``). The vehicle is outside the fence when an inclusion
area it kept does not contain it or an exclusion area does (``checkPointAgainstPolygonCircle``
for every area); GF_MAX_HOR_DIST and GF_MAX_VER_DIST (0: off) add a cylinder about home.
GF_ACTION says what a breach does. A straight leg breaches the areas where a point of it would
(``leg_breached``): it ends outside an inclusion or crosses its boundary, or it touches an
exclusion; so a mission leg across an exclusion is refused although both its waypoints are
allowed, as PX4's mission feasibility check refuses it.

The contingency geofence (GF_CONT_H_MARGIN, 0: off; PX4's
navigator/geofence_contingency_margin_params.yaml) lies that horizontal distance inside the
emergency geofence above: inside GF_MAX_HOR_DIST and inside the plan's polygons and circles
(``clearance_m``, the distance to the nearest of their boundaries). A vehicle that comes within
the margin gets GF_CONT_ACTION.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightstack.autopilot.mission import POLYGON_VERTICES, Item
from flightstack.core import codec
from flightstack.core.codec import mavlink

GF_NONE, GF_WARNING, GF_HOLD, GF_RETURN, GF_TERMINATE, GF_LAND = range(6)
"""GF_ACTION values (PX4)."""

_CIRCLES = (mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION)


@dataclass(frozen=True)
class Area:
    """One fence area in local north-east metres."""

    inclusion: bool
    """Inside is allowed (else inside is a breach)."""
    polygon_ne_m: np.ndarray | None
    """Vertices (n, 2) of a polygon, or None for a circle."""
    centre_ne_m: tuple[float, float] = (0.0, 0.0)
    """Circle centre."""
    radius_m: float = 0.0
    """Circle radius."""

    def contains(self, north_m: float, east_m: float) -> bool:
        """Whether the point is inside the area (a circle's boundary is outside, as in PX4's
        ``Geofence::insideCircle``)."""
        if self.polygon_ne_m is None:
            return math.hypot(north_m - self.centre_ne_m[0],
                              east_m - self.centre_ne_m[1]) < self.radius_m
        return _inside_polygon(self.polygon_ne_m, north_m, east_m)

    def allows(self, north_m: float, east_m: float) -> bool:
        """Whether the point is on the area's allowed side (inside an inclusion, outside an
        exclusion)."""
        return self.contains(north_m, east_m) == self.inclusion


def _inside_polygon(vertices: np.ndarray, north_m: float, east_m: float) -> bool:
    """Even-odd rule: does a ray from the point cross the polygon's edges an odd number of
    times?"""
    inside = False
    n = len(vertices)
    for i in range(n):
        (n1, e1), (n2, e2) = vertices[i], vertices[(i + 1) % n]
        if (e1 > east_m) != (e2 > east_m):
            crossing_n = n1 + (east_m - e1) * (n2 - n1) / (e2 - e1)
            if north_m < crossing_n:
                inside = not inside
    return inside


def _segments_cross(a, b, c, d) -> bool:
    """Whether segments ab and cd (north-east points) meet."""
    def side(p, q, r) -> float:
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    d1, d2, d3, d4 = side(c, d, a), side(c, d, b), side(a, b, c), side(a, b, d)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and 0 not in (d1, d2, d3, d4):
        return True

    def on(p, q, r) -> bool:  # r on segment pq, given collinear
        return min(p[0], q[0]) <= r[0] <= max(p[0], q[0]) and \
            min(p[1], q[1]) <= r[1] <= max(p[1], q[1])

    return any(side_value == 0 and on(p, q, r) for side_value, p, q, r in
               ((d1, c, d, a), (d2, c, d, b), (d3, a, b, c), (d4, a, b, d)))


def _segment_distance_m(centre, a, b) -> float:
    """Distance from a point to segment ab (north-east)."""
    ab = np.subtract(b, a)
    length2 = float(ab @ ab)
    t = 0.0 if length2 == 0 else min(1.0, max(0.0, float(np.subtract(centre, a) @ ab) / length2))
    return math.dist(centre, (a[0] + t * ab[0], a[1] + t * ab[1]))


def _leg_allowed(area: Area, a, b) -> bool:
    """Whether every point of segment ab (north-east) is on the area's allowed side."""
    if area.polygon_ne_m is None:
        if area.inclusion:  # a circle is convex: its ends inside keep the leg inside
            return area.contains(*a) and area.contains(*b)
        return _segment_distance_m(area.centre_ne_m, a, b) >= area.radius_m
    vertices = area.polygon_ne_m
    crosses = any(_segments_cross(a, b, vertices[i], vertices[(i + 1) % len(vertices)])
                  for i in range(len(vertices)))
    if area.inclusion:
        return area.contains(*a) and area.contains(*b) and not crosses
    return not (crosses or area.contains(*a) or area.contains(*b))


def leg_breached(areas: tuple[Area, ...], from_ne_m, to_ne_m) -> str:
    """'' when the straight leg stays inside the fence's areas, else which rule it breaks."""
    a, b = (float(from_ne_m[0]), float(from_ne_m[1])), (float(to_ne_m[0]), float(to_ne_m[1]))
    if any(not _leg_allowed(area, a, b) for area in areas if area.inclusion):
        return "leaves an inclusion fence"
    if any(not _leg_allowed(area, a, b) for area in areas if not area.inclusion):
        return "crosses an exclusion fence"
    return ""


def areas_from_items(items: tuple[Item, ...], origin) -> tuple[Area, ...]:
    """The fence plan's areas in local NE metres (ValueError for a polygon cut short). Every
    latitude and longitude is a point, (0, 0) too."""
    areas: list[Area] = []
    vertices: list[tuple[float, float]] = []
    for item in items:
        north, east, _ = codec.ned_from_geodetic(codec.degrees_from_e7(item.x),
                                                 codec.degrees_from_e7(item.y), origin[2],
                                                 *origin)
        if item.command in POLYGON_VERTICES:
            vertices.append((north, east))
            count = int(item.params[0])
            if len(vertices) == count:
                areas.append(Area(item.command == POLYGON_VERTICES[0], np.array(vertices)))
                vertices = []
        elif item.command in _CIRCLES:
            if vertices:
                raise ValueError("a fence polygon has fewer vertices than its count")
            areas.append(Area(item.command == _CIRCLES[0], None, (north, east),
                              float(item.params[0])))
    if vertices:
        raise ValueError("a fence polygon has fewer vertices than its count")
    return tuple(areas)


HOME_OUTSIDE = "Geofence invalid, doesn't contain Home position"
"""Why ``usable`` drops an area that does not allow home (PX4's critical message)."""
POSITION_OUTSIDE = "Geofence invalid, doesn't contain current vehicle position"
"""Why ``usable`` drops an area that does not allow the flying vehicle (PX4's)."""


def usable(areas: tuple[Area, ...], home_ned_m,
           flying_ned_m=None) -> tuple[tuple[Area, ...], tuple[str, ...]]:
    """The areas that allow home and, when ``flying_ned_m`` is given (the vehicle's position, in
    flight with a GF_ACTION), that position too; and why each other one was dropped."""
    kept: list[Area] = []
    dropped: list[str] = []
    for area in areas:
        if not area.allows(float(home_ned_m[0]), float(home_ned_m[1])):
            dropped.append(HOME_OUTSIDE)
        elif flying_ned_m is not None and not area.allows(float(flying_ned_m[0]),
                                                          float(flying_ned_m[1])):
            dropped.append(POSITION_OUTSIDE)
        else:
            kept.append(area)
    return tuple(kept), tuple(dropped)


def _boundary_distance_m(area: Area, north_m: float, east_m: float) -> float:
    """Horizontal distance from the point to the area's boundary."""
    if area.polygon_ne_m is None:
        return abs(math.hypot(north_m - area.centre_ne_m[0], east_m - area.centre_ne_m[1])
                   - area.radius_m)
    vertices = area.polygon_ne_m
    n = len(vertices)
    return min(_segment_distance_m((north_m, east_m), vertices[i], vertices[(i + 1) % n])
               for i in range(n))


def clearance_m(areas: tuple[Area, ...], p_ned_m, home_ned_m, max_horizontal_m: float) -> float:
    """How far the position is horizontally inside the emergency geofence: to the nearest
    boundary of the areas and of the GF_MAX_HOR_DIST circle (0: off), negative where it is
    breached; math.inf with neither."""
    north, east = float(p_ned_m[0]), float(p_ned_m[1])
    distances = [_boundary_distance_m(a, north, east) * (1.0 if a.allows(north, east) else -1.0)
                 for a in areas]
    if max_horizontal_m > 0:
        distances.append(max_horizontal_m - math.hypot(north - home_ned_m[0],
                                                       east - home_ned_m[1]))
    return min(distances, default=math.inf)


def breached(areas: tuple[Area, ...], p_ned_m, home_ned_m, max_horizontal_m: float,
             max_vertical_m: float) -> str:
    """'' inside the fence, else which rule the position breaks."""
    north, east, down = float(p_ned_m[0]), float(p_ned_m[1]), float(p_ned_m[2])
    if any(not a.contains(north, east) for a in areas if a.inclusion):
        return "outside an inclusion fence"
    if any(a.contains(north, east) for a in areas if not a.inclusion):
        return "inside an exclusion fence"
    if max_horizontal_m > 0 and math.hypot(north - home_ned_m[0],
                                           east - home_ned_m[1]) > max_horizontal_m:
        return "beyond GF_MAX_HOR_DIST"
    if max_vertical_m > 0 and home_ned_m[2] - down > max_vertical_m:
        return "above GF_MAX_VER_DIST"
    return ""

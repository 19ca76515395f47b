"""World geometry: exact signed distance and ray casting against cylinders, walls and planes.

Frame and units: local NED in metres (north, east, down). The ground is the plane z = 0 and
altitude is -z. Obstacles are plain float64 arrays, so every kernel compiles with numba and
allocates nothing:

- ``cylinders`` (N, 4), rows (north_m, east_m, radius_m, height_m): vertical cylinders standing
  on the ground, filling altitudes 0..height_m (z from 0 up to -height_m).
- ``walls`` (M, 6), rows (from_n_m, from_e_m, to_n_m, to_e_m, height_m, thickness_m): boxes
  centred on the segment from -> to (no overhang past its ends), thickness_m across it,
  filling altitudes 0..height_m.
- ``ceiling_m``: altitude of a ceiling plane, np.inf for none. The space above it is solid.
- ``include_ground``: whether the ground half-space z > 0 counts as an obstacle.

Signed distances are Euclidean and exact for each obstacle (negative inside). The minimum over
obstacles is exact outside all of them and a lower bound on the depth inside overlapping ones.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

CYLINDER_COLUMNS = ("north_m", "east_m", "radius_m", "height_m")
"""Column order of a ``cylinders`` row."""
WALL_COLUMNS = ("from_n_m", "from_e_m", "to_n_m", "to_e_m", "height_m", "thickness_m")
"""Column order of a ``walls`` row."""


@njit(cache=True)
def _wall_frame(walls, i):
    """Centre (n, e), unit axis (u_n, u_e) along wall i, half length, half thickness, height.

    The cross axis is (-u_e, u_n). A zero-length wall gets the north axis.
    """
    from_n, from_e, to_n, to_e = walls[i, 0], walls[i, 1], walls[i, 2], walls[i, 3]
    d_n = to_n - from_n
    d_e = to_e - from_e
    length = math.sqrt(d_n * d_n + d_e * d_e)
    u_n, u_e = 1.0, 0.0
    if length > 0.0:
        u_n = d_n / length
        u_e = d_e / length
    return (0.5 * (from_n + to_n), 0.5 * (from_e + to_e), u_n, u_e,
            0.5 * length, 0.5 * walls[i, 5], walls[i, 4])


@njit(cache=True)
def _box_distance(p_u, p_v, p_a, half_u, half_v, half_a):
    """Signed distance and its gradient for an axis-aligned box centred at the origin.

    Returns (d, g_u, g_v, g_a) in the box's own axes (u, v, a).
    """
    q_u = abs(p_u) - half_u
    q_v = abs(p_v) - half_v
    q_a = abs(p_a) - half_a
    s_u = 1.0 if p_u >= 0.0 else -1.0
    s_v = 1.0 if p_v >= 0.0 else -1.0
    s_a = 1.0 if p_a >= 0.0 else -1.0
    if q_u > 0.0 or q_v > 0.0 or q_a > 0.0:
        o_u = max(q_u, 0.0)
        o_v = max(q_v, 0.0)
        o_a = max(q_a, 0.0)
        d = math.sqrt(o_u * o_u + o_v * o_v + o_a * o_a)
        return d, s_u * o_u / d, s_v * o_v / d, s_a * o_a / d
    if q_u >= q_v and q_u >= q_a:
        return q_u, s_u, 0.0, 0.0
    if q_v >= q_a:
        return q_v, 0.0, s_v, 0.0
    return q_a, 0.0, 0.0, s_a


@njit(cache=True)
def _cylinder_distance(p_n, p_e, p_z, cylinders, i):
    """Signed distance to cylinder i and its gradient (d, g_n, g_e, g_z) in NED.

    The cylinder is a 2-D box in (radial distance, altitude): half-widths radius and height/2.
    """
    d_n = p_n - cylinders[i, 0]
    d_e = p_e - cylinders[i, 1]
    rho = math.sqrt(d_n * d_n + d_e * d_e)
    r_n, r_e = 1.0, 0.0
    if rho > 0.0:
        r_n = d_n / rho
        r_e = d_e / rho
    half_height = 0.5 * cylinders[i, 3]
    # rho >= 0, so |rho| - radius is the radial term; the unbounded middle axis never binds.
    d, g_rho, _, g_alt = _box_distance(rho, 0.0, -p_z - half_height,
                                       cylinders[i, 2], np.inf, half_height)
    return d, g_rho * r_n, g_rho * r_e, -g_alt


@njit(cache=True)
def _wall_distance(p_n, p_e, p_z, walls, i):
    """Signed distance to wall i (an oriented box) and its gradient (d, g_n, g_e, g_z) in NED."""
    c_n, c_e, u_n, u_e, half_len, half_thick, height = _wall_frame(walls, i)
    o_n = p_n - c_n
    o_e = p_e - c_e
    p_u = o_n * u_n + o_e * u_e
    p_v = -o_n * u_e + o_e * u_n
    d, g_u, g_v, g_alt = _box_distance(p_u, p_v, -p_z - 0.5 * height,
                                       half_len, half_thick, 0.5 * height)
    return d, g_u * u_n - g_v * u_e, g_u * u_e + g_v * u_n, -g_alt


@njit(cache=True)
def _nearest(p_n, p_e, p_z, cylinders, walls, ceiling_m, include_ground):
    """Minimum signed distance over all obstacles and its gradient (d, g_n, g_e, g_z).

    With no obstacle at all it returns (inf, 0, 0, 0).
    """
    best, b_n, b_e, b_z = np.inf, 0.0, 0.0, 0.0
    if include_ground and -p_z < best:
        best, b_n, b_e, b_z = -p_z, 0.0, 0.0, -1.0
    if ceiling_m + p_z < best:
        best, b_n, b_e, b_z = ceiling_m + p_z, 0.0, 0.0, 1.0
    for i in range(cylinders.shape[0]):
        d, g_n, g_e, g_z = _cylinder_distance(p_n, p_e, p_z, cylinders, i)
        if d < best:
            best, b_n, b_e, b_z = d, g_n, g_e, g_z
    for i in range(walls.shape[0]):
        d, g_n, g_e, g_z = _wall_distance(p_n, p_e, p_z, walls, i)
        if d < best:
            best, b_n, b_e, b_z = d, g_n, g_e, g_z
    return best, b_n, b_e, b_z


@njit(cache=True)
def signed_distance(point3, cylinders, walls, ceiling_m, include_ground):
    """Signed distance (m) from a NED point to the nearest obstacle; negative inside one.

    Ground distance is -z (altitude), ceiling distance is ceiling_m - altitude. Used by the
    obstacle cost term max(d_safe - d, 0) and by crash checks.
    """
    return _nearest(point3[0], point3[1], point3[2], cylinders, walls, ceiling_m,
                    include_ground)[0]


@njit(cache=True)
def signed_distance_gradient(point3, cylinders, walls, ceiling_m, include_ground, grad_out3):
    """Signed distance (m) like ``signed_distance``, writing its NED gradient into grad_out3.

    The gradient is that of the nearest obstacle (a unit vector outside every obstacle); it is
    exact wherever the distance is differentiable, i.e. away from ties between obstacles and
    from the medial surfaces inside them.
    """
    d, g_n, g_e, g_z = _nearest(point3[0], point3[1], point3[2], cylinders, walls, ceiling_m,
                                include_ground)
    grad_out3[0] = g_n
    grad_out3[1] = g_e
    grad_out3[2] = g_z
    return d


@njit(cache=True)
def signed_distance_many(points, cylinders, walls, ceiling_m, include_ground):
    """Minimum signed distance (m) over NED points (K, 3), e.g. the body's sample points."""
    best = np.inf
    for k in range(points.shape[0]):
        d = _nearest(points[k, 0], points[k, 1], points[k, 2], cylinders, walls, ceiling_m,
                     include_ground)[0]
        if d < best:
            best = d
    return best


@njit(cache=True)
def _slab(p, d, half):
    """Interval (t_in, t_out) of the ray p + t d inside |x| <= half; empty if t_in > t_out."""
    if d == 0.0:
        if abs(p) <= half:
            return -np.inf, np.inf
        return np.inf, -np.inf
    t_a = (-half - p) / d
    t_b = (half - p) / d
    if t_a < t_b:
        return t_a, t_b
    return t_b, t_a


@njit(cache=True)
def _entry(t_in, t_out):
    """First distance >= 0 along the ray inside the interval, inf if the interval is missed."""
    if t_in <= t_out and t_out >= 0.0:
        return max(t_in, 0.0)
    return np.inf


@njit(cache=True)
def _disc_interval(m_n, m_e, c, d_n, d_e):
    """Interval of a ray inside an infinite vertical cylinder; m = origin - axis, c = m.m - r^2."""
    a = d_n * d_n + d_e * d_e
    if a == 0.0:
        if c <= 0.0:
            return -np.inf, np.inf
        return np.inf, -np.inf
    b = m_n * d_n + m_e * d_e
    disc = b * b - a * c
    if disc < 0.0:
        return np.inf, -np.inf
    root = math.sqrt(disc)
    return (-b - root) / a, (-b + root) / a


@njit(cache=True)
def _plane_hit(o_z, d_z, ceiling_m, include_ground):
    """Distance along a ray to the ground or ceiling plane, 0 if it starts beyond one, or inf."""
    t = np.inf
    if include_ground:
        if o_z > 0.0:
            return 0.0
        if d_z > 0.0:
            t = -o_z / d_z
    if ceiling_m < np.inf:
        ceiling_z = -ceiling_m
        if o_z < ceiling_z:
            return 0.0
        if d_z < 0.0:
            t = min(t, (ceiling_z - o_z) / d_z)
    return t


@njit(cache=True)
def cast_rays(origin3, directions, cylinders, walls, ceiling_m, include_ground, max_range_m,
              out):
    """Range (m) to the first hit along each ray, written into out (K,); inf for no hit.

    origin3 is the NED origin, directions (K, 3) unit NED vectors. Hits beyond max_range_m
    count as no hit. Cylinders are hit on the side and the top cap, walls on every face (slab
    method); a ray starting inside an obstacle, below the ground or above the ceiling gives 0.
    The loops run obstacle by obstacle so each obstacle's frame is computed once per call,
    and an obstacle whose bounding circle lies beyond max_range_m is skipped.
    """
    o_n, o_e, o_z = origin3[0], origin3[1], origin3[2]
    n_rays = directions.shape[0]
    for k in range(n_rays):
        out[k] = _plane_hit(o_z, directions[k, 2], ceiling_m, include_ground)
    for i in range(cylinders.shape[0]):
        m_n = o_n - cylinders[i, 0]
        m_e = o_e - cylinders[i, 1]
        radius = cylinders[i, 2]
        if math.sqrt(m_n * m_n + m_e * m_e) - radius > max_range_m:
            continue
        c = m_n * m_n + m_e * m_e - radius * radius
        half_height = 0.5 * cylinders[i, 3]
        p_alt = -o_z - half_height
        for k in range(n_rays):
            r_in, r_out = _disc_interval(m_n, m_e, c, directions[k, 0], directions[k, 1])
            a_in, a_out = _slab(p_alt, -directions[k, 2], half_height)
            t = _entry(max(r_in, a_in), min(r_out, a_out))
            if t < out[k]:
                out[k] = t
    for i in range(walls.shape[0]):
        c_n, c_e, u_n, u_e, half_len, half_thick, height = _wall_frame(walls, i)
        m_n = o_n - c_n
        m_e = o_e - c_e
        if math.sqrt(m_n * m_n + m_e * m_e) - half_len - half_thick > max_range_m:
            continue
        p_u = m_n * u_n + m_e * u_e
        p_v = -m_n * u_e + m_e * u_n
        p_alt = -o_z - 0.5 * height
        for k in range(n_rays):
            d_n, d_e = directions[k, 0], directions[k, 1]
            u_in, u_out = _slab(p_u, d_n * u_n + d_e * u_e, half_len)
            v_in, v_out = _slab(p_v, -d_n * u_e + d_e * u_n, half_thick)
            a_in, a_out = _slab(p_alt, -directions[k, 2], 0.5 * height)
            t = _entry(max(u_in, v_in, a_in), min(u_out, v_out, a_out))
            if t < out[k]:
                out[k] = t
    for k in range(n_rays):
        if out[k] > max_range_m:
            out[k] = np.inf


def laser_directions_body(n_beams: int = 30, fan_deg: float = 180.0) -> np.ndarray:
    """Unit beam directions (n_beams, 3) in body FRD of the horizontal laser fan (docs/design.md
    §4).

    Beam j lies at a_j = -fan/2 + j fan/(n_beams - 1) degrees from the nose, positive
    clockwise seen from above, i.e. (cos a_j, sin a_j, 0): beam 0 points left (0, -1, 0) and
    the last beam right (0, 1, 0) for the 180 degree fan.
    """
    angles_rad = np.deg2rad(np.linspace(-0.5 * fan_deg, 0.5 * fan_deg, n_beams))
    directions = np.zeros((n_beams, 3))
    directions[:, 0] = np.cos(angles_rad)
    directions[:, 1] = np.sin(angles_rad)
    return directions


def wall_footprint_en(from_n: float, from_e: float, to_n: float, to_e: float,
                      thickness_m: float) -> np.ndarray:
    """A wall's rectangle seen from above (4, 2) in (east, north): its segment widened by the
    thickness, corners in order (what the PNG maps and the report's 3-D walls draw)."""
    start = np.array([from_e, from_n])
    end = np.array([to_e, to_n])
    along = (end - start) / max(float(np.linalg.norm(end - start)), 1e-9)
    side = 0.5 * thickness_m * np.array([-along[1], along[0]])
    return np.array([start + side, end + side, end - side, start - side])

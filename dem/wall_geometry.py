"""Closest-point queries of the wall primitives, as Warp functions.

All queries work in the wall's frame at t = 0 (its "local" frame). Walls are thin
and two-sided except the infinite plane, which bounds the half space on the side
its normal points to. A query returns (hit, closest point, fallback normal); the
contact normal is the direction from the closest point to the sphere centre,
or the fallback normal when the centre lies on the surface.
"""

import warp as wp

from .precision import real, vec3

PLANE = wp.constant(0)
RECT = wp.constant(1)
BOX = wp.constant(2)
CYLINDER = wp.constant(3)
MESH = wp.constant(4)
KIND_NAMES = {"plane": 0, "rect": 1, "box": 2, "cylinder": 3, "mesh": 4}

# closest-point regions of a triangle
FACE = wp.constant(0)
EDGE_OR_VERTEX = wp.constant(1)


@wp.func
def closest_on_rect(x: vec3, c: vec3, n: vec3, u: vec3, v: vec3, hu: real, hv: real):
    d = x - c
    a = wp.clamp(wp.dot(d, u), -hu, hu)
    b = wp.clamp(wp.dot(d, v), -hv, hv)
    return c + a * u + b * v


@wp.func
def box_face(k: int, c: vec3, ex: vec3, ey: vec3, ez: vec3, h: vec3):
    """Face k of a box (0:-x 1:+x 2:-y 3:+y 4:-z 5:+z) as (centre, normal, u, v, hu, hv)."""
    s = real(1.0)
    if k % 2 == 0:
        s = real(-1.0)
    axis = k / 2
    if axis == 0:
        return c + s * h[0] * ex, ex, ey, ez, h[1], h[2]
    if axis == 1:
        return c + s * h[1] * ey, ey, ez, ex, h[2], h[0]
    return c + s * h[2] * ez, ez, ex, ey, h[0], h[1]


@wp.func
def closest_on_tube(x: vec3, c: vec3, ax: vec3, radius: real, hz: real):
    """Closest point on the lateral surface of a finite cylinder (no caps)."""
    d = x - c
    z = wp.dot(d, ax)
    rad = d - z * ax
    rl = wp.length(rad)
    er = vec3(real(0.0), real(0.0), real(0.0))
    if rl > real(0.0):
        er = rad / rl
    else:
        # on the axis: any radial direction; pick one perpendicular to ax
        t = vec3(real(1.0), real(0.0), real(0.0))
        if wp.abs(ax[0]) > real(0.9):
            t = vec3(real(0.0), real(1.0), real(0.0))
        er = wp.normalize(t - wp.dot(t, ax) * ax)
    zc = wp.clamp(z, -hz, hz)
    return c + zc * ax + radius * er, er


@wp.func
def closest_on_disk(x: vec3, c: vec3, ax: vec3, radius: real):
    d = x - c
    z = wp.dot(d, ax)
    rad = d - z * ax
    rl = wp.length(rad)
    if rl > radius:
        rad = rad * (radius / rl)
    return c + rad


@wp.func
def closest_on_triangle(p: vec3, a: vec3, b: vec3, c: vec3):
    """Closest point on triangle abc to p (Ericson, Real-Time Collision Detection 5.1.5),
    and its region: FACE for the interior, EDGE_OR_VERTEX otherwise."""
    ab = b - a
    ac = c - a
    ap = p - a
    d1 = wp.dot(ab, ap)
    d2 = wp.dot(ac, ap)
    if d1 <= real(0.0) and d2 <= real(0.0):
        return a, EDGE_OR_VERTEX
    bp = p - b
    d3 = wp.dot(ab, bp)
    d4 = wp.dot(ac, bp)
    if d3 >= real(0.0) and d4 <= d3:
        return b, EDGE_OR_VERTEX
    vc = d1 * d4 - d3 * d2
    if vc <= real(0.0) and d1 >= real(0.0) and d3 <= real(0.0):
        return a + (d1 / (d1 - d3)) * ab, EDGE_OR_VERTEX
    cp = p - c
    d5 = wp.dot(ab, cp)
    d6 = wp.dot(ac, cp)
    if d6 >= real(0.0) and d5 <= d6:
        return c, EDGE_OR_VERTEX
    vb = d5 * d2 - d1 * d6
    if vb <= real(0.0) and d2 >= real(0.0) and d6 <= real(0.0):
        return a + (d2 / (d2 - d6)) * ac, EDGE_OR_VERTEX
    va = d3 * d6 - d5 * d4
    if va <= real(0.0) and (d4 - d3) >= real(0.0) and (d5 - d6) >= real(0.0):
        return b + ((d4 - d3) / ((d4 - d3) + (d5 - d6))) * (c - b), EDGE_OR_VERTEX
    denom = real(1.0) / (va + vb + vc)
    return a + ab * (vb * denom) + ac * (vc * denom), FACE

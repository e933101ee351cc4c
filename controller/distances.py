"""Distances between segments, capsules and boxes, vectorised over many at once in numpy.

The collision guard's geometry: surface distances are negative where two bodies overlap.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12


def _dot3(a, b):
    # Coordinates first (structure of arrays): numpy reduces short trailing axes slowly.
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _soa(x) -> np.ndarray:
    return np.moveaxis(np.asarray(x, dtype=float), -1, 0)


def _segseg_soa(p0, p1, q0, q1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Segment-segment closest points on (3, ...) coordinate arrays: (distance, s, t)."""
    d1 = p1 - p0
    d2 = q1 - q0
    r = p0 - q0
    a = _dot3(d1, d1)
    e = _dot3(d2, d2)
    f = _dot3(d2, r)
    c = _dot3(d1, r)
    b = _dot3(d1, d2)
    a_ok = a > _EPS
    e_ok = e > _EPS
    a_safe = np.where(a_ok, a, 1.0)
    e_safe = np.where(e_ok, e, 1.0)
    denom = a * e - b * b
    # Not parallel: the closest point of the infinite lines, clamped to the first segment.
    general = denom > _EPS * np.maximum(a * e, _EPS)
    s = np.where(general, np.clip((b * f - c * e) / np.where(general, denom, 1.0), 0.0, 1.0), 0.0)
    t = (b * s + f) / e_safe
    # When t leaves [0, 1], clamp it and recompute s for that end of the second segment.
    s = np.where(t < 0.0, np.clip(-c / a_safe, 0.0, 1.0), np.where(t > 1.0, np.clip((b - c) / a_safe, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    # Degenerate segments (points).
    s = np.where(a_ok, np.where(e_ok, s, np.clip(-c / a_safe, 0.0, 1.0)), 0.0)
    t = np.where(e_ok, np.where(a_ok, t, np.clip(f / e_safe, 0.0, 1.0)), 0.0)
    gap = r + s * d1 - t * d2
    return np.sqrt(_dot3(gap, gap)), s, t


def _seg_aabb_soa(p0, p1, h) -> np.ndarray:
    """Segment to origin-centred box distance on (3, ...) coordinate arrays (``h``: half sizes)."""
    d = p1 - p0
    moving = np.abs(d) > _EPS
    inv = np.where(moving, 1.0 / np.where(moving, d, 1.0), 0.0)
    knots = np.empty((8,) + np.broadcast_shapes(p0.shape, p1.shape, np.shape(h))[1:])
    knots[0] = 0.0
    knots[1] = 1.0
    knots[2:5] = (h - p0) * inv
    knots[5:8] = (-h - p0) * inv
    np.clip(knots, 0.0, 1.0, out=knots)
    # half the derivative of the squared distance at every knot; it never decreases along t
    slope = np.zeros_like(knots)
    for i in range(3):
        x = p0[i] + knots * d[i]
        slope += np.copysign(np.maximum(np.abs(x) - h[i], 0.0), x) * d[i]
    neg = slope < 0.0
    t_lo = np.where(neg, knots, 0.0).max(axis=0)
    t_hi = np.where(neg, 1.0, knots).min(axis=0)
    s_lo = np.where(neg, slope, -np.inf).max(axis=0)
    s_hi = np.where(neg, np.inf, slope).min(axis=0)
    some_neg = np.isfinite(s_lo)
    all_neg = ~np.isfinite(s_hi)
    inside = some_neg & ~all_neg
    frac = np.where(inside, -np.where(some_neg, s_lo, 0.0) / np.where(inside, s_hi - s_lo, 1.0), 0.0)
    t = np.where(all_neg, 1.0, np.where(some_neg, t_lo + (t_hi - t_lo) * frac, 0.0))
    acc = np.zeros_like(t)
    for i in range(3):
        e = np.maximum(np.abs(p0[i] + t * d[i]) - h[i], 0.0)
        acc += e * e
    return np.sqrt(acc)


def point_segment_distance(x: np.ndarray, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """Distance from points ``x`` to segments ``p0``-``p1`` (arrays (..., 3) that broadcast)."""
    shape = np.broadcast_shapes(np.shape(x), np.shape(p0), np.shape(p1))
    x, p0, p1 = (_soa(np.broadcast_to(np.asarray(v, dtype=float), shape)) for v in (x, p0, p1))
    d = p1 - p0
    t = np.clip(_dot3(x - p0, d) / np.maximum(_dot3(d, d), _EPS), 0.0, 1.0)
    g = x - (p0 + t * d)
    return np.sqrt(_dot3(g, g))


def segment_segment_closest(p0, p1, q0, q1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest points of segments ``p0``-``p1`` and ``q0``-``q1``: (distance, s, t), s and t in [0, 1].

    Points are (..., 3) arrays that broadcast. This is the clamped-parameter method for segments
    (degenerate segments, i.e. points, included), written branch-free with ``np.where`` so that it
    runs on whole arrays of segment pairs.
    """
    shape = np.broadcast_shapes(*(np.shape(v) for v in (p0, p1, q0, q1)))
    p0, p1, q0, q1 = (_soa(np.broadcast_to(np.asarray(v, dtype=float), shape)) for v in (p0, p1, q0, q1))
    return _segseg_soa(p0, p1, q0, q1)


def segment_segment_distance(p0, p1, q0, q1) -> np.ndarray:
    return segment_segment_closest(p0, p1, q0, q1)[0]


def capsule_capsule_distance(p0, p1, ra, q0, q1, rb) -> np.ndarray:
    """Surface distance between capsules (negative when they overlap)."""
    return segment_segment_distance(p0, p1, q0, q1) - np.asarray(ra) - np.asarray(rb)


def segment_aabb_distance(p0, p1, half_extents) -> np.ndarray:
    """Distance from segments to origin-centred axis-aligned boxes (0 when a segment enters its box).

    The squared distance of ``p0 + t (p1 - p0)`` to a box is convex and piecewise quadratic in
    ``t``, with knots at the ends and where a coordinate crosses a face plane (at most six); its
    derivative is piecewise linear and never decreasing. The minimum is where the derivative
    crosses zero: between the last knot where it is negative and the first where it is not, found
    by linear interpolation — exact, with no search.
    """
    shape = np.broadcast_shapes(np.shape(p0), np.shape(p1), np.shape(half_extents))
    p0, p1, h = (_soa(np.broadcast_to(np.asarray(v, dtype=float), shape)) for v in (p0, p1, half_extents))
    return _seg_aabb_soa(p0, p1, h)


def capsule_box_distance(p0, p1, radius, box_T: np.ndarray, half_extents) -> np.ndarray:
    """Surface distance between capsules and oriented boxes (negative when they overlap).

    ``box_T`` is the (..., 4, 4) pose of each box in the frame of the points (the box is centred on
    its frame's origin with edges along its axes); ``half_extents`` the (..., 3) half sizes.
    """
    box_T = np.asarray(box_T, dtype=float)
    rot = box_T[..., :3, :3]
    c = box_T[..., :3, 3]
    a = np.einsum("...ji,...j->...i", rot, np.asarray(p0, dtype=float) - c)  # R^T (p - c)
    b = np.einsum("...ji,...j->...i", rot, np.asarray(p1, dtype=float) - c)
    return segment_aabb_distance(a, b, half_extents) - np.asarray(radius)

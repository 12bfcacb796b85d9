"""Open paths: one Line, arc or spline each, and where a path is cut into several.

``fit_line_or_curve`` makes a path a ``Line`` when it has 2-3 vertices or no vertex is
farther than ``line_tolerance_cubes * l`` from its chord; else a circular arc through both
end points when no vertex is farther than ``arc_tolerance_cubes * l`` from it (beyond the
paper); else a cubic B-spline (``fit_open_spline``). Paths that are not one line or arc are
first cut at their sharp turns (``find_corners``); with ``split_smooth``, chains of lines
and arcs are also cut into those pieces (``chains.split_lines_arcs``). A ``Segment`` is
one piece of the graph fitted as one curve.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..constants import (
    ARC_FIT_TOLERANCE_CUBES,
    CORNER_ANGLE_DEGREES,
    CORNER_WINDOW_VERTICES,
    LINE_FIT_TOLERANCE_CUBES,
    SPLINE_MAX_DEVIATION_CUBES,
)
from ..values.curves import Curve, Line
from ..values.grid import cube_size
from .arcs import fit_arcs as _fit_arcs
from .circles import _arc_from_fit, _length_agrees, fit_circle
from .splines import fit_open_spline

__all__ = [
    "Segment",
    "fit_line_or_curve",
    "fit_lines_or_curves",
    "find_corners",
    "find_open_corners",
    "is_degenerate",
]


class Segment(NamedTuple):
    """A piece of the PWL graph fitted as one curve.

    Attributes:
        vertices: (K,) int64 graph vertex indices in order; for an open segment the ends
            may be the same vertex (a loop hanging off a junction or a corner).
        closed: True for a closed loop without junctions or corners (first not repeated).
    """

    vertices: np.ndarray
    closed: bool


def fit_line_or_curve(
    points: np.ndarray,
    *,
    resolution: int,
    line_tolerance_cubes: float = LINE_FIT_TOLERANCE_CUBES,
    arc_tolerance_cubes: float = ARC_FIT_TOLERANCE_CUBES,
    fit_arcs: bool = True,
    knot_ratio: float = 0.5,
    allow_spline: bool = True,
) -> Curve | None:
    """Fit one open path (``points[0]``, ``points[-1]`` kept exactly as its ends).

    Args:
        points: (K, 3) float64 path vertices, K >= 2. When ``points[0] == points[-1]`` the
            path is a loop hanging off a junction: a full circle through it or a clamped
            closed spline.
        resolution: grid resolution r (tolerances are in cube edges l = 2 / r).
        allow_spline: False returns None where the path is neither a line nor an arc.

    Returns:
        Line, Circle (arc or full) or BSpline; None for a degenerate path (zero length).
    """
    return fit_lines_or_curves(
        [points],
        resolution=resolution,
        line_tolerance_cubes=line_tolerance_cubes,
        arc_tolerance_cubes=arc_tolerance_cubes,
        fit_arcs=fit_arcs,
        knot_ratio=knot_ratio,
        allow_spline=allow_spline,
    )[0]


def fit_lines_or_curves(
    paths: list[np.ndarray],
    *,
    resolution: int,
    line_tolerance_cubes: float = LINE_FIT_TOLERANCE_CUBES,
    arc_tolerance_cubes: float = ARC_FIT_TOLERANCE_CUBES,
    fit_arcs: bool = True,
    knot_ratio: float = 0.5,
    allow_spline: bool = True,
) -> list[Curve | None]:
    """``fit_line_or_curve`` of each path, the open paths' arc fits done together
    (``fit.arcs.fit_arcs``: one Newton iteration serves them all)."""
    l = cube_size(resolution)
    tol = arc_tolerance_cubes * l
    out: list[Curve | None] = [None] * len(paths)
    if not paths:
        return out
    pts_of = [np.asarray(p, dtype=np.float64) for p in paths]
    closed, clen, dev = _chord_deviations(pts_of)
    sizes = np.array([len(p) for p in pts_of])
    line = ~closed & (clen >= 1e-12) & ((sizes <= 3) | (dev <= line_tolerance_cubes * l))
    for i in np.flatnonzero(line):
        out[i] = Line(pts_of[i][0], pts_of[i][-1])
    # neither degenerate nor a line
    todo = [int(i) for i in np.flatnonzero(np.where(closed, sizes >= 4, ~line & (clen >= 1e-12)))]
    fits: dict[int, object] = {}
    if fit_arcs:
        hanging = [i for i in todo if closed[i]]
        for i in hanging:  # a loop off a junction: a circle through that one point
            try:
                fits[i] = fit_circle(pts_of[i][:-1], through=pts_of[i][:1], max_distance=tol)
            except (np.linalg.LinAlgError, ValueError):
                fits[i] = None
        spans = [i for i in todo if i not in fits]
        try:
            arcs = _fit_arcs([(pts_of[i], pts_of[i][0], pts_of[i][-1]) for i in spans],
                             max_distance=tol)
        except (np.linalg.LinAlgError, ValueError):  # then one at a time
            arcs = [_safe_arc(pts_of[i], tol) for i in spans]
        fits.update(zip(spans, arcs, strict=True))
    for i in todo:
        pts = pts_of[i]
        cf = fits.get(i)
        if cf is not None and np.isfinite(cf.radius) and cf.radius < 1e3:
            if cf.distances.max() <= tol:
                arc = _arc_from_fit(cf, pts, closed=bool(closed[i]))
                if arc is not None and _length_agrees(arc, pts, l):
                    out[i] = arc
                    continue
        if allow_spline:
            out[i] = fit_open_spline(pts, knot_ratio=knot_ratio,
                                     tolerance=SPLINE_MAX_DEVIATION_CUBES * l)
    return out


def _chord_deviations(paths: list[np.ndarray]):
    """For each path (K >= 2 points): (whether its ends are the same point, its chord's
    length, the largest distance of a vertex from the chord), all paths at once."""
    sizes = np.array([len(p) for p in paths])
    first = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    pts = np.concatenate(paths)
    a, b = pts[first], pts[first + sizes - 1]
    closed = (a == b).all(axis=1)
    chord = b - a
    clen = np.linalg.norm(chord, axis=1)
    row = np.repeat(np.arange(len(paths)), sizes)
    rel = pts - a[row]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.clip(np.einsum("ij,ij->i", rel, chord[row]) / (clen**2)[row], 0.0, 1.0)
    off = np.linalg.norm(rel - np.nan_to_num(t)[:, None] * chord[row], axis=1)
    return closed, clen, np.maximum.reduceat(off, first)


def is_degenerate(points: np.ndarray) -> bool:
    """True for an open path no curve is fitted to: a loop off a junction of under 4
    vertices, or a path whose ends (not the same point) are under 1e-12 apart."""
    a, b = points[0], points[-1]
    if np.array_equal(a, b):
        return len(points) < 4
    return float(np.linalg.norm(b - a)) < 1e-12


def _safe_arc(pts: np.ndarray, tol: float):
    try:
        return fit_circle(pts, through=np.stack([pts[0], pts[-1]]), max_distance=tol)
    except (np.linalg.LinAlgError, ValueError):
        return None


def find_corners(
    points: np.ndarray,
    *,
    closed: bool = False,
    angle_degrees: float = CORNER_ANGLE_DEGREES,
    window: int = CORNER_WINDOW_VERTICES,
) -> np.ndarray:
    """Indices of sharp turns along a polyline (where one curve meets another at G0).

    The turn at vertex i is the angle between ``p[i] - p[i - w]`` and ``p[i + w] - p[i]``
    (w = ``window``); a corner is the vertex of largest turn in each run of turns above
    ``angle_degrees``. Corners keep at least w vertices from each other and, for an open
    polyline, from its ends. A smooth bend turns by about ``2 w l / R`` over the window,
    so at the defaults (45 degrees, w = 2) bends of radius under ~2.5 l read as corners
    (only paths that are not one line or arc are searched).

    Args:
        points: (K, 3) float64 polyline vertices (a closed loop: first not repeated).

    Returns:
        (C,) int64 sorted vertex indices.
    """
    pts = np.asarray(points, dtype=np.float64)
    k = len(pts)
    w = max(int(window), 1)
    if (closed and k < 2 * w + 2) or (not closed and k < 2 * w + 1):
        return np.zeros(0, dtype=np.int64)
    idx = np.arange(k) if closed else np.arange(w, k - w)
    ang = _turns(pts[idx] - pts[(idx - w) % k], pts[(idx + w) % k] - pts[idx])
    return _pick_corners(ang, idx, k, w, closed, angle_degrees)


def find_open_corners(
    paths: list[np.ndarray],
    *,
    angle_degrees: float = CORNER_ANGLE_DEGREES,
    window: int = CORNER_WINDOW_VERTICES,
) -> list[np.ndarray]:
    """``find_corners`` of each open polyline, the turns of all measured at once (the same
    values, path by path)."""
    w = max(int(window), 1)
    out = [np.zeros(0, dtype=np.int64) for _ in paths]
    long = [i for i, p in enumerate(paths) if len(p) >= 2 * w + 1]
    if not long:
        return out
    pts = [np.asarray(paths[i], dtype=np.float64) for i in long]
    ang = _turns(np.concatenate([p[w:-w] - p[: -2 * w] for p in pts]),
                 np.concatenate([p[2 * w :] - p[w:-w] for p in pts]))
    ends = np.cumsum([len(p) - 2 * w for p in pts])
    for i, p, turn in zip(long, pts, np.split(ang, ends[:-1]), strict=True):
        if (turn > angle_degrees).any():
            out[i] = _pick_corners(turn, np.arange(w, len(p) - w), len(p), w, False,
                                   angle_degrees)
    return out


def _turns(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The angle (degrees) between rows of a and b; 0 where either is zero."""
    na, nb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
    ok = (na > 0) & (nb > 0)
    cos = np.einsum("ij,ij->i", a, b) / np.where(ok, na * nb, 1.0)
    return np.where(ok, np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))), 0.0)


def _pick_corners(ang, idx, k: int, w: int, closed: bool, angle_degrees: float) -> np.ndarray:
    """The vertex of largest turn in each run of turns above ``angle_degrees``, at least
    w vertices apart (see ``find_corners``)."""
    cand = ang > angle_degrees
    if not cand.any():
        return np.zeros(0, dtype=np.int64)
    chosen: list[int] = []
    for i in np.argsort(-ang, kind="stable"):
        if not cand[i]:
            break
        vi = int(idx[i])
        sep = [min(abs(vi - c), k - abs(vi - c)) if closed else abs(vi - c) for c in chosen]
        if all(d >= w for d in sep):
            chosen.append(vi)
    return np.array(sorted(chosen), dtype=np.int64)

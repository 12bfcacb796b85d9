"""Cubic least-squares B-splines of open paths and closed loops (Sec. A.2).

An open path's spline (``fit_open_spline``) lives on a chord-length parameter in [0, 1]
with ``round(knot_ratio * K)`` uniform interior knots for K vertices (the paper: half),
fewer where the Schoenberg-Whitney condition needs it (every knot span holds a vertex) or
where the fit strays from the polyline through the vertices (a point of the spline farther
than ``tolerance`` from its segments: a cube on a grid, ``SPLINE_MAX_DEVIATION_CUBES``;
then the polyline itself, each edge sampled 4 times, is fitted); its end points are fixed
exactly (heavy end weights, then the end control points set to the end points). A closed
loop's spline (``fit_closed_spline``) is periodic, with uniform knots, held to its polygon
the same way.
"""

from __future__ import annotations

import numpy as np

from ..values.curves import BSpline

__all__ = ["fit_open_spline", "fit_closed_spline"]

#: Relative weight of the end points in the least-squares spline fit (they are then snapped).
_END_WEIGHT = 1e4
#: ``_overshoots`` measures samples against all segments in blocks of about this many pairs.
_PAIR_BLOCK = 1 << 16


def _chord_parameters(points: np.ndarray, *, closed: bool = False) -> np.ndarray:
    """Chord-length parameters in [0, 1] (closed: in [0, 1), the closing chord counted)."""
    pts = np.vstack([points, points[:1]]) if closed else points
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return np.linspace(0.0, 1.0, len(points), endpoint=not closed)
    u = s / s[-1]
    return u[:-1] if closed else u


def fit_open_spline(points: np.ndarray, *, knot_ratio: float = 0.5,
                    tolerance: float | None = None) -> BSpline:
    """Cubic least-squares B-spline through the ends of an open polyline.

    Args:
        points: (K, 3) float64, K >= 4; ``points[0]`` and ``points[-1]`` are kept exactly
            as the first and last control points (the spline passes through them).
        knot_ratio: interior knots per vertex (the paper: 0.5).
        tolerance: how far (frame units) the spline may stray from the polyline's
            segments; None: the longest gap between consecutive points.

    Returns:
        BSpline of degree 3 on [0, 1], clamped.

    Raises:
        ValueError: fewer than 4 points.
    """

    pts = np.asarray(points, dtype=np.float64)
    k = len(pts)
    if k < 4:
        raise ValueError(f"a cubic spline needs at least 4 points, got {k}")
    n_start = min(int(round(knot_ratio * k)), k - 4)
    spline, ok = _lsq_cubic(pts, n_start, tolerance=tolerance)
    if not ok:
        # ill-posed on the vertices alone: fit the polyline itself (each edge sampled)
        f = np.linspace(0.0, 1.0, 5)[:-1]
        dense = np.vstack(
            [
                (pts[:-1, None] + f[None, :, None] * np.diff(pts, axis=0)[:, None]).reshape(-1, 3),
                pts[-1:],
            ]
        )
        dense_spline, _ = _lsq_cubic(dense, n_start, check=pts, tolerance=tolerance)
        spline = dense_spline if dense_spline is not None else spline
    if spline is None:  # pragma: no cover - n_int = 0 with K >= 4 always works
        raise ValueError("spline fit failed")
    c = np.array(spline.c, dtype=np.float64)
    c[0] = pts[0]
    c[-1] = pts[-1]
    return BSpline(np.asarray(spline.t, dtype=np.float64), c, 3)


def _lsq_cubic(pts: np.ndarray, n_start: int, *, check: np.ndarray | None = None,
               tolerance: float | None = None):
    """(clamped cubic LSQ spline or None, ok) with the most interior knots <= n_start that
    keeps every knot span non-empty and does not overshoot ``check`` (default: pts)."""
    from scipy.interpolate import make_lsq_spline

    check = pts if check is None else check
    k = len(pts)
    u = _chord_parameters(pts)
    # strictly increasing parameters (duplicate points would break the fit)
    u = np.maximum.accumulate(u + np.arange(k) * 1e-12)
    u = (u - u[0]) / (u[-1] - u[0])
    w = np.ones(k)
    w[0] = w[-1] = _END_WEIGHT
    spline = None
    for n_int in range(max(n_start, 0), -1, -1):
        inner = np.linspace(0, 1, n_int + 2)
        # every knot span must hold a data site (a sufficient, stricter Schoenberg-Whitney)
        if n_int > 0 and _empty_span(u, inner):
            continue
        t = np.concatenate([[0.0] * 3, inner, [1.0] * 3])
        try:
            cand = make_lsq_spline(u, pts, t, k=3, w=w)
        except (np.linalg.LinAlgError, ValueError):
            continue
        if not np.all(np.isfinite(cand.c)):
            continue
        spline = cand
        if not _overshoots(cand(np.linspace(0, 1, 8 * len(check))), check, tolerance):
            return spline, True
    return spline, False


def fit_closed_spline(points: np.ndarray, *, knot_ratio: float = 0.5,
                      tolerance: float | None = None) -> BSpline:
    """Periodic cubic least-squares B-spline of a closed loop.

    Args:
        points: (K, 3) float64 loop vertices in order (first not repeated), K >= 3.
        knot_ratio: control points per vertex (the paper: half the vertex count).
        tolerance: as for ``fit_open_spline``, from the closed polygon.

    Returns:
        BSpline with ``periodic=True`` on [0, 1]: uniform knots, the last 3 control points
        repeating the first 3, so the curve closes with C2 continuity. Where no periodic
        fit stays near the points (very short loops), a clamped spline that starts and
        ends at ``points[0]`` (``periodic=False``).
    """
    from scipy.interpolate import BSpline as _SciBSpline

    pts = np.asarray(points, dtype=np.float64)
    k = len(pts)
    m0 = max(4, min(int(round(knot_ratio * k)), k))
    u = _chord_parameters(pts, closed=True)
    out = None
    for m in range(m0, 3, -1):
        t = np.arange(-3, m + 4, dtype=np.float64) / m
        dm = _SciBSpline.design_matrix(u, t, 3).toarray()  # (K, m + 3)
        folded = dm[:, :m].copy()
        folded[:, :3] += dm[:, m:]
        c, *_ = np.linalg.lstsq(folded, pts, rcond=None)
        out = BSpline(t, np.vstack([c, c[:3]]), 3, periodic=True)
        if not _overshoots(out.evaluate(np.linspace(0, 1, 8 * k)), pts, tolerance, closed=True):
            return out
    # too few vertices for a well-posed periodic fit: a clamped spline closed at pts[0]
    return fit_open_spline(np.vstack([pts, pts[:1]]), knot_ratio=knot_ratio, tolerance=tolerance)


def _empty_span(u: np.ndarray, edges: np.ndarray) -> bool:
    """True when a span ``[edges[j], edges[j + 1])`` (the last one closed) holds no ``u``
    (``np.histogram``'s bins, counted without its overhead)."""
    j = np.minimum(np.searchsorted(edges, u, side="right") - 1, len(edges) - 2)
    hit = np.zeros(len(edges) - 1, dtype=bool)
    hit[j[j >= 0]] = True
    return not bool(hit.all())


def _overshoots(samples: np.ndarray, pts: np.ndarray, tolerance: float | None = None, *,
                closed: bool = False) -> bool:
    """True when a fitted curve strays from its data: a sample farther than ``tolerance``
    (None: the longest gap between consecutive data points) from the polyline through
    ``pts`` (its segments, not only its vertices).

    ``samples`` are the curve at uniform parameters over [0, 1], the chord-length
    parameters of ``pts``: each is first measured against the segments beside its
    parameter, and only those farther than the tolerance from all of them against every
    segment (the same answer as measuring all pairs)."""
    seq = np.vstack([pts, pts[:1]]) if closed else pts
    a, d = seq[:-1], np.diff(seq, axis=0)
    gap = float(np.linalg.norm(d, axis=1).max()) if tolerance is None else float(tolerance)
    u = _chord_parameters(pts, closed=closed)
    at = np.searchsorted(u, np.linspace(0.0, 1.0, len(samples))) - 1
    n = len(a)
    near = (at[:, None] + np.arange(-1, 3)[None, :]) % n if closed else \
        np.clip(at[:, None] + np.arange(-1, 3)[None, :], 0, n - 1)
    far = _segment_squares(samples, a[near], d[near]).min(axis=1) > gap * gap
    if not far.any():
        return False
    rows = samples[far]
    step = max(1, _PAIR_BLOCK // n)  # (rows, n, 3) blocks of at most about _PAIR_BLOCK pairs
    for s in range(0, len(rows), step):
        block = rows[s : s + step]
        every = np.broadcast_to(np.arange(n), (len(block), n))
        if _segment_squares(block, a[every], d[every]).min(axis=1).max() > gap * gap:
            return True
    return False


def _segment_squares(p: np.ndarray, a: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Squared distances from points ``p`` (M, 3) to segments ``a + t d``, t in [0, 1]
    (``a``, ``d``: (M, S, 3)): (M, S)."""
    w = p[:, None, :] - a
    dd = np.maximum((d * d).sum(axis=2), 1e-300)
    t = np.clip((w * d).sum(axis=2) / dd, 0.0, 1.0)
    r = w - t[..., None] * d
    return (r * r).sum(axis=2)

"""Circles through both ends of a path (the arc test of every open path), many at once.

``fit_arcs`` fits each path's least-squares circle through its two end points: the plane
holds the chord and is otherwise the PCA plane, and in it the centre ``(0, s)`` on the
chord's bisector minimises the radial residuals (``_arc_offsets``: Newton's method, run
on all paths together so that its per-iteration cost is shared). ``fit_circle(points,
through=(a, b))`` is the one-path case.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..curves import cross3
from .circles import CircleFit, _any_perpendicular, _circle_distances, _pca_normal

__all__ = ["fit_arcs"]


class _ChordFrame(NamedTuple):
    """A path's plane through its chord: midpoint ``m``, unit chord ``cu``, in-plane
    perpendicular ``u``, normal ``n``, half chord ``h`` and the points' in-plane
    coordinates ``(qx, qy)`` (the centre is ``m + s u``)."""

    m: np.ndarray
    cu: np.ndarray
    u: np.ndarray
    n: np.ndarray
    h: float
    qx: np.ndarray
    qy: np.ndarray


def _chord_frame(pts: np.ndarray, a: np.ndarray, b: np.ndarray) -> _ChordFrame:
    _, _, normal = _pca_normal(pts)
    chord = b - a
    h = np.linalg.norm(chord) / 2.0
    cu = chord / (2 * h)
    n = normal - (normal @ cu) * cu
    n = n / np.linalg.norm(n) if np.linalg.norm(n) > 1e-9 else _any_perpendicular(cu)
    m = (a + b) / 2.0
    u = cross3(n, cu)
    rel = pts - m
    return _ChordFrame(m, cu, u, n, float(h), rel @ cu, rel @ u)


def _start(f: _ChordFrame) -> float:
    """The circle through both ends and the point farthest from the chord."""
    k = int(np.argmax(np.abs(f.qy)))
    qx, qy, h = f.qx[k], f.qy[k], f.h
    return float((qx**2 + qy**2 - h**2) / (2 * qy)) if abs(qy) > 1e-12 else 1e3


def _arc_offsets(qx: np.ndarray, qy: np.ndarray, row: np.ndarray, h: np.ndarray,
                 s0: np.ndarray, *, iterations: int = 30) -> np.ndarray:
    """For each row p (points ``(qx[i], qy[i])`` with ``row[i] == p``), the centre offset
    ``s[p]`` of the circle through ``(+-h[p], 0)`` nearest to its points in the
    least-squares sense (radial residuals), from ``s0[p]``.

    Newton's method on each row's cost with its exact second derivative (a Gauss-Newton
    step where that is not positive) and step halving: a few iterations where plain
    Gauss-Newton, whose rate is the size of the residuals, takes tens. A row stops at a
    Newton step under 1e-7 of its scale (the next would be ~1e-14), where rounding keeps
    its cost from falling, or where ``|s|`` passes ``1e6 h`` (points on the chord's line:
    the circle is that line).
    """
    n_rows = len(h)
    s = np.asarray(s0, dtype=np.float64).copy()
    qx2 = qx * qx

    def sums(x: np.ndarray) -> np.ndarray:
        return np.bincount(row, weights=x, minlength=n_rows)

    def residuals(s: np.ndarray):
        dy = qy - s[row]
        rho = np.hypot(qx, dy)
        rad = np.hypot(h, s)
        r = rho - rad[row]
        return r, rho, rad, dy, sums(r * r)

    r, rho, rad, dy, cost = residuals(s)
    active = np.ones(n_rows, dtype=bool)
    for _ in range(iterations):
        scale = h + np.abs(s)
        safe = np.where(rho > 0, rho, 1.0)
        jac = -dy / safe - (s / rad)[row]
        grad, jj = sums(jac * r), sums(jac * jac)
        hess = jj + sums(r * qx2 / safe**3) - sums(r) * h * h / rad**3
        newton = hess > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(newton, -grad / hess, np.where(jj > 0, -grad / jj, 0.0))
        active &= np.isfinite(step) & (np.abs(step) > 1e-13 * scale)
        if not active.any():
            break
        pending = active.copy()  # rows still looking for a step that lowers the cost
        taken = np.zeros(n_rows, dtype=bool)
        for _ in range(20):
            sn = np.where(pending, s + step, s)
            rn, rhon, radn, dyn, cn = residuals(sn)
            ok = pending & np.isfinite(cn) & (cn <= cost)
            if ok.any():
                take = ok[row]
                r, rho = np.where(take, rn, r), np.where(take, rhon, rho)
                dy = np.where(take, dyn, dy)
                s, rad, cost = np.where(ok, sn, s), np.where(ok, radn, rad), np.where(ok, cn, cost)
                taken |= ok
            pending &= ~ok
            stuck = pending & (np.abs(step) <= 1e-9 * scale)  # the minimum up to rounding
            active &= ~stuck
            pending &= ~stuck
            if not pending.any():
                break
            step = np.where(pending, step / 2.0, step)
        active &= ~pending  # no step lowered the cost
        done = taken & newton & (np.abs(step) <= 1e-7 * scale)
        active &= ~done & ~(np.abs(s) > 1e6 * h)
        if not active.any():
            break
    return s


def fit_arcs(
    paths: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
    *,
    max_distance: float | None = None,
) -> list[CircleFit | None]:
    """Least-squares circles through two given points each, fitted together.

    Args:
        paths: ``(points (K, 3), a (3,), b (3,))`` per circle, K >= 3, ``a != b``: the
            circle passes through a and b, its plane holds them.
        max_distance: None (no fit) for a path with a point farther than this from its
            circle's plane, so from the circle whatever its radius (a cheap test before
            the refinement: many paths tried as arcs are not planar).

    Returns:
        A CircleFit (3D ``distances`` and ``error``) or None per path, in order.
    """
    frames: list[_ChordFrame | None] = []
    for pts, a, b in paths:
        f = _chord_frame(np.asarray(pts, dtype=np.float64), a, b)
        if max_distance is not None:
            off = (np.asarray(pts, dtype=np.float64) - f.m) @ f.n
            if float(np.abs(off).max()) > max_distance + 1e-12:  # margin: rounding
                f = None
        frames.append(f)
    live = [i for i, f in enumerate(frames) if f is not None]
    out: list[CircleFit | None] = [None] * len(paths)
    if not live:
        return out
    fs = [frames[i] for i in live]
    row = np.repeat(np.arange(len(fs)), [len(f.qx) for f in fs])
    h = np.array([f.h for f in fs])
    s = _arc_offsets(np.concatenate([f.qx for f in fs]), np.concatenate([f.qy for f in fs]),
                     row, h, np.array([_start(f) for f in fs]))
    for i, f, si, hi in zip(live, fs, s.tolist(), h.tolist(), strict=True):
        pts = np.asarray(paths[i][0], dtype=np.float64)
        center = f.m + si * f.u
        radius = float(np.hypot(hi, si))
        dist = _circle_distances(pts, center, f.n, radius)
        out[i] = CircleFit(center, f.n, radius, dist, float(np.mean(dist**2)))
    return out

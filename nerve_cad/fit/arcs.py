"""Circles through both ends of a path (the arc test of every open path), many at once.

``fit_arcs`` fits each path's least-squares circle through its two end points: the plane
holds the chord and is otherwise the PCA plane, and in it the centre ``(0, s)`` on the
chord's bisector minimises the radial residuals (``_arc_offsets``: Newton's method, run
on all paths together so that its per-iteration cost is shared). ``fit_circle(points,
through=(a, b))`` is the one-path case.
"""

from __future__ import annotations

import numpy as np

from .circles import CircleFit, _any_perpendicular

__all__ = ["fit_arcs"]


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
    out: list[CircleFit | None] = [None] * len(paths)
    if not paths:
        return out
    counts = np.array([len(p[0]) for p in paths])
    row = np.repeat(np.arange(len(paths)), counts)
    pts = np.concatenate([np.asarray(p[0], dtype=np.float64) for p in paths])
    ends = np.asarray([(p[1], p[2]) for p in paths], dtype=np.float64)  # (P, 2, 3)

    def sums(x: np.ndarray) -> np.ndarray:
        return np.bincount(row, weights=x, minlength=len(paths))

    # PCA planes: the smallest eigenvector of each path's covariance (one batched eigh)
    c = np.stack([sums(pts[:, k]) for k in range(3)], axis=1) / counts[:, None]
    rel = pts - c[row]
    outer = (rel[:, :, None] * rel[:, None, :]).reshape(-1, 9)
    cov = np.stack([sums(outer[:, k]) for k in range(9)], axis=1).reshape(-1, 3, 3)
    normal = np.linalg.eigh(cov)[1][:, :, 0]
    # the plane through the chord nearest to it
    chord = ends[:, 1] - ends[:, 0]
    h = np.linalg.norm(chord, axis=1) / 2.0
    cu = chord / (2.0 * h[:, None])
    n = normal - np.einsum("ij,ij->i", normal, cu)[:, None] * cu
    n_len = np.linalg.norm(n, axis=1)
    for i in np.flatnonzero(n_len <= 1e-9):  # the PCA normal along the chord
        n[i], n_len[i] = _any_perpendicular(cu[i]), 1.0
    n = n / n_len[:, None]
    m = ends.mean(axis=1)
    u = np.cross(n, cu)
    rel = pts - m[row]
    qx = np.einsum("ij,ij->i", rel, cu[row])
    qy = np.einsum("ij,ij->i", rel, u[row])  # in-plane coordinates; the centre is (0, s)
    live = np.ones(len(paths), dtype=bool)
    if max_distance is not None:
        off = np.zeros(len(paths))
        np.maximum.at(off, row, np.abs(np.einsum("ij,ij->i", rel, n[row])))
        live = off <= max_distance + 1e-12  # margin: rounding
    # start: the circle through both ends and the point farthest from the chord
    far = np.zeros(len(paths))
    np.maximum.at(far, row, np.abs(qy))
    first = np.flatnonzero(np.abs(qy) == far[row])
    k = first[np.unique(row[first], return_index=True)[1]]
    with np.errstate(divide="ignore", invalid="ignore"):
        s0 = np.where(np.abs(qy[k]) > 1e-12, (qx[k] ** 2 + qy[k] ** 2 - h**2) / (2 * qy[k]), 1e3)
    take = live[row]
    sub = np.cumsum(live) - 1  # row index among the live paths
    s = np.zeros(len(paths))
    if live.any():
        s[live] = _arc_offsets(qx[take], qy[take], sub[row[take]], h[live], s0[live])
    center = m + s[:, None] * u
    radius = np.hypot(h, s)
    d = pts - center[row]
    z = np.einsum("ij,ij->i", d, n[row])
    rho = np.linalg.norm(d - z[:, None] * n[row], axis=1)
    dist = np.hypot(rho - radius[row], z)
    error = sums(dist**2) / counts
    parts = np.split(dist, np.cumsum(counts)[:-1])
    for i in np.flatnonzero(live):
        out[i] = CircleFit(center[i], n[i], float(radius[i]), parts[i], float(error[i]))
    return out

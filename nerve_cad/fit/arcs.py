"""Circles through both ends of a path (the arc test of every open path), many at once.

``fit_arcs`` fits each path's least-squares circle through its two end points: the plane
holds the chord and is otherwise the PCA plane, and in it the centre ``(0, s)`` on the
chord's bisector minimises the radial residuals (``_arc_offsets``: Newton's method, run
on all paths together so that its per-iteration cost is shared). ``fit_circle(points,
through=(a, b))`` is the one-path case. ``fit_loops`` is ``fit_circle`` (no point to pass
through) of many closed loops at once, the circle test of every loop.
"""

from __future__ import annotations

import numpy as np

from .circles import CircleFit, _any_perpendicular

__all__ = ["fit_arcs", "fit_loops"]


class _Rows:
    """Many point sets as the rows of one array: ``pts`` (sum K, 3), ``row`` (each point's
    set), ``counts`` (K per set), and per-set sums of a per-point quantity."""

    def __init__(self, point_sets):
        self.counts = np.array([len(p) for p in point_sets])
        self.n = len(point_sets)
        self.row = np.repeat(np.arange(self.n), self.counts)
        self.pts = np.concatenate([np.asarray(p, dtype=np.float64) for p in point_sets])

    def sums(self, x: np.ndarray) -> np.ndarray:
        return np.bincount(self.row, weights=x, minlength=self.n)

    def planes(self):
        """(centroids (S, 3), points minus their centroid, eigenvectors (S, 3, 3) of each
        set's covariance, ascending: column 0 is the PCA plane's normal)."""
        c = np.stack([self.sums(self.pts[:, k]) for k in range(3)], axis=1)
        c = c / self.counts[:, None]
        rel = self.pts - c[self.row]
        outer = (rel[:, :, None] * rel[:, None, :]).reshape(-1, 9)
        cov = np.stack([self.sums(outer[:, k]) for k in range(9)], axis=1).reshape(-1, 3, 3)
        return c, rel, np.linalg.eigh(cov)[1]

    def fits(self, center, normal, radius) -> tuple[list[np.ndarray], np.ndarray]:
        """(3D distance of each point to its set's circle, per set; mean squared one)."""
        row = self.row
        d = self.pts - center[row]
        z = np.einsum("ij,ij->i", d, normal[row])
        rho = np.linalg.norm(d - z[:, None] * normal[row], axis=1)
        dist = np.hypot(rho - radius[row], z)
        return np.split(dist, np.cumsum(self.counts)[:-1]), self.sums(dist**2) / self.counts


def _arc_offsets(qx: np.ndarray, qy: np.ndarray, row: np.ndarray, h: np.ndarray,
                 s0: np.ndarray, *, iterations: int = 30) -> np.ndarray:
    """For each row p (points ``(qx[i], qy[i])`` with ``row[i] == p``), the centre offset
    ``s[p]`` of the circle through ``(+-h[p], 0)`` nearest to its points in the
    least-squares sense (radial residuals), from ``s0[p]``.

    Newton's method on each row's cost with its exact second derivative (a Gauss-Newton
    step where that is not positive) and step halving, in the circle's bulge ``b``: the
    height over the chord where it crosses the chord's bisector nearer the chord
    (``s = (b^2 - h^2) / (2 b)``, ``|b| <= h``). A shallow arc's residuals are nearly
    linear in b, so a few iterations suffice where steps in s, whose scale grows with the
    radius, take tens. A row stops at a Newton step under 1e-7 of its scale (the next would be
    ~1e-14), where rounding keeps its cost from falling, or where ``|b|`` falls under
    ``5e-7 h`` (``|s|`` past ``1e6 h``: points on the chord's line, the circle is that
    line).
    """
    n_rows = len(h)
    s0 = np.asarray(s0, dtype=np.float64)
    qx2 = qx * qx

    def sums(x: np.ndarray) -> np.ndarray:
        return np.bincount(row, weights=x, minlength=n_rows)

    def offset(b: np.ndarray) -> np.ndarray:
        return (b * b - h * h) / (2.0 * b)

    def residuals(b: np.ndarray):
        s = offset(b)
        dy = qy - s[row]
        rho = np.hypot(qx, dy)
        rad = np.hypot(h, s)
        r = rho - rad[row]
        return r, rho, rad, dy, sums(r * r)

    def nearer(b: np.ndarray) -> np.ndarray:
        """The circle's crossing of the bisector nearer the chord (the two are b and
        -h^2 / b): every circle once, lines at b = 0 only."""
        return np.where(np.abs(b) > h, -h * h / b, b)

    b = s0 - np.where(s0 >= 0, 1.0, -1.0) * np.hypot(h, s0)  # the nearer crossing
    flat = np.abs(b) < 5e-7 * h  # a line from the start: s0 is returned
    b = np.where(flat, h, b)
    active = ~flat
    r, rho, rad, dy, cost = residuals(b)
    for _ in range(iterations):
        s = offset(b)
        scale = h + np.abs(b)
        safe = np.where(rho > 0, rho, 1.0)
        jac = -dy / safe - (s / rad)[row]
        grad, jj = sums(jac * r), sums(jac * jac)
        hess = jj + sums(r * qx2 / safe**3) - sums(r) * h * h / rad**3
        ds = (b * b + h * h) / (2.0 * b * b)  # ds/db, and its derivative -h^2 / b^3
        grad, jj, hess = grad * ds, jj * ds * ds, hess * ds * ds - grad * h * h / b**3
        newton = hess > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(newton, -grad / hess, np.where(jj > 0, -grad / jj, 0.0))
        active &= np.isfinite(step) & (np.abs(step) > 1e-13 * scale)
        if not active.any():
            break
        pending = active.copy()  # rows still looking for a step that lowers the cost
        taken = np.zeros(n_rows, dtype=bool)
        for _ in range(20):
            bn = np.where(pending, nearer(b + step), b)
            rn, rhon, radn, dyn, cn = residuals(bn)
            ok = pending & np.isfinite(cn) & (cn <= cost)
            if ok.any():
                take = ok[row]
                r, rho = np.where(take, rn, r), np.where(take, rhon, rho)
                dy = np.where(take, dyn, dy)
                b, rad, cost = np.where(ok, bn, b), np.where(ok, radn, rad), np.where(ok, cn, cost)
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
        active &= ~done & ~(np.abs(b) < 5e-7 * h)
        if not active.any():
            break
    return np.where(flat, s0, offset(b))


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
    rows = _Rows([p[0] for p in paths])
    row, pts = rows.row, rows.pts
    ends = np.asarray([(p[1], p[2]) for p in paths], dtype=np.float64)  # (P, 2, 3)
    # PCA planes: the smallest eigenvector of each path's covariance (one batched eigh)
    normal = rows.planes()[2][:, :, 0]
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
    # start: the algebraic fit, whose residual |q - (0, s)|^2 - R^2 is linear in s (closed
    # form, near the geometric one where the points lie near a circle); 1e3 (nearly a
    # line) where every point lies on the chord's line
    yy = rows.sums(qy * qy)
    with np.errstate(divide="ignore", invalid="ignore"):
        s0 = rows.sums(qy * (qx * qx + qy * qy - h[row] ** 2)) / (2.0 * yy)
    s0 = np.where((yy > 1e-24) & np.isfinite(s0), s0, 1e3)
    take = live[row]
    sub = np.cumsum(live) - 1  # row index among the live paths
    s = np.zeros(len(paths))
    if live.any():
        s[live] = _arc_offsets(qx[take], qy[take], sub[row[take]], h[live], s0[live])
    center = m + s[:, None] * u
    radius = np.hypot(h, s)
    parts, error = rows.fits(center, n, radius)
    for i in np.flatnonzero(live):
        out[i] = CircleFit(center[i], n[i], float(radius[i]), parts[i], float(error[i]))
    return out


def fit_loops(loops: list[np.ndarray], *, max_distance: float | None = None
              ) -> list[CircleFit | None]:
    """``fit_circle(points, max_distance=...)`` of each closed loop, fitted together.

    The same steps as ``fit_circle`` without ``through``: PCA plane, algebraic (Kasa) fit
    in it, then Gauss-Newton on the centre and radius with step halving and its stopping
    rules, each loop on its own rows (a loop's result does not depend on the others').
    A loop whose normal equations are singular is fitted by ``fit_circle`` alone.

    Args:
        loops: (K, 3) float64 points per loop, K >= 3.
        max_distance: None (no fit) for a loop with a point farther than this from its
            PCA plane.
    """
    from .circles import fit_circle

    out: list[CircleFit | None] = [None] * len(loops)
    if not loops:
        return out
    rows = _Rows(loops)
    n_loops, row, sums = rows.n, rows.row, rows.sums
    c0, rel, vec = rows.planes()
    normal, b0, b1 = vec[:, :, 0], vec[:, :, 2], vec[:, :, 1]
    live = np.ones(n_loops, dtype=bool)
    if max_distance is not None:
        off = np.zeros(n_loops)
        np.maximum.at(off, row, np.abs(np.einsum("ij,ij->i", rel, normal[row])))
        live = off <= max_distance + 1e-12  # margin: rounding
    qx = np.einsum("ij,ij->i", rel, b0[row])
    qy = np.einsum("ij,ij->i", rel, b1[row])

    def solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            try:
                return np.linalg.solve(a, b[..., None])[..., 0]
            except np.linalg.LinAlgError:  # one singular system: each on its own
                x = np.full(b.shape, np.nan)
                for i in range(len(a)):
                    try:
                        x[i] = np.linalg.solve(a[i], b[i])
                    except np.linalg.LinAlgError:
                        pass
                return x

    # Kasa: x^2 + y^2 + D x + E y + F = 0 by its normal equations
    cols = (qx, qy, np.ones_like(qx))
    rhs = -(qx * qx + qy * qy)
    ata = np.stack([sums(a * b) for a in cols for b in cols], axis=1).reshape(-1, 3, 3)
    d, e, f = solve(ata, np.stack([sums(a * rhs) for a in cols], axis=1)).T
    x = np.stack([-d / 2.0, -e / 2.0, np.sqrt(np.maximum(d * d / 4 + e * e / 4 - f, 1e-24))],
                 axis=1)
    alone = ~np.all(np.isfinite(x), axis=1)

    def residuals(x: np.ndarray):
        dx, dy = qx - x[row, 0], qy - x[row, 1]
        rho = np.hypot(dx, dy)
        r = rho - x[row, 2]
        return r, dx, dy, rho, sums(r * r)

    r, dx, dy, rho, cost = residuals(x)
    active = live & ~alone
    for _ in range(30):
        safe = np.where(rho > 0, rho, 1.0)
        nx, ny = dx / safe, dy / safe
        jac = (-nx, -ny, -np.ones_like(r))
        jtj = np.stack([sums(a * b) for a in jac for b in jac], axis=1).reshape(-1, 3, 3)
        # Newton where its Hessian is positive definite: J^T J plus the residuals times
        # the centre's second derivatives of each distance, (I - n n^T) / rho
        w = r / safe
        hess = jtj.copy()
        hess[:, 0, 0] += sums(w * ny * ny)
        hess[:, 1, 1] += sums(w * nx * nx)
        hess[:, 0, 1] -= sums(w * nx * ny)
        hess[:, 1, 0] = hess[:, 0, 1]
        hess = np.where(active[:, None, None], hess, np.eye(3))  # the others: no step
        minor = hess[:, 0, 0] * hess[:, 1, 1] - hess[:, 0, 1] ** 2
        with np.errstate(invalid="ignore"):
            newton = (hess[:, 0, 0] > 0) & (minor > 0) & (np.linalg.det(hess) > 0)
        step = solve(np.where((active & ~newton)[:, None, None], jtj, hess),
                     -np.stack([sums(a * r) for a in jac], axis=1))
        bad = active & ~np.all(np.isfinite(step), axis=1)
        alone |= bad
        active &= ~bad
        if not active.any():
            break
        step = np.where(active[:, None], step, 0.0)
        pending = active.copy()
        for _ in range(20):
            xn = np.where(pending[:, None], x + step, x)
            rn, dxn, dyn, rhon, cn = residuals(xn)
            ok = pending & np.isfinite(cn) & (cn <= cost)
            if ok.any():
                # the stall test on the cost before the step, as _gauss_newton's
                active &= ~(ok & (cost - cn <= 1e-15 * np.maximum(cost, 1e-300)))
                take = ok[row]
                r, rho = np.where(take, rn, r), np.where(take, rhon, rho)
                dx, dy = np.where(take, dxn, dx), np.where(take, dyn, dy)
                x, cost = np.where(ok[:, None], xn, x), np.where(ok, cn, cost)
            pending &= ~ok
            tiny = pending & (np.abs(step).max(axis=1) <= 1e-12 * (1.0 + np.abs(x).max(axis=1)))
            active &= ~tiny
            pending &= ~tiny
            if not pending.any():
                break
            step = np.where(pending[:, None], step / 2.0, step)
        active &= ~pending  # 20 halvings without a lower cost: stop there
        if not active.any():
            break
    radius = np.abs(x[:, 2])
    center = c0 + x[:, :1] * b0 + x[:, 1:2] * b1
    parts, error = rows.fits(center, normal, radius)
    for i in range(n_loops):
        if not live[i]:
            continue
        if alone[i]:
            out[i] = fit_circle(np.asarray(loops[i], dtype=np.float64), max_distance=max_distance)
        else:
            out[i] = CircleFit(center[i], normal[i], float(radius[i]), parts[i], float(error[i]))
    return out

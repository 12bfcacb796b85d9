"""Open paths that are chains of lines and arcs (line-fillet-line, a slot's side), cut into them.

``split_lines_arcs`` finds where a path that is no single line or arc changes from one line
or arc to the next. Its tests run on many spans of a path at once (``_spans``): a line is a
span within the line tolerance of its chord; an arc is a span within the arc tolerance of
the circle through its two end vertices, in the plane through them and the span's mean
vertex, whose centre minimises the algebraic residual ``|p - c|^2 - R^2`` (closed form: the
centre's offset along the chord's bisector is linear in it). These are the tests of
``segments.fit_lines_or_curves`` with a closed-form circle in place of its least-squares
one; ``fit_curves`` then fits each piece with the exact tests, so a piece the closed form
misjudges is the other kind or a short spline, never wrong geometry.
"""

from __future__ import annotations

import numpy as np

from ..constants import (
    ARC_FIT_TOLERANCE_CUBES,
    LINE_FIT_TOLERANCE_CUBES,
    SMOOTH_SPLIT_G1_DEGREES,
    SMOOTH_SPLIT_MAX_PIECES,
    SMOOTH_SPLIT_MIN_VERTICES,
    STRAIGHT_RUN_MIN_VERTICES,
)
from ..values.grid import cube_size

__all__ = ["split_lines_arcs", "split_loop", "split_many", "straight_runs"]

#: How far (vertices) a greedy cut moves to find where the two pieces meet most tangentially.
_CUT_SHIFT = 3
#: Two arcs in a row whose turning axes (normals, oriented by the path) are within this
#: angle (degrees) turn the same way.
_SAME_TURN_DEGREES = 60.0

#: Ends tried at once for a piece of the greedy cut (doubled while the piece grows past them).
_WINDOW = 24

_NONE, _LINE, _ARC = 0, 1, 2


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (M, 3) arrays (``np.cross``'s values without its axis
    handling, which costs more than the products at these sizes)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=1)


def _spans(pts: np.ndarray, starts: np.ndarray, ends: np.ndarray, line_tol: float,
           arc_tol: float, arcs=True):
    """The spans ``pts[a : b + 1]`` for each (a, b) of ``starts`` and ``ends`` (b > a;
    ``arcs``: whether to test for an arc where a span is no line, one bool or one per span):
    (kind (M,) of _NONE / _LINE / _ARC, start tangent (M, 3), end tangent (M, 3), turning
    axis (M, 3), 0 for lines; largest distance of a vertex from the line or arc (M,)), all
    at once: the spans' vertices one after another in one array (no padding to the
    longest), reduced span by span."""
    starts = np.asarray(starts, dtype=np.int64)
    ends = np.asarray(ends, dtype=np.int64)
    n = ends - starts + 1
    first = np.concatenate([[0], np.cumsum(n)[:-1]])  # each span's first row
    span = np.repeat(np.arange(len(n)), n)
    p = pts[np.arange(int(n.sum())) - first[span] + starts[span]]
    start, end = pts[starts], pts[ends]
    chord = end - start
    clen = np.linalg.norm(chord, axis=1)
    u = chord / np.maximum(clen, 1e-300)[:, None]
    rel = p - start[span]
    t = np.clip(np.einsum("ij,ij->i", rel, u[span]) / np.maximum(clen, 1e-300)[span], 0.0, 1.0)
    off = rel - t[:, None] * chord[span]
    dev = np.sqrt(np.maximum.reduceat(np.einsum("ij,ij->i", off, off), first))
    kind = np.where(clen < 1e-12, _NONE, np.where((n <= 3) | (dev <= line_tol), _LINE, _NONE))
    t0, t1, axis = u.copy(), u.copy(), np.zeros_like(u)
    todo = (kind == _NONE) & (clen >= 1e-12) & arcs
    if not todo.any():
        return kind, t0, t1, axis, dev
    # only the spans that are no line: the plane through the chord and the span's mean
    # vertex; in it, the centre (0, s) on the chord's bisector of the circle through
    # (-h, 0) and (h, 0)
    sel = np.flatnonzero(todo)
    rows = todo[span]
    sub = (np.cumsum(todo) - 1)[span[rows]]  # each row's span among the selected
    p, n, u, clen = p[rows], n[sel], u[sel], clen[sel]
    first = np.concatenate([[0], np.cumsum(n)[:-1]])
    start, end, chord = start[sel], end[sel], chord[sel]
    mid = (start + end) / 2.0
    mean = np.add.reduceat(p, first, axis=0) / n[:, None]
    normal = _cross(chord, mean - start)
    nlen = np.linalg.norm(normal, axis=1)
    flat = nlen > 1e-12 * np.maximum(clen, 1e-300) ** 2
    normal = normal / np.maximum(nlen, 1e-300)[:, None]
    w = _cross(normal, u)
    q = p - mid[sub]
    x = np.einsum("ij,ij->i", q, u[sub])
    y = np.einsum("ij,ij->i", q, w[sub])
    z = np.einsum("ij,ij->i", q, normal[sub])
    h = clen / 2.0
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.add.reduceat(y * (x * x + y * y - h[sub] ** 2), first) / \
            (2.0 * np.add.reduceat(y * y, first))
        radius = np.hypot(h, s)
        far = np.maximum.reduceat(np.hypot(np.hypot(x, y - s[sub]) - radius[sub], z), first)
        # the vertices must run round the centre one way, less than a full turn: each
        # step's turn (as np.unwrap takes it), the steps between two spans left out
        turn = np.diff(np.arctan2(y - s[sub], x))
    turn = (turn + np.pi) % (2 * np.pi) - np.pi
    turn[first[1:] - 1] = 0.0
    turn = np.append(turn, 0.0)  # row i: the step from row i to i + 1
    total = np.add.reduceat(turn, first)
    back = np.maximum.reduceat((turn * np.sign(total)[sub] <= -0.5).astype(np.int8), first)
    runs = (back == 0) & (np.abs(total) < 2 * np.pi)
    ok = flat & np.isfinite(far) & (far <= arc_tol) & (np.abs(s) < 1e3 * h) & runs
    centre = mid + s[:, None] * w
    # travel: from the start towards the span's second vertex; the axis turns it that way
    second = pts[np.minimum(starts[sel] + 1, ends[sel])]
    ax = normal * np.sign((_cross(normal, start - centre) * (second - start)).sum(axis=1)
                          )[:, None]

    def tangent(at):
        tan = _cross(ax, at - centre)
        return tan / np.maximum(np.linalg.norm(tan, axis=1), 1e-300)[:, None]

    arc = sel[ok]
    kind[arc] = _ARC
    if len(arc):
        start, end, centre, ax = start[ok], end[ok], centre[ok], ax[ok]
        t0[arc], t1[arc], axis[arc] = tangent(start), tangent(end), ax
        dev[arc] = far[ok]
    return kind, t0, t1, axis, dev


def _joins(pts: np.ndarray, left: np.ndarray, cand: np.ndarray, right: np.ndarray, tol):
    """For each candidate cut ``cand[i]`` between a piece from ``left[i]`` and one to
    ``right[i]``: (the first piece's kind, the second's, the cosine between the first's end
    tangent and the second's start tangent), both sides in one ``_spans`` call."""
    k = len(cand)
    kind, t0, t1, _, _ = _spans(pts, np.concatenate([left, cand]),
                                np.concatenate([cand, right]), *tol)
    return kind[:k], kind[k:], np.einsum("mk,mk->m", t1[:k], t0[k:])


def split_lines_arcs(points: np.ndarray, **options) -> list[int] | None:
    """Cut indices splitting one polyline into lines and arcs, or None where it is not such
    a chain (``split_many`` of one path)."""
    return split_many([points], **options)[0]


def split_many(
    paths: list[np.ndarray],
    *,
    resolution: int,
    line_tolerance_cubes: float = LINE_FIT_TOLERANCE_CUBES,
    arc_tolerance_cubes: float = ARC_FIT_TOLERANCE_CUBES,
    fit_arcs: bool = True,
    max_pieces: int = SMOOTH_SPLIT_MAX_PIECES,
    min_vertices: int = SMOOTH_SPLIT_MIN_VERTICES,
    g1_degrees: float = SMOOTH_SPLIT_G1_DEGREES,
    **_ignored,
) -> list[list[int] | None]:
    """For each open polyline, the cut indices splitting it into lines and arcs, or None
    where it is not such a chain; the paths' tests run together.

    Greedy: from the start, the longest run of vertices that is one line (a piece that
    starts straight grows as a line only, else it would swallow the start of the next arc
    as a flat arc) or one arc (the module's tests), then the next from its end. Every
    piece has at least ``min_vertices`` vertices and there are at most ``max_pieces`` of
    them; each cut then moves up to ``_CUT_SHIFT`` vertices (between the greedy cuts
    beside it, the cuts before it moved already) to where its two pieces meet most
    tangentially (a greedy cut overshoots: a line takes in a little of the next arc), and
    they must meet within ``g1_degrees`` (turns sharper than that were cut at corners
    already); no two arcs in a row may turn the same way (their axes, oriented by the
    path, within ``_SAME_TURN_DEGREES``): a free-form curve or an ellipse cut into arcs
    stays one spline.

    Args:
        paths: (K, 3) float64 open polylines.
        resolution: grid resolution r (tolerances in cube edges l = 2 / r).
        _ignored: the other keywords of ``fit_lines_or_curves`` (one options dict serves
            both).

    Returns:
        Per path, sorted interior vertex indices where pieces meet, or None.
    """
    out: list[list[int] | None] = [None] * len(paths)
    if not paths:
        return out
    l = cube_size(resolution)
    tol = (line_tolerance_cubes * l, arc_tolerance_cubes * l, bool(fit_arcs))
    pts = np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in paths])
    first = np.concatenate([[0], np.cumsum([len(p) for p in paths])[:-1]]).astype(np.int64)
    last = first + np.array([len(p) for p in paths]) - 1
    m = min_vertices - 1
    # greedy pieces, one piece of every live path per round
    cuts: dict[int, list[int]] = {i: [] for i in range(len(paths)) if last[i] - first[i] >= 2 * m}
    start = {i: int(first[i]) for i in cuts}
    live, chains = set(cuts), set()
    window = {i: _WINDOW for i in cuts}  # ends tried per round (doubled while all grow)
    # a piece that starts straight grows as a line only: its spans need no arc test
    straight_at = np.zeros(len(pts), dtype=bool)
    if cuts:  # every vertex a piece may start at, tested at once
        begins = np.concatenate([np.arange(first[i], last[i] - m + 1) for i in cuts])
        straight_at[begins] = _spans(pts, begins, begins + m, tol[0], tol[1], False)[0] == _LINE
    while live:
        order = sorted(live)
        ends = [np.arange(start[i] + m, min(start[i] + m + window[i], last[i] + 1))
                for i in order]
        begin = np.array([start[i] for i in order])
        straight = straight_at[begin]
        sizes = [len(e) for e in ends]
        kind = _spans(pts, np.repeat(begin, sizes), np.concatenate(ends), tol[0], tol[1],
                      np.repeat(~straight, sizes) & tol[2])[0]
        for i, e, kk in zip(order, ends, np.split(kind, np.cumsum(sizes)[:-1]), strict=True):
            grown = (kk == _LINE) if kk[0] == _LINE else (kk != _NONE)
            if kk[0] == _NONE:
                live.discard(i)
                continue
            if grown.all() and e[-1] < last[i]:
                window[i] *= 2  # the piece may grow further: try farther ends
                continue
            reach = int(e[np.argmin(grown) - 1] if not grown.all() else e[-1])
            window[i] = _WINDOW
            if reach == last[i]:
                live.discard(i)
                if cuts[i]:
                    chains.add(i)
            elif last[i] - reach < m or len(cuts[i]) + 2 > max_pieces:
                live.discard(i)
            else:
                cuts[i].append(reach)
                start[i] = reach
    # each cut moved to where its pieces meet most tangentially: the j-th cuts of all
    # paths together, after the (j - 1)-th have moved
    cos_g1 = np.cos(np.radians(g1_degrees))
    for j in range(max((len(cuts[i]) for i in chains), default=0)):
        jobs = []  # (path, a, b, candidates)
        for i in sorted(chains):
            if j < len(cuts[i]):
                bd = [int(first[i]), *cuts[i], int(last[i])]
                lo, c, hi = bd[j], bd[j + 1], bd[j + 2]
                jobs.append((i, lo, hi, range(max(lo + m, c - _CUT_SHIFT),
                                              min(hi - m, c + _CUT_SHIFT) + 1)))
        if not jobs:
            break
        cand = np.concatenate([np.asarray(cs, dtype=np.int64) for *_, cs in jobs])
        left = np.concatenate([np.full(len(cs), a) for _, a, _, cs in jobs])
        right = np.concatenate([np.full(len(cs), b) for _, _, b, cs in jobs])
        lk, rk, cos = _joins(pts, left, cand, right, tol)
        cos = np.where((lk != _NONE) & (rk != _NONE), cos, -2.0)
        at = 0
        for i, _, _, cs in jobs:
            part = cos[at : at + len(cs)]
            at += len(cs)
            best = int(np.argmax(part)) if len(cs) else -1
            if best < 0 or part[best] < cos_g1:
                chains.discard(i)  # not a chain of lines and arcs: a curve of its own kind
            else:
                cuts[i][j] = int(cs[best])
    # no two arcs in a row turning the same way
    done = sorted(chains)
    if done:
        bounds = [[int(first[i]), *cuts[i], int(last[i])] for i in done]
        kind, _, _, axes, _ = _spans(pts, np.concatenate([b[:-1] for b in bounds]),
                                     np.concatenate([b[1:] for b in bounds]), *tol)
        same = np.cos(np.radians(_SAME_TURN_DEGREES))
        at = 0
        for i, bd in zip(done, bounds, strict=True):
            kk, ax = kind[at : at + len(bd) - 1], axes[at : at + len(bd) - 1]
            at += len(bd) - 1
            arcs = kk == _ARC
            turns = arcs[:-1] & arcs[1:] & ((ax[:-1] * ax[1:]).sum(axis=1) > same)
            if (kk != _NONE).all() and not turns.any():
                out[i] = [c - int(first[i]) for c in cuts[i]]
    return out


def split_loop(
    points: np.ndarray,
    *,
    resolution: int,
    line_tolerance_cubes: float = LINE_FIT_TOLERANCE_CUBES,
    arc_tolerance_cubes: float = ARC_FIT_TOLERANCE_CUBES,
    fit_arcs: bool = True,
    max_pieces: int = SMOOTH_SPLIT_MAX_PIECES,
    min_vertices: int = SMOOTH_SPLIT_MIN_VERTICES,
    g1_degrees: float = SMOOTH_SPLIT_G1_DEGREES,
    **_ignored,
) -> list[int] | None:
    """Where a closed loop that is no circle and has no corner (a pocket's rounded outline,
    a slot) changes between lines and arcs: sorted vertex indices, or None where it is not
    such a loop.

    A vertex is straight when it lies within half the line tolerance of the chord of the
    vertices ``min_vertices - 1`` before and after it; the runs of straight vertices, at
    least ``min_vertices`` long, are the lines, what lies between two of them an arc. Every
    piece must pass its test, at most ``max_pieces`` of them, meeting the next within
    ``g1_degrees``; a loop without a straight run is left whole.

    Args:
        points: (K, 3) float64 loop vertices, the first not repeated.
        resolution: grid resolution r (tolerances in cube edges l = 2 / r).

    Returns:
        The cut vertices (each starts a piece; the last piece runs round to the first cut).
    """
    if not fit_arcs:
        return None
    pts = np.asarray(points, dtype=np.float64)
    k = len(pts)
    w = min_vertices - 1  # vertices each side of the one whose bend is measured
    if k < 4 * min_vertices:
        return None
    l = cube_size(resolution)
    tol = (line_tolerance_cubes * l, arc_tolerance_cubes * l, True)
    # a vertex bends where it lies off the chord of the vertices w before and after it by
    # more than half the line tolerance (an arc of radius R: ~w^2 l^2 / (2 R))
    i = np.arange(k)
    before, after = pts[(i - w) % k], pts[(i + w) % k]
    chord = after - before
    off = np.linalg.norm(_cross(pts - before, chord), axis=1) / \
        np.maximum(np.linalg.norm(chord, axis=1), 1e-300)
    straight = off <= 0.5 * tol[0]
    if straight.all() or not straight.any():
        return None
    # runs of equal flags, read from the start of a straight run
    first = int(np.flatnonzero(straight & ~np.roll(straight, 1))[0])
    flags = np.roll(straight, -first)
    edges = np.flatnonzero(flags != np.roll(flags, 1))  # run starts, 0 first
    cuts = [int(e) + first for e in edges]  # in [first, first + k): pieces do not wrap
    lengths = np.diff(np.append(edges, k))
    if len(cuts) < 2 or len(cuts) > max_pieces or \
            (lengths[0::2] < min_vertices).any():  # the straight runs (every other one)
        return None
    # each piece from its cut to the next (wrapping): a line where straight, else an arc;
    # each cut moved up to _CUT_SHIFT vertices to where its pieces meet most tangentially
    ring2 = np.concatenate([pts, pts, pts])
    want = np.where(np.arange(len(cuts)) % 2 == 0, _LINE, _ARC)
    n = len(cuts)
    for j in range(n):
        prev, nxt = cuts[j - 1] - (k if j == 0 else 0), cuts[(j + 1) % n] + (k if j == n - 1 else 0)
        cands = np.arange(max(prev + min_vertices - 1, cuts[j] - _CUT_SHIFT),
                          min(nxt - min_vertices + 1, cuts[j] + _CUT_SHIFT) + 1)
        if not len(cands):
            return None
        lk, rk, cos = _joins(ring2, np.full(len(cands), prev + k), cands + k,
                             np.full(len(cands), nxt + k), tol)
        cos = np.where((lk == want[j - 1]) & (rk == want[j]), cos, -2.0)
        cuts[j] = int(cands[np.argmax(cos)])
    a = np.array(cuts) + k
    b = np.array(cuts[1:] + [cuts[0] + k]) + k
    kk, t0, t1, _, _ = _spans(ring2, a, b, *tol)
    if (kk != want).any():
        return None
    cos = (t1 * np.roll(t0, -1, axis=0)).sum(axis=1)  # piece i's end against i + 1's start
    if (cos < np.cos(np.radians(g1_degrees))).any():
        return None
    return sorted(c % k for c in cuts)


def straight_runs(
    paths: list[np.ndarray],
    *,
    resolution: int,
    line_tolerance_cubes: float = LINE_FIT_TOLERANCE_CUBES,
    min_vertices: int = STRAIGHT_RUN_MIN_VERTICES,
    **_ignored,
) -> list[list[int]]:
    """For each open polyline that is no line, arc or chain of them, the cut indices that
    set its long straight stretches apart: a stretch is a run of vertices each inside a
    window of ``min_vertices`` consecutive vertices within half the line tolerance of the
    window's chord (as ``split_loop`` reads a straight vertex); it is cut at its first and
    last vertex (not within two edges of the path's ends), so that it is fitted on its own
    (a line, or an arc where the run bends gently) and only what lies between stretches
    stays a spline. All windows of all paths are tested at once (``_spans``). Returns []
    for a path without such a stretch."""
    out: list[list[int]] = [[] for _ in paths]
    m = int(min_vertices) - 1
    long = [i for i, p in enumerate(paths) if len(p) > m + 1]
    if not long or m < 1:
        return out
    tol = 0.5 * line_tolerance_cubes * cube_size(resolution)
    pts = np.concatenate([np.asarray(paths[i], dtype=np.float64) for i in long])
    sizes = np.array([len(paths[i]) for i in long])
    first = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    starts = np.concatenate([np.arange(f, f + n - m) for f, n in zip(first, sizes, strict=True)])
    kind = _spans(pts, starts, starts + m, tol, tol, False)[0]
    # vertices inside a straight window: +1 where a window starts, -1 past its end
    cover = np.zeros(len(pts) + 1, dtype=np.int64)
    ok = starts[kind == _LINE]
    np.add.at(cover, ok, 1)
    np.add.at(cover, ok + m + 1, -1)
    covered = np.cumsum(cover)[:-1] > 0
    for i, f, n in zip(long, first, sizes, strict=True):
        c = covered[f : f + n]
        if not c.any():
            continue
        change = np.flatnonzero(c[1:] != c[:-1])  # a run ends at change or starts at change+1
        cuts = np.where(c[change + 1], change + 1, change)
        out[i] = [int(k) for k in cuts if 2 <= k <= n - 3]
    return out

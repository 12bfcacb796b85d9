"""NerVE ground truth: GT PWL curves from curve values, and their voxelisation.

Seed 000, Sec. B: each GT parametric curve is sampled uniformly by arc length (the GT PWL
curves); every cube a polyline segment passes through is occupied; every cube face a
segment crosses is flagged; the cube's point is the midpoint of the curve inside it.

Conventions (see docs/dataset-format.md):

- Coordinates are in the normalised frame; the grid covers [-1, 1]^3, ``l = 2 / r``.
  Points outside the grid are clipped to it first.
- Cubes are half-open, ``[lo, hi)`` on each axis: a point exactly on a grid plane belongs
  to the higher cube (the last cube also holds the plane ``+1``). A segment lying exactly in
  a grid plane therefore belongs to the cubes on the plane's higher side.
- A cube is occupied when a piece of positive length of some segment lies in it, or when
  the curve passes exactly through one of its edges or corners: there the curve is moved
  through face neighbours one axis at a time in x, y, z order, starting from the
  lexicographically smaller of the two cubes (so the result does not depend on the segment's
  direction), and the cubes stepped through are occupied with their faces flagged. This
  keeps the face-flag graph connected along every curve.
- ``faces[m, a]`` (the official convention): the curve passes from cube ``m`` into its
  neighbour at ``cubes[m] - e_a``. A crossing from ``c`` to ``c + e_a`` flags
  ``faces[c + e_a, a]``.
- The point of a cube: its curve pieces are walked along the polyline (pieces meeting at a
  vertex of degree 2 form one run, whatever the edges' orientation or a closed curve's
  seam; runs are taken in the order of their lowest edge index) and the point is where
  half of their combined arc length is reached. For a curve passing once through the cube
  this is the midpoint of the truncated curve; for a junction or two curves in one cube it
  is a point on one of the pieces. A cube reached only
  through an edge or corner (zero length) gets the mean of those contact points. Points are
  cube-local: the cube centre at 0, the cube spanning [-1, 1]^3.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .constants import GT_SAMPLING_STEP_CUBES, RESOLUTIONS
from .grid import NerveGrid, cube_index, cube_size
from .pwl import merge_close_ends

__all__ = [
    "PolylineSet",
    "gt_polyline",
    "voxelize",
    "voxelize_arrays",
    "build_labels",
    "default_step",
]

#: Breakpoints along a segment closer than this (in its parameter) are one breakpoint.
_T_MERGE = 1e-12
#: Curve end points closer than this (frame units) are merged into one polyline vertex.
_ENDPOINT_MERGE = 1e-6


class PolylineSet(NamedTuple):
    """GT PWL curves as a graph.

    Attributes:
        points: (K, 3) float64 vertices.
        edges: (E, 2) int64 vertex index pairs; each curve's edges are consecutive and in
            curve order.
    """

    points: np.ndarray
    edges: np.ndarray


def default_step(resolutions=RESOLUTIONS) -> float:
    """GT sampling step: ``GT_SAMPLING_STEP_CUBES`` cube edges of the finest resolution."""
    return GT_SAMPLING_STEP_CUBES * cube_size(max(int(r) for r in resolutions))


def gt_polyline(
    curves, *, step: float | None = None, merge_tolerance: float = _ENDPOINT_MERGE
) -> PolylineSet:
    """GT PWL curves: each curve sampled uniformly by arc length, samples joined in order.

    Closed curves close up (last sample joined to the first, no duplicate point); curves of
    zero length are left out. End
    points of open curves that coincide within ``merge_tolerance`` become one vertex, so
    curves meeting at a junction share it.

    Args:
        curves: iterable of curve values (``nerve_cad.curves``).
        step: the largest arc length between samples; default ``default_step()``.
        merge_tolerance: distance under which curve end points are merged.

    Returns:
        PolylineSet.

    Raises:
        ValueError: step <= 0.
    """
    step = default_step() if step is None else float(step)
    if not step > 0:
        raise ValueError(f"step must be > 0, got {step}")
    pts_list: list[np.ndarray] = []
    edge_list: list[np.ndarray] = []
    ends: list[int] = []  # vertex ids of open-curve end points
    base = 0
    for c in curves:
        if not c.length() > 0:  # a degenerate curve is a point, not a curve: left out
            continue
        p = np.asarray(c.sample(step), dtype=np.float64)
        closed = bool(c.is_closed) and p.shape[0] >= 3
        if closed:
            p = p[:-1]
        k = p.shape[0]
        idx = np.arange(base, base + k, dtype=np.int64)
        e = np.stack([idx[:-1], idx[1:]], axis=1)
        if closed:
            e = np.vstack([e, [[idx[-1], idx[0]]]])
        else:
            ends.extend([base, base + k - 1])
        pts_list.append(p)
        edge_list.append(e)
        base += k
    if not pts_list:
        return PolylineSet(np.zeros((0, 3)), np.zeros((0, 2), dtype=np.int64))
    points = np.vstack(pts_list)
    edges = np.vstack(edge_list)
    if len(ends) > 1 and merge_tolerance > 0:
        points, edges = merge_close_ends(points, edges, np.asarray(ends), merge_tolerance)
    return PolylineSet(points, edges)


def voxelize(points: np.ndarray, edges: np.ndarray, resolution: int) -> NerveGrid:
    """Voxelise a polyline graph into a NerVE grid (exact segment traversal).

    Args:
        points: (K, 3) float vertices in the frame ([-1, 1]^3; clipped to it).
        edges: (E, 2) int vertex index pairs.
        resolution: r >= 8.

    Returns:
        NerveGrid with cubes sorted by linear index.

    Raises:
        ValueError: bad shapes or edge indices out of range; resolution < 8.
    """
    cubes, faces, local = voxelize_arrays(points, edges, resolution)
    return NerveGrid(int(resolution), cubes, faces, local)


def voxelize_arrays(points, edges, resolution: int):
    """The arrays of ``voxelize`` for any r >= 1: (cubes (M,3) int32, faces (M,3) bool,
    points (M,3) float32), cubes sorted by linear index."""
    r = int(resolution)
    if r < 1:
        raise ValueError(f"resolution must be >= 1, got {r}")
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    if e.size and (e.min() < 0 or e.max() >= p.shape[0]):
        raise ValueError(f"edge indices outside [0, {p.shape[0]})")
    e = e[e[:, 0] != e[:, 1]]
    if e.shape[0] == 0:
        return (np.zeros((0, 3), np.int32), np.zeros((0, 3), bool), np.zeros((0, 3), np.float32))
    # Grid coordinates: cube index = floor(g), g in [0, r].
    g = (np.clip(p, -1.0, 1.0) + 1.0) * (r / 2.0)
    A = g[e[:, 0]]
    B = g[e[:, 1]]
    D = B - A
    n_seg = e.shape[0]

    # Interior plane crossings per segment and axis: integers k with min < k < max.
    lo = np.minimum(A, B)
    hi = np.maximum(A, B)
    k0 = np.floor(lo) + 1.0
    cnt = np.maximum(np.ceil(hi) - k0, 0).astype(np.int64)  # planes k0 .. ceil(hi)-1
    seg_ids, ts = [np.arange(n_seg), np.arange(n_seg)], [np.zeros(n_seg), np.ones(n_seg)]
    for a in range(3):
        ca = cnt[:, a]
        tot = int(ca.sum())
        if tot == 0:
            continue
        sid = np.repeat(np.arange(n_seg), ca)
        off = np.arange(tot) - np.repeat(np.cumsum(ca) - ca, ca)
        k = k0[sid, a] + off
        seg_ids.append(sid)
        ts.append((k - A[sid, a]) / D[sid, a])
    sid = np.concatenate(seg_ids)
    t = np.clip(np.concatenate(ts), 0.0, 1.0)
    order = np.lexsort((t, sid))
    sid, t = sid[order], t[order]
    # Merge breakpoints that coincide (simultaneous crossings, crossings at end points).
    same = (sid[1:] == sid[:-1]) & (t[1:] - t[:-1] <= _T_MERGE)
    keep = np.concatenate([[True], ~same])
    sid, t = sid[keep], t[keep]
    # The last breakpoint of a segment must be exactly 1 (merging may have kept 1-eps).
    last = np.concatenate([sid[1:] != sid[:-1], [True]])
    t[last] = 1.0
    first = np.concatenate([[True], sid[1:] != sid[:-1]])
    t[first] = 0.0

    # Pieces between consecutive breakpoints of a segment.
    pc = ~last  # piece starts at index i, ends at i + 1
    p_seg = sid[pc]
    ta = t[pc]
    tb = t[1:][pc[:-1]] if pc.shape[0] > 1 else t[:0]
    tm = 0.5 * (ta + tb)
    gm = A[p_seg] + tm[:, None] * D[p_seg]
    p_cube = np.clip(np.floor(gm), 0, r - 1).astype(np.int64)
    seg_len = np.linalg.norm(D, axis=1) * (2.0 / r)  # frame units
    p_len = (tb - ta) * seg_len[p_seg]

    # Transitions inside segments: consecutive pieces of the same segment.
    nxt = p_seg[1:] == p_seg[:-1]
    tr_a = [p_cube[:-1][nxt]]
    tr_b = [p_cube[1:][nxt]]
    tr_pos = [A[p_seg[:-1][nxt]] + tb[:-1][nxt][:, None] * D[p_seg[:-1][nxt]]]

    # Transitions at vertices: each edge end's cube against the first one at the vertex.
    seg_first = np.concatenate([[True], p_seg[1:] != p_seg[:-1]])
    seg_last = np.concatenate([p_seg[1:] != p_seg[:-1], [True]])
    start_cube = p_cube[seg_first]  # p_seg is sorted, one per segment in order
    end_cube = p_cube[seg_last]
    v_ids = np.concatenate([e[:, 0], e[:, 1]])
    v_cubes = np.vstack([start_cube, end_cube])
    tie = np.concatenate([np.arange(n_seg) * 2, np.arange(n_seg) * 2 + 1])
    vo = np.lexsort((tie, v_ids))
    v_ids, v_cubes = v_ids[vo], v_cubes[vo]
    grp_start = np.concatenate([[True], v_ids[1:] != v_ids[:-1]])
    ref = np.maximum.accumulate(np.where(grp_start, np.arange(v_ids.shape[0]), 0))
    differ = np.any(v_cubes != v_cubes[ref], axis=1)
    tr_a.append(v_cubes[ref][differ])
    tr_b.append(v_cubes[differ])
    tr_pos.append(g[v_ids[differ]])

    ca = np.vstack(tr_a)
    cb = np.vstack(tr_b)
    cpos = np.vstack(tr_pos)
    # Canonical direction: from the lexicographically smaller cube.
    swap = cube_index(ca, r) > cube_index(cb, r)
    ca, cb = np.where(swap[:, None], cb, ca), np.where(swap[:, None], ca, cb)
    d = cb - ca
    # Step one axis at a time (x, y, z): collect every single-axis step.
    step_from, step_to = [], []
    cur = ca.copy()
    extra_cubes, extra_pos = [], []
    for a in range(3):
        m = d[:, a] != 0
        nxt_c = cur.copy()
        nxt_c[m, a] += d[m, a]
        step_from.append(cur[m])
        step_to.append(nxt_c[m])
        if a < 2:
            # cubes reached in the middle of a multi-axis step (zero length)
            rest = np.any(d[:, a + 1 :] != 0, axis=1)
            mid = m & rest
            extra_cubes.append(nxt_c[mid])
            extra_pos.append(cpos[mid])
        cur = nxt_c
    sf = np.vstack(step_from)
    st = np.vstack(step_to)
    ax = np.concatenate([np.full(int((d[:, a] != 0).sum()), a) for a in range(3)])
    # Flag on the higher cube of the pair, towards its -e_a neighbour.
    hi_cube = np.where((st[np.arange(st.shape[0]), ax] > sf[np.arange(sf.shape[0]), ax])[:, None],
                       st, sf)

    # Occupied cubes: pieces plus zero-length intermediates.
    ex_c = np.vstack(extra_cubes) if extra_cubes else np.zeros((0, 3), np.int64)
    ex_p = np.vstack(extra_pos) if extra_pos else np.zeros((0, 3))
    all_lin = np.concatenate([cube_index(p_cube, r), cube_index(ex_c, r)])
    uniq, inv = np.unique(all_lin, return_inverse=True)
    m = uniq.shape[0]
    cubes = np.stack([uniq // (r * r), (uniq // r) % r, uniq % r], axis=1)
    faces = np.zeros((m, 3), dtype=bool)
    if hi_cube.shape[0]:
        fi = np.searchsorted(uniq, cube_index(hi_cube, r))
        faces[fi, ax] = True

    # Points: arc-length midpoint of the pieces in polyline order.
    pinv = inv[: p_cube.shape[0]]
    order = np.lexsort((ta, p_seg, pinv))  # cube, then edge, then along the edge
    L = p_len[order]
    cube_sorted = pinv[order]
    cum = np.cumsum(L)
    total = np.bincount(pinv, weights=p_len, minlength=m)
    local = np.zeros((m, 3))
    # Fallback (no positive length): the first piece's middle, or the mean contact point.
    has_piece = np.bincount(pinv, minlength=m) > 0
    first_piece = np.searchsorted(cube_sorted, np.arange(m), side="left")
    local[has_piece] = gm[order[first_piece[has_piece]]]
    if ex_c.shape[0]:
        einv = inv[p_cube.shape[0] :]
        sums = np.zeros((m, 3))
        np.add.at(sums, einv, ex_p)
        nums = np.bincount(einv, minlength=m)
        z = (~has_piece) & (nums > 0)
        local[z] = sums[z] / nums[z, None]
    has_len = total > 0
    if np.any(has_len):
        c_ids = np.nonzero(has_len)[0]
        gs = first_piece[c_ids]
        ge = np.searchsorted(cube_sorted, c_ids, side="right") - 1
        target = (cum[gs] - L[gs]) + 0.5 * total[c_ids]
        j = np.clip(np.searchsorted(cum, target, side="left"), gs, ge)
        before = cum[j] - L[j]
        Lj = L[j]
        frac = np.where(Lj > 0, (target - before) / np.where(Lj > 0, Lj, 1.0), 0.5)
        pi = order[j]
        tt = ta[pi] + np.clip(frac, 0.0, 1.0) * (tb[pi] - ta[pi])
        local[c_ids] = A[p_seg[pi]] + tt[:, None] * D[p_seg[pi]]
    # Cubes whose pieces, in (edge, along-edge) order, do not follow each other along the
    # polyline (a closed curve's seam, edges oriented against each other, a junction, a
    # curve coming back): order their pieces along the polyline instead.
    deg = np.bincount(e.ravel(), minlength=p.shape[0])
    pp, qq = order[:-1], order[1:]
    same = cube_sorted[1:] == cube_sorted[:-1]
    v_end = e[p_seg[pp], 1]
    linked = (seg_last[pp] & seg_first[qq] & (v_end == e[p_seg[qq], 0]) & (deg[v_end] == 2))
    bad = np.unique(cube_sorted[:-1][same & ~linked])
    for c in bad[has_len[bad]]:
        pieces = order[first_piece[c] : np.searchsorted(cube_sorted, c, side="right")]
        local[c] = _run_midpoint(pieces, p_seg, seg_first, seg_last, e, deg, ta, tb, p_len,
                                 A, D)
    local = np.clip((local - cubes - 0.5) * 2.0, -1.0, 1.0)
    return cubes.astype(np.int32), faces, local.astype(np.float32)


def _run_midpoint(pieces, p_seg, seg_first, seg_last, e, deg, ta, tb, p_len, A, D):
    """Arc-length midpoint of one cube's pieces, walked along the polyline.

    Pieces meeting at a polyline vertex of degree 2 form runs; runs are taken in the order
    of their first piece (edge index, then along the edge), each walked from its end with
    the smaller key (a closed run from its first piece, forwards). Returns (3,) grid coords.
    """
    ends: dict[int, list[tuple[int, int]]] = {}
    for i in pieces:
        s = int(p_seg[i])
        if seg_first[i] and deg[e[s, 0]] == 2:
            ends.setdefault(int(e[s, 0]), []).append((int(i), 0))
        if seg_last[i] and deg[e[s, 1]] == 2:
            ends.setdefault(int(e[s, 1]), []).append((int(i), 1))
    link: dict[tuple[int, int], tuple[int, int]] = {}
    for lst in ends.values():
        if len(lst) == 2 and lst[0][0] != lst[1][0]:
            link[lst[0]] = lst[1]
            link[lst[1]] = lst[0]
    seen: set[int] = set()
    walk: list[tuple[int, bool]] = []
    for i in pieces:
        i = int(i)
        if i in seen:
            continue
        # find the run's start: go backwards from i until a free end or back to i
        cur, entry = i, 0
        while (cur, entry) in link:
            prev, prev_end = link[(cur, entry)]
            cur, entry = prev, 1 - prev_end
            if cur == i:
                break
        if cur != i or (i, 0) not in link:
            # open run: the free end reached walking back; start from the end with the
            # smaller key (the pieces array is in key order)
            a_start, a_entry = cur, entry
            c2, en2 = i, 1
            while (c2, en2) in link:
                nxt, nxt_end = link[(c2, en2)]
                c2, en2 = nxt, 1 - nxt_end
            rank = {int(x): k for k, x in enumerate(pieces)}
            if rank[c2] < rank[a_start]:
                cur, entry = c2, en2
            else:
                cur, entry = a_start, a_entry
        else:
            cur, entry = i, 0  # closed run: from its first piece, forwards
        while cur not in seen:
            seen.add(cur)
            walk.append((cur, entry == 1))
            nxt = link.get((cur, 1 - entry))
            if nxt is None:
                break
            cur, entry = nxt
    lens = np.array([p_len[i] for i, _ in walk])
    cum = np.cumsum(lens)
    half = 0.5 * cum[-1]
    k = int(min(np.searchsorted(cum, half, side="left"), len(walk) - 1))
    i, rev = walk[k]
    f = (half - (cum[k] - lens[k])) / lens[k] if lens[k] > 0 else 0.5
    f = min(max(f, 0.0), 1.0)
    t = tb[i] - f * (tb[i] - ta[i]) if rev else ta[i] + f * (tb[i] - ta[i])
    return A[p_seg[i]] + t * D[p_seg[i]]


def build_labels(curves, frame, resolutions=RESOLUTIONS, *, step: float | None = None) -> dict:
    """GT labels of curves given in the model's own coordinates.

    Args:
        curves: curve values in model coordinates.
        frame: ``Frame`` mapping the model into the normalised frame.
        resolutions: grid resolutions (each >= 8).
        step: GT sampling step in frame units; default ``default_step(resolutions)``.

    Returns:
        dict with ``"polyline"`` (PolylineSet in the frame), ``"grids"`` ({r: NerveGrid}),
        and ``"arrays"`` (``gt_points`` (K,3) float32, ``gt_edges`` (E,2) int64, and the
        ``r{r}_cubes``/``r{r}_faces``/``r{r}_points`` of every grid).
    """
    from .curves import transform_curve

    resolutions = tuple(int(r) for r in resolutions)
    step = default_step(resolutions) if step is None else float(step)
    s = 1.0 / frame.scale
    fc = [transform_curve(c, s, -frame.center * s) for c in curves]
    poly = gt_polyline(fc, step=step)
    grids = {r: voxelize(poly.points, poly.edges, r) for r in resolutions}
    arrays = {"gt_points": poly.points.astype(np.float32), "gt_edges": poly.edges}
    for grid in grids.values():
        arrays.update(grid.to_arrays())
    return {"polyline": poly, "grids": grids, "arrays": arrays}

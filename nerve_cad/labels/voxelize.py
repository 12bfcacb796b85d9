"""Voxelisation of a polyline graph into a NerVE grid (seed 000, Sec. B), exactly.

Every cube a segment passes through is occupied, every cube face it crosses is flagged, and
the cube's point is the midpoint of the curve inside it. Conventions (docs/dataset-format.md):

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
  is a point on one of the pieces. A cube reached only through an edge or corner (zero
  length) gets the mean of those contact points. Points are cube-local: the cube centre at
  0, the cube spanning [-1, 1]^3.

The stages, each vectorised over all segments: cut the segments at the grid planes into
pieces (``_pieces``), find where the curve passes from one cube into another
(``_transitions``), turn each passage into single-axis steps (``_steps``), then collect the
cubes and faces and place each cube's point (``_cube_points``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..values.grid import NerveGrid, cube_index

__all__ = ["voxelize", "voxelize_arrays"]

#: Breakpoints along a segment closer than this (in its parameter) are one breakpoint.
_T_MERGE = 1e-12


class _Pieces(NamedTuple):
    """The pieces of the segments between grid planes, sorted by (segment, parameter).

    Attributes:
        seg: (P,) segment of each piece; ta, tb: (P,) its parameter range on the segment.
        cube: (P, 3) int64 cube holding it; mid: (P, 3) its middle (grid coordinates).
        length: (P,) frame units. first, last: (P,) bool, the segment's first / last piece.
        start, direction: (S, 3) each segment's start and end - start (grid coordinates).
    """

    seg: np.ndarray
    ta: np.ndarray
    tb: np.ndarray
    cube: np.ndarray
    mid: np.ndarray
    length: np.ndarray
    first: np.ndarray
    last: np.ndarray
    start: np.ndarray
    direction: np.ndarray

    def at(self, i, t) -> np.ndarray:
        """Grid coordinates of parameter ``t`` on piece ``i``'s segment."""
        s = self.seg[i]
        return self.start[s] + np.asarray(t)[..., None] * self.direction[s]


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
    g = (np.clip(p, -1.0, 1.0) + 1.0) * (r / 2.0)  # grid coordinates: cube index = floor(g)
    pieces = _pieces(g, e, r)
    ca, cb, contact = _transitions(pieces, g, e, r)
    step_cube, step_axis, mid_cubes, mid_contact = _steps(ca, cb, contact)

    # occupied cubes: the pieces' and those stepped through at zero length
    lin = np.concatenate([cube_index(pieces.cube, r), cube_index(mid_cubes, r)])
    uniq, inv = np.unique(lin, return_inverse=True)
    cubes = np.stack([uniq // (r * r), (uniq // r) % r, uniq % r], axis=1)
    faces = np.zeros((uniq.shape[0], 3), dtype=bool)
    if step_cube.shape[0]:
        faces[np.searchsorted(uniq, cube_index(step_cube, r)), step_axis] = True
    n = pieces.cube.shape[0]
    local = _cube_points(pieces, inv[:n], inv[n:], mid_contact, uniq.shape[0], e, p.shape[0])
    local = np.clip((local - cubes - 0.5) * 2.0, -1.0, 1.0)
    return cubes.astype(np.int32), faces, local.astype(np.float32)


def _pieces(g: np.ndarray, e: np.ndarray, r: int) -> _Pieces:
    """Cut every segment at its interior grid-plane crossings."""
    start, end = g[e[:, 0]], g[e[:, 1]]
    direction = end - start
    n_seg = e.shape[0]
    # interior plane crossings per segment and axis: integers k with min < k < max
    lo, hi = np.minimum(start, end), np.maximum(start, end)
    k0 = np.floor(lo) + 1.0
    count = np.maximum(np.ceil(hi) - k0, 0).astype(np.int64)  # planes k0 .. ceil(hi)-1
    seg_ids, ts = [np.arange(n_seg), np.arange(n_seg)], [np.zeros(n_seg), np.ones(n_seg)]
    for a in range(3):
        ca = count[:, a]
        total = int(ca.sum())
        if total == 0:
            continue
        sid = np.repeat(np.arange(n_seg), ca)
        k = k0[sid, a] + np.arange(total) - np.repeat(np.cumsum(ca) - ca, ca)
        seg_ids.append(sid)
        ts.append((k - start[sid, a]) / direction[sid, a])
    sid = np.concatenate(seg_ids)
    t = np.clip(np.concatenate(ts), 0.0, 1.0)
    order = np.lexsort((t, sid))
    sid, t = sid[order], t[order]
    # merge breakpoints that coincide (simultaneous crossings, crossings at end points)
    same = (sid[1:] == sid[:-1]) & (t[1:] - t[:-1] <= _T_MERGE)
    keep = np.concatenate([[True], ~same])
    sid, t = sid[keep], t[keep]
    # a segment's breakpoints run exactly from 0 to 1 (merging may have kept 1 - eps)
    last_bp = np.concatenate([sid[1:] != sid[:-1], [True]])
    t[last_bp] = 1.0
    t[np.concatenate([[True], sid[1:] != sid[:-1]])] = 0.0
    # a piece runs from breakpoint i to i + 1 of the same segment
    starts = ~last_bp
    seg = sid[starts]
    ta = t[starts]
    tb = t[1:][starts[:-1]] if starts.shape[0] > 1 else t[:0]
    mid = start[seg] + (0.5 * (ta + tb))[:, None] * direction[seg]
    cube = np.clip(np.floor(mid), 0, r - 1).astype(np.int64)
    length = (tb - ta) * (np.linalg.norm(direction, axis=1) * (2.0 / r))[seg]
    first = np.concatenate([[True], seg[1:] != seg[:-1]])
    last = np.concatenate([seg[1:] != seg[:-1], [True]])
    return _Pieces(seg, ta, tb, cube, mid, length, first, last, start, direction)


def _transitions(pieces: _Pieces, g: np.ndarray, e: np.ndarray, r: int):
    """Where the curve passes from one cube into another: (cube a, cube b, contact point),
    each (T, 3), cube a the lexicographically smaller. Passages are between consecutive
    pieces of a segment and, at a vertex, between each edge end's cube and the first one."""
    seg, cube = pieces.seg, pieces.cube
    inside = seg[1:] == seg[:-1]
    from_a, from_b = [cube[:-1][inside]], [cube[1:][inside]]
    contact = [pieces.at(np.flatnonzero(inside), pieces.tb[:-1][inside])]
    n_seg = e.shape[0]
    v_ids = np.concatenate([e[:, 0], e[:, 1]])
    v_cubes = np.vstack([cube[pieces.first], cube[pieces.last]])  # one piece each per segment
    tie = np.concatenate([np.arange(n_seg) * 2, np.arange(n_seg) * 2 + 1])
    vo = np.lexsort((tie, v_ids))
    v_ids, v_cubes = v_ids[vo], v_cubes[vo]
    group_start = np.concatenate([[True], v_ids[1:] != v_ids[:-1]])
    ref = np.maximum.accumulate(np.where(group_start, np.arange(v_ids.shape[0]), 0))
    differ = np.any(v_cubes != v_cubes[ref], axis=1)
    from_a.append(v_cubes[ref][differ])
    from_b.append(v_cubes[differ])
    contact.append(g[v_ids[differ]])
    ca, cb = np.vstack(from_a), np.vstack(from_b)
    swap = cube_index(ca, r) > cube_index(cb, r)
    ca, cb = np.where(swap[:, None], cb, ca), np.where(swap[:, None], ca, cb)
    return ca, cb, np.vstack(contact)


def _steps(ca: np.ndarray, cb: np.ndarray, contact: np.ndarray):
    """Each passage as single-axis steps in x, y, z order: (flagged cube (K, 3), its axis
    (K,), cubes reached in the middle of a multi-axis step (Z, 3), their contact points)."""
    d = cb - ca
    step_from, step_to, mid_cubes, mid_contact = [], [], [], []
    cur = ca.copy()
    for a in range(3):
        m = d[:, a] != 0
        nxt = cur.copy()
        nxt[m, a] += d[m, a]
        step_from.append(cur[m])
        step_to.append(nxt[m])
        if a < 2:  # zero-length cubes between the axes of one passage
            mid = m & np.any(d[:, a + 1 :] != 0, axis=1)
            mid_cubes.append(nxt[mid])
            mid_contact.append(contact[mid])
        cur = nxt
    sf, st = np.vstack(step_from), np.vstack(step_to)
    axis = np.concatenate([np.full(int((d[:, a] != 0).sum()), a) for a in range(3)])
    # the flag is on the higher cube of the pair, towards its -e_a neighbour
    rows = np.arange(st.shape[0])
    higher = np.where((st[rows, axis] > sf[rows, axis])[:, None], st, sf)
    return higher, axis, np.vstack(mid_cubes), np.vstack(mid_contact)


def _cube_points(pieces: _Pieces, piece_cube, mid_cube, mid_contact, m: int, e, n_vertices):
    """(m, 3) grid coordinates of each cube's point: the arc-length midpoint of its pieces
    in polyline order; the mean contact point for a cube reached at zero length only."""
    order = np.lexsort((pieces.ta, pieces.seg, piece_cube))  # cube, edge, along the edge
    lengths = pieces.length[order]
    cube_sorted = piece_cube[order]
    cum = np.cumsum(lengths)
    total = np.bincount(piece_cube, weights=pieces.length, minlength=m)
    local = np.zeros((m, 3))
    # fallback (no positive length): the first piece's middle, or the mean contact point
    has_piece = np.bincount(piece_cube, minlength=m) > 0
    first_piece = np.searchsorted(cube_sorted, np.arange(m), side="left")
    local[has_piece] = pieces.mid[order[first_piece[has_piece]]]
    if mid_cube.shape[0]:
        sums = np.zeros((m, 3))
        np.add.at(sums, mid_cube, mid_contact)
        nums = np.bincount(mid_cube, minlength=m)
        z = (~has_piece) & (nums > 0)
        local[z] = sums[z] / nums[z, None]
    has_len = total > 0
    if np.any(has_len):
        ids = np.nonzero(has_len)[0]
        gs = first_piece[ids]
        ge = np.searchsorted(cube_sorted, ids, side="right") - 1
        target = (cum[gs] - lengths[gs]) + 0.5 * total[ids]
        j = np.clip(np.searchsorted(cum, target, side="left"), gs, ge)
        lj = lengths[j]
        frac = np.where(lj > 0, (target - (cum[j] - lj)) / np.where(lj > 0, lj, 1.0), 0.5)
        pi = order[j]
        local[ids] = pieces.at(pi, pieces.ta[pi] + np.clip(frac, 0.0, 1.0)
                               * (pieces.tb[pi] - pieces.ta[pi]))
    # cubes whose pieces, in (edge, along-edge) order, do not follow each other along the
    # polyline (a closed curve's seam, edges oriented against each other, a junction, a
    # curve coming back): walk their pieces along the polyline instead
    deg = np.bincount(e.ravel(), minlength=n_vertices)
    prev, nxt = order[:-1], order[1:]
    same = cube_sorted[1:] == cube_sorted[:-1]
    v_end = e[pieces.seg[prev], 1]
    linked = (pieces.last[prev] & pieces.first[nxt] & (v_end == e[pieces.seg[nxt], 0])
              & (deg[v_end] == 2))
    bad = np.unique(cube_sorted[:-1][same & ~linked])
    for c in bad[has_len[bad]]:
        own = order[first_piece[c] : np.searchsorted(cube_sorted, c, side="right")]
        local[c] = _run_midpoint(own, pieces, e, deg)
    return local


def _run_midpoint(own: np.ndarray, pieces: _Pieces, e: np.ndarray, deg: np.ndarray):
    """Arc-length midpoint of one cube's pieces ``own``, walked along the polyline.

    Pieces meeting at a polyline vertex of degree 2 form runs; runs are taken in the order
    of their first piece (edge index, then along the edge), each walked from its end with
    the smaller key (a closed run from its first piece, forwards). Returns (3,) grid coords.
    """
    seg, first, last = pieces.seg, pieces.first, pieces.last
    ends: dict[int, list[tuple[int, int]]] = {}
    for i in own:
        s = int(seg[i])
        if first[i] and deg[e[s, 0]] == 2:
            ends.setdefault(int(e[s, 0]), []).append((int(i), 0))
        if last[i] and deg[e[s, 1]] == 2:
            ends.setdefault(int(e[s, 1]), []).append((int(i), 1))
    link: dict[tuple[int, int], tuple[int, int]] = {}
    for lst in ends.values():
        if len(lst) == 2 and lst[0][0] != lst[1][0]:
            link[lst[0]] = lst[1]
            link[lst[1]] = lst[0]
    rank = {int(x): k for k, x in enumerate(own)}
    seen: set[int] = set()
    walk: list[tuple[int, bool]] = []
    for i in own:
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
            # open run: start from the free end with the smaller key
            a_start, a_entry = cur, entry
            c2, en2 = i, 1
            while (c2, en2) in link:
                nxt, nxt_end = link[(c2, en2)]
                c2, en2 = nxt, 1 - nxt_end
            cur, entry = (c2, en2) if rank[c2] < rank[a_start] else (a_start, a_entry)
        else:
            cur, entry = i, 0  # closed run: from its first piece, forwards
        while cur not in seen:
            seen.add(cur)
            walk.append((cur, entry == 1))
            nxt = link.get((cur, 1 - entry))
            if nxt is None:
                break
            cur, entry = nxt
    lens = np.array([pieces.length[i] for i, _ in walk])
    cum = np.cumsum(lens)
    half = 0.5 * cum[-1]
    k = int(min(np.searchsorted(cum, half, side="left"), len(walk) - 1))
    i, rev = walk[k]
    f = (half - (cum[k] - lens[k])) / lens[k] if lens[k] > 0 else 0.5
    f = min(max(f, 0.0), 1.0)
    ta, tb = pieces.ta[i], pieces.tb[i]
    t = tb - f * (tb - ta) if rev else ta + f * (tb - ta)
    return pieces.at(i, t)

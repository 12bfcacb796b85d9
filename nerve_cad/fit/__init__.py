"""Parametric fitting of a refined PWL graph (seed 000, Sec. A.2, "Parametric Curve Fitting").

``fit_curves`` splits the graph at vertices of degree != 2 into open paths and closed loops
and fits each:

- open path: a Line, a circular arc or a cubic B-spline (``segments``, ``splines``), after
  cutting paths that are not one line or arc at their sharp turns, unless they lie on one
  elliptic arc (``ellipses``);
- closed loop: a full circle (``circles``) when the circle error is under
  ``circle_tolerance`` and no vertex is farther than ``circle_max_deviation_cubes * l``
  (0.4 l for exact points, growing with the points' scatter up to 1 l: ``adapt_to_noise``,
  ``noise``), else a periodic spline; a path that starts and ends at the same junction is
  a full circle through the junction or a clamped closed spline;
- isolated pair (two joined vertices, both of degree 1, kept by ``refine`` on exact
  points): the ``tiny_circle`` with them as a diameter (beyond the paper).

Junctions and corners are placed first, where the incident curves' tangent lines meet
(``junctions``); curves ending at a junction use that exact point: Line end points and
B-spline end control points are bitwise equal to the junction, circular arcs pass through
it up to rounding (~1e-15). Each open segment, its ends at their junctions, is then tested
once as a line or an arc; one that is neither is cut into a chain of lines and arcs where
one covers it (``chains``; its smooth joins keep their cube points), else around its long
straight stretches (``chains.straight_runs``), each piece then a line, an arc or a spline.
"""

from __future__ import annotations

import numpy as np

from ..constants import (
    ARC_FIT_TOLERANCE_NOISY_CUBES,
    CIRCLE_MAX_DEVIATION_NOISY_CUBES,
    ELLIPSE_MIN_VERTICES,
    ELLIPSE_PATH_TOLERANCE_CUBES,
    FIT_NOISE_REFERENCE_CUBES,
    SMOOTH_SPLIT_MIN_VERTICES,
    SPLINE_MAX_DEVIATION_CUBES,
)
from ..graph.pwl import trace_paths
from ..values.curves import Circle, Curve
from ..values.grid import CurveSet, PWLGraph, cube_size
from .arcs import fit_loops
from .chains import split_lines_arcs, split_loop, split_many, straight_runs
from .circles import CircleFit, _arc_from_fit, _length_agrees, fit_circle, tiny_circle
from .ellipses import _is_elliptic_arc, fit_elliptic_arc
from .junctions import place_junctions
from .noise import pwl_noise
from .options import FitOptions
from .segments import (
    Segment,
    find_corners,
    find_open_corners,
    fit_line_or_curve,
    fit_lines_or_curves,
    is_degenerate,
)
from .splines import fit_closed_spline, fit_open_spline

__all__ = [
    "fit_curves",
    "FitOptions",
    "CircleFit",
    "fit_circle",
    "fit_elliptic_arc",
    "fit_line_or_curve",
    "fit_open_spline",
    "fit_closed_spline",
    "place_junctions",
    "pwl_noise",
    "tiny_circle",
    "find_corners",
    "split_lines_arcs",
    "Segment",
]


def fit_curves(
    graph: PWLGraph, *, resolution: int, options: FitOptions | None = None, exact: bool = False
) -> CurveSet:
    """Fit parametric curves to a (refined) PWL graph; see the package docstring.

    Args:
        graph: PWL graph in frame coordinates.
        resolution: grid resolution r the graph came from (l = 2 / r).
        options: tolerances and steps (``FitOptions``); None: the defaults.
        exact: the graph is a ground-truth grid's (cube points exact): isolated pairs
            become tiny circles and elliptic paths are not split (``options.tiny_circles``,
            ``options.smooth_conics``).

    Returns:
        CurveSet in frame coordinates; ``junctions`` (J, 3) holds the points where curves
        meet (vertices of degree >= 3 and corners).
    """
    o = FitOptions() if options is None else options
    v = graph.vertices
    deg = graph.degrees()
    noise = pwl_noise(graph)
    fit = _Fitter(o, resolution, noise, exact=exact)
    segments, junction_ids, circles = _cut_paths(graph, fit, exact=exact)
    if o.move_junctions:
        junction = place_junctions(
            v,
            segments,
            junction_ids,
            resolution=resolution,
            corner_ids={j for j in junction_ids if deg[j] == 2},
            point_noise=noise if o.adapt_to_noise else None,
            on_line_cubes=o.junction_on_line_cubes,
            max_shift_cubes=(o.junction_shift_cubes if exact
                             else o.predicted_junction_shift / fit.l),
        )
    else:
        junction = {j: v[j].copy() for j in junction_ids}
    used: dict[int, np.ndarray] = {}  # vertex id -> the junction point curves end at
    paths: dict[int, np.ndarray] = {}  # open segment index -> its points, junctions placed
    for i, seg in enumerate(segments):
        if seg.closed:
            continue
        pts = v[seg.vertices].copy()
        for end in (0, -1):
            j = int(seg.vertices[end])
            if j in junction:
                pts[end] = used[j] = junction[j]
        paths[i] = pts
    # each open segment tested once as a line or an arc; chains of them cut into pieces
    whole = dict(zip(paths, fit_lines_or_curves(list(paths.values()), allow_spline=False,
                                                **fit.opts), strict=True))
    chains = (_split_smooth(v, segments, paths, whole, circles, fit, used)
              if o.split_smooth and o.fit_arcs else {})
    if o.split_straight:  # what would be one spline: its long straight stretches apart
        rest = [i for i in paths if whole[i] is None and i not in chains]
        for i, cuts in zip(rest, straight_runs([paths[i] for i in rest],
                                                min_vertices=o.straight_run_vertices,
                                                **fit.opts), strict=True):
            if cuts:
                chains[i] = _cut_open(i, cuts, segments, paths, used)
    fitted = iter(fit_lines_or_curves([p for ps in chains.values() for p in ps], **fit.opts))
    curves: list[Curve | None] = []
    for i, seg in enumerate(segments):
        if i in chains:
            curves.extend(next(fitted) for _ in chains[i])
        elif seg.closed:
            c = circles.get(i)
            curves.append(
                c if c is not None else fit_closed_spline(v[seg.vertices], knot_ratio=o.knot_ratio,
                                                          tolerance=fit.spline_tolerance)
            )
        elif whole[i] is not None:
            curves.append(whole[i])
        elif not is_degenerate(paths[i]):
            curves.append(fit_open_spline(paths[i], knot_ratio=o.knot_ratio,
                                          tolerance=fit.spline_tolerance))
    js = np.array([used[k] for k in sorted(used)]).reshape(-1, 3)
    return CurveSet(tuple(c for c in curves if c is not None), js)


class _Fitter:
    """The options of one ``fit_curves`` call with the tolerances its points call for:
    a network's grid (not ``exact``) has line, arc and circle tolerances of at least
    ``predicted_tolerance_cubes``, and noisy points widen the arc and circle tolerances
    with their scatter, up to the looser NOISY caps (``adapt_to_noise``); exact GT points
    keep the tight ones."""

    def __init__(self, o: FitOptions, resolution: int, noise: float, *, exact: bool = False):
        self.o = o
        self.l = cube_size(resolution)
        #: how far a fitted B-spline may stray from its path's polyline (frame units)
        self.spline_tolerance = SPLINE_MAX_DEVIATION_CUBES * self.l
        arc, line = o.arc_tolerance_cubes, o.line_tolerance_cubes
        self.circle_deviation = o.circle_max_deviation_cubes
        if not exact:
            arc = max(arc, o.predicted_tolerance_cubes)
            line = max(line, o.predicted_tolerance_cubes)
            self.circle_deviation = max(self.circle_deviation, o.predicted_tolerance_cubes)
        if o.adapt_to_noise:
            scale = max(1.0, noise / (FIT_NOISE_REFERENCE_CUBES * self.l))
            arc = max(arc, min(ARC_FIT_TOLERANCE_NOISY_CUBES, arc * scale))
            self.circle_deviation = max(
                self.circle_deviation,
                min(CIRCLE_MAX_DEVIATION_NOISY_CUBES, self.circle_deviation * scale),
            )
        #: the keywords of fit_line_or_curve / fit_lines_or_curves / chains' splits
        self.opts = dict(
            resolution=resolution,
            line_tolerance_cubes=line,
            arc_tolerance_cubes=arc,
            fit_arcs=o.fit_arcs,
            knot_ratio=o.knot_ratio,
        )

    def circles(self, loops: list[np.ndarray]) -> list[Circle | None]:
        """The full circle through each closed loop's points, or None where it is no
        circle (the loops' circle fits done together, ``arcs.fit_loops``)."""
        deviation = self.circle_deviation * self.l
        out: list[Circle | None] = [None] * len(loops)
        fitted = [i for i, pts in enumerate(loops) if len(pts) >= 3]
        try:
            fits = fit_loops([loops[i] for i in fitted], max_distance=deviation)
        except (np.linalg.LinAlgError, ValueError):  # then one at a time, as fit_loops' rows
            fits = [_circle_or_none(loops[i], deviation) for i in fitted]
        for i, cf in zip(fitted, fits, strict=True):
            if cf is None or not (cf.error < self.o.circle_tolerance
                                  and cf.distances.max() <= deviation):
                continue
            pts = loops[i]
            c = _arc_from_fit(cf, pts, closed=True)
            if c is not None and _length_agrees(c, np.vstack([pts, pts[:1]]), self.l):
                out[i] = c
        return out


def _circle_or_none(pts: np.ndarray, max_distance: float) -> CircleFit | None:
    try:
        return fit_circle(pts, max_distance=max_distance)
    except (np.linalg.LinAlgError, ValueError):
        return None


def _cut_paths(graph: PWLGraph, fit: _Fitter, *, exact: bool):
    """The graph's paths cut into segments at corners: (segments, junction vertex ids,
    {segment index: circle already fitted} for the loops that are circles and the tiny
    circles of isolated pairs)."""
    o, l = fit.o, fit.l
    v = graph.vertices
    deg = graph.degrees()
    segments: list[Segment] = []
    junction_ids = set(int(j) for j in np.flatnonzero(deg >= 3))
    circles: dict[int, Circle] = {}
    tiny = o.tiny_circles and exact
    paths = trace_paths(graph)
    # the open paths that may be cut: their corners, and the whole-path line/arc test of
    # those with corners (a line or arc is not cut; a path without corners is not either,
    # whatever the test says), all arcs together
    cut = [i for i, p in enumerate(paths)
           if o.split_corners and not p.closed and len(p.vertices) >= 5]
    corners_of = dict(zip(cut, find_open_corners([v[paths[i].vertices] for i in cut],
                                                 angle_degrees=o.corner_angle_degrees),
                          strict=True))
    tested = [i for i, c in corners_of.items() if len(c)]
    loops = [i for i, p in enumerate(paths) if p.closed]
    loop_circles = dict(zip(loops, fit.circles([v[paths[i].vertices] for i in loops]),
                            strict=True))
    wholes = dict(
        zip(
            tested,
            fit_lines_or_curves([v[paths[i].vertices] for i in tested], allow_spline=False,
                                **fit.opts),
            strict=True,
        )
    )
    for i_path, p in enumerate(paths):
        vs = p.vertices
        if tiny and not p.closed and len(vs) == 2 and deg[vs[0]] == 1 and deg[vs[1]] == 1:
            a, b = v[vs[0]], v[vs[1]]
            if np.array_equal(a, b):  # two cube points at one place: no curve
                continue
            near = np.linalg.norm(v - (a + b) / 2.0, axis=1) < 4.0 * l
            near[vs] = False
            circles[len(segments)] = tiny_circle(a, b, v[near])
            segments.append(Segment(vs, True))
            continue
        if p.closed:
            c = loop_circles[i_path]
            if c is not None:
                circles[len(segments)] = c
                segments.append(Segment(vs, True))
                continue
            corners = (
                find_corners(v[vs], closed=True, angle_degrees=o.corner_angle_degrees)
                if o.split_corners
                else np.zeros(0, dtype=np.int64)
            )
            if len(corners) == 0:
                segments.append(Segment(vs, True))
                continue
            vs = np.append(np.roll(vs, -corners[0]), vs[corners[0]])
            cuts = list(corners[1:] - corners[0]) + [len(vs) - 1]
        else:
            cuts = [len(vs) - 1]
            if o.split_corners and len(vs) >= 5:
                corners = corners_of[i_path] if wholes.get(i_path) is None else ()
                # the ellipse test only where it matters: a path with corners
                if len(corners) and not (
                    o.smooth_conics
                    and exact
                    and len(vs) >= ELLIPSE_MIN_VERTICES
                    and _is_elliptic_arc(v[vs], ELLIPSE_PATH_TOLERANCE_CUBES * l)
                ):
                    cuts = list(corners) + cuts
        start = 0
        for cut in cuts:
            segments.append(Segment(vs[start : cut + 1], False))
            if cut != len(vs) - 1 or p.closed:
                junction_ids.add(int(vs[cut]))
            start = cut
        if p.closed:
            junction_ids.add(int(vs[0]))
    return segments, junction_ids, circles


def _split_smooth(v: np.ndarray, segments: list[Segment], paths: dict[int, np.ndarray],
                  whole: dict[int, Curve | None], circles: dict[int, Circle], fit: _Fitter,
                  used: dict[int, np.ndarray]) -> dict[int, list[np.ndarray]]:
    """The pieces of the segments that are chains of lines and arcs: open segments that
    are no single line or arc (``whole``: their test, ``paths``: their points, junctions
    placed; ``chains.split_many``) and closed loops that are no circle (``split_loop``).
    Returns {segment index: its pieces' points, in order}; each smooth join (a cut, which
    keeps its cube point) is added to ``used``."""
    out: dict[int, list[np.ndarray]] = {}
    tried = [i for i, pts in paths.items()
             if whole[i] is None and len(pts) >= 2 * SMOOTH_SPLIT_MIN_VERTICES - 1]
    for i, cuts in zip(tried, split_many([paths[i] for i in tried], **fit.opts), strict=True):
        if cuts:
            out[i] = _cut_open(i, cuts, segments, paths, used)
    for i, seg in enumerate(segments):
        vs = seg.vertices
        if seg.closed and i not in circles and len(vs) >= 4 * SMOOTH_SPLIT_MIN_VERTICES:
            cuts = split_loop(v[vs], **fit.opts)  # a rounded outline, a slot
            if cuts:  # opened at its first cut, every cut a smooth join
                vs = np.append(np.roll(vs, -cuts[0]), vs[cuts[0]])
                inner = [c - cuts[0] for c in cuts[1:]]
                out[i] = _cut_at(v[vs], inner)
                used.update((int(j), v[j]) for j in vs[[0, *inner]])
    return out


def _cut_open(i: int, cuts: list[int], segments: list[Segment], paths: dict[int, np.ndarray],
              used: dict[int, np.ndarray]) -> list[np.ndarray]:
    """The pieces of open segment ``i`` (``paths[i]``, junctions placed) cut at ``cuts``;
    each cut, a smooth join that keeps its cube point, is added to ``used``."""
    used.update((int(segments[i].vertices[c]), paths[i][c]) for c in cuts)
    return _cut_at(paths[i], cuts)


def _cut_at(pts: np.ndarray, cuts: list[int]) -> list[np.ndarray]:
    """The pieces of a polyline cut at the interior vertex indices ``cuts`` (sorted)."""
    bounds = [0, *cuts, len(pts) - 1]
    return [pts[a : b + 1] for a, b in zip(bounds[:-1], bounds[1:], strict=True)]

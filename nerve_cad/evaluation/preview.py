"""PNG previews of a point cloud with its feature curves (and, optionally, the ground truth).

Three orthographic views side by side, front (X right, Z up), top (X right, Y up) and side
(Y right, Z up), all with equal aspect and the same limits, so sizes compare across views
and rows. The point cloud is drawn as small light-grey dots (subsampled), the curves as
polylines coloured by kind (the names of :meth:`nerve_cad.values.grid.CurveSet.counts`: Line,
Circle (full), Arc, Ellipse, BSpline), junctions as black dots. With ground truth a second
row shows the ground-truth curves the same way. :func:`render_graph_preview` draws a
piecewise-linear graph (the stage before fitting) instead.

Rendering is headless: a :class:`matplotlib.figure.Figure` on an Agg canvas, never pyplot,
so no global backend or figure state is touched. Files are written atomically (a temp
file in the same folder, then renamed: ``nerve_cad.io``), mode 0644.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..constants import PREVIEW_MAX_POINTS, PREVIEW_STEP_DIVISOR
from ..errors import NerveInputError
from ..io import atomic_open, check_output_file
from ..values.curves import curve_type_name
from ..values.grid import CurveSet, PWLGraph

__all__ = [
    "CURVE_COLORS",
    "POINT_COLOR",
    "JUNCTION_COLOR",
    "GRAPH_COLOR",
    "render_preview",
    "render_graph_preview",
    "GT_COLOR",
    "curve_kind",
]

#: Colour of each curve kind (RGB hex), in legend order.
CURVE_COLORS: dict[str, str] = {
    "Line": "#1f5fd6",  # blue
    "Circle": "#e0201b",  # red
    "Arc": "#ff9900",  # orange
    "Ellipse": "#18a018",  # green
    "BSpline": "#a020d0",  # purple
}
#: Ground-truth curves drawn in one colour (``render_preview(gt_label=...)``).
GT_COLOR = "#404040"
#: Point-cloud dots (light grey).
POINT_COLOR = "#c4c4c4"
#: Junction markers.
JUNCTION_COLOR = "#000000"
#: Piecewise-linear graph edges in :func:`render_graph_preview`.
GRAPH_COLOR = "#00b0a0"  # teal

# (name, horizontal axis index, vertical axis index, horizontal label, vertical label)
_VIEWS = (
    ("front", 0, 2, "X", "Z"),
    ("top", 0, 1, "X", "Y"),
    ("side", 1, 2, "Y", "Z"),
)
_DPI = 100
_ROW_HEIGHT = 600
_WIDTH = 1800


def curve_kind(curve) -> str:
    """A curve's kind as :meth:`CurveSet.counts` names it: Line, Circle, Arc, Ellipse, BSpline."""
    name = curve_type_name(curve)
    if name == "Circle" and not curve.is_full:
        return "Arc"
    return name


def _check_points(points) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise NerveInputError(None, f"preview points must have shape (N, 3), got {p.shape}")
    return p[np.all(np.isfinite(p), axis=1)]


def _subsample(points: np.ndarray, max_points: int) -> np.ndarray:
    if points.shape[0] <= max_points:
        return points
    rng = np.random.default_rng(0)
    return points[np.sort(rng.choice(points.shape[0], size=max_points, replace=False))]


def _bounds(arrays: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    arrays = [a for a in arrays if a.size]
    if not arrays:
        return -np.ones(3), np.ones(3)
    stacked = np.concatenate(arrays, axis=0)
    return stacked.min(axis=0), stacked.max(axis=0)


def _curve_polylines(curves: CurveSet, step: float) -> dict[str, list[np.ndarray]]:
    """Sampled polylines ((K, 3) arrays) of each curve, grouped by kind."""
    out: dict[str, list[np.ndarray]] = {k: [] for k in CURVE_COLORS}
    for c in curves.curves:
        out.setdefault(curve_kind(c), []).append(c.sample(step))
    return out


def _row_layout(w: float, row_h: float) -> list[tuple[float, float, float]]:
    """Square axes boxes (left, bottom, side) in pixels within one row, legend room on the right."""
    left, bottom, head, legend, gap = 55.0, 42.0, 48.0, 170.0, 60.0
    n = len(_VIEWS)
    side = min(row_h - bottom - head, (w - left - legend - gap * (n - 1)) / n)
    side = max(side, 10.0)
    used = n * side + (n - 1) * gap
    x0 = left + max(0.0, (w - left - legend - used) / 2)
    return [(x0 + k * (side + gap), bottom, side) for k in range(n)]


def _render(
    points: np.ndarray,
    rows: list[tuple[str, dict[str, list[np.ndarray]], np.ndarray, dict[str, str], str]],
    path: Path,
    *,
    size: tuple[int, int] | None,
    title: str | None,
    lo: np.ndarray,
    hi: np.ndarray,
) -> Path:
    """Draw rows and write the PNG atomically.

    A row is (label, {kind: polylines (K, 3)}, markers (J, 3), {kind: colour}, marker name).
    One function for one figure: the views, the legend and the title share its axes grid.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    if size is None:
        size = (_WIDTH, _ROW_HEIGHT * len(rows))
    w, h = (int(v) for v in size)
    if w < 100 or h < 100:
        raise NerveInputError(None, f"preview size must be at least 100 x 100 px, got {size}")

    fig = Figure(figsize=(w / _DPI, h / _DPI), dpi=_DPI)
    FigureCanvasAgg(fig)
    top = 0
    if title:
        fig.suptitle(title, y=1 - 6 / h, va="top")
        top = 30
    # Each view square and fitted to its own two axes (a thin part's side views zoom in on
    # it instead of showing it at the scale of its longest side); true to scale in a view.
    mid, ext = 0.5 * (lo + hi), np.maximum(hi - lo, 1e-9)
    row_h = (h - top) / len(rows)
    boxes = _row_layout(w, row_h)
    for r, (label, polylines, junctions, colors, marker_label) in enumerate(rows):
        row_top = h - top - r * row_h  # pixels from the bottom
        fig.text(0.5, (row_top - 4) / h, label, ha="center", va="top", fontsize="medium")
        axes = [
            fig.add_axes((x0 / w, (row_top - row_h + y0) / h, side / w, side / h))
            for x0, y0, side in boxes
        ]
        handles = []
        for ax, (view, i, j, hl, vl) in zip(axes, _VIEWS, strict=True):
            if points.size:
                ax.plot(
                    points[:, i],
                    points[:, j],
                    linestyle="none",
                    marker=".",
                    markersize=1.5,
                    markeredgewidth=0,
                    color=POINT_COLOR,
                    zorder=1,
                )
            for kind, lines in polylines.items():
                if lines:
                    ax.add_collection(
                        LineCollection(
                            [p[:, [i, j]] for p in lines],
                            colors=colors[kind],
                            linewidths=2.0,
                            zorder=2,
                        )
                    )
            if junctions.size:
                ax.plot(
                    junctions[:, i],
                    junctions[:, j],
                    linestyle="none",
                    marker="o",
                    markersize=4,
                    color=JUNCTION_COLOR,
                    zorder=3,
                )
            half = 0.53 * max(float(ext[i]), float(ext[j]))
            ax.set_xlim(mid[i] - half, mid[i] + half)
            ax.set_ylim(mid[j] - half, mid[j] + half)
            ax.set_aspect("equal", adjustable="box")
            ax.set_title(f"{view} ({hl}{vl})", fontsize="small")
            ax.set_xlabel(hl, fontsize="small")
            ax.set_ylabel(vl, fontsize="small")
            ax.tick_params(labelsize="x-small")
        for kind, lines in polylines.items():
            if lines:
                handles.append(
                    Line2D(
                        [], [], color=colors[kind], linewidth=2.0, label=f"{kind} ({len(lines)})"
                    )
                )
        if len(junctions):
            handles.append(
                Line2D(
                    [],
                    [],
                    color=JUNCTION_COLOR,
                    marker="o",
                    markersize=4,
                    linestyle="none",
                    label=f"{marker_label} ({len(junctions)})",
                )
            )
        if handles:
            x_leg = (boxes[-1][0] + boxes[-1][2] + 12) / w
            fig.legend(
                handles=handles,
                loc="center left",
                fontsize="small",
                bbox_to_anchor=(x_leg, (row_top - row_h / 2) / h),
            )

    try:
        with atomic_open(path, "wb", file_mode=0o644) as f:
            fig.savefig(f, format="png", dpi=_DPI)
    except OSError as err:
        raise NerveInputError(path, f"cannot write the preview: {err}") from err
    return path


def _coarse_samples(curves: CurveSet) -> list[np.ndarray]:
    """About 16 samples per curve, (K, 3) each: enough for the bounds of the drawing."""
    return [c.sample(max(c.length(), 1e-12) / 16) for c in curves.curves]


def _sampling_step(lo: np.ndarray, hi: np.ndarray) -> float:
    """Arc-length step of the drawn polylines: bounding-box diagonal / PREVIEW_STEP_DIVISOR."""
    return max(float(np.linalg.norm(hi - lo)), 1e-9) / PREVIEW_STEP_DIVISOR


def render_preview(
    points,
    curves: CurveSet,
    path: str | os.PathLike,
    *,
    gt_curves: CurveSet | None = None,
    gt_label: str | None = None,
    size: tuple[int, int] | None = None,
    title: str | None = None,
    max_points: int = PREVIEW_MAX_POINTS,
) -> Path:
    """Write a PNG of the point cloud and its curves in three orthographic views.

    Args:
        points: (N, 3) float point cloud (non-finite rows are dropped; N may be 0).
        curves: the extracted curves; drawn coloured by kind (:data:`CURVE_COLORS`),
            ``curves.junctions`` as black dots.
        path: output ``.png`` file; its folder must exist.
        gt_curves: ground-truth curves, drawn the same way in a second row.
        gt_label: draw every ground-truth curve in one colour under this legend label (for
            a ground truth whose curves have no kinds, as a dataset item's GT polyline);
            default: coloured by kind.
        size: (width, height) of the image in pixels; default 1800 x 600 per row
            (1800 x 1200 with ``gt_curves``).
        title: figure title.
        max_points: the point cloud is subsampled (deterministically) to at most this
            many points.

    Curves are sampled with ``curve.sample(step)``, ``step`` = the bounding-box diagonal
    of points and curves / ``PREVIEW_STEP_DIVISOR``.

    Returns:
        ``path`` as a Path.

    Raises:
        NerveInputError: points not (N, 3); path not ending in .png, its folder missing, or
            the file cannot be written (nothing is left behind then); size below 100 px.
    """
    out = check_output_file(path, suffix=".png")
    pts = _subsample(_check_points(points), max_points)
    sets = [curves] if gt_curves is None else [curves, gt_curves]
    # Bounds from a coarse sampling first, so the step follows the drawing's size.
    coarse = [p for s in sets for p in _coarse_samples(s)]
    lo, hi = _bounds([pts, *coarse, *(s.junctions for s in sets)])
    step = _sampling_step(lo, hi)
    rows = [("curves" if gt_curves is None else "extracted curves",
             _curve_polylines(curves, step), curves.junctions, CURVE_COLORS, "junction")]
    if gt_curves is not None:
        gt_lines = _curve_polylines(gt_curves, step)
        colors = CURVE_COLORS
        if gt_label is not None:  # one kind: the GT is not typed (a polyline, say)
            gt_lines = {gt_label: [p for lines in gt_lines.values() for p in lines]}
            colors = {gt_label: GT_COLOR}
        rows.append(("ground truth", gt_lines, gt_curves.junctions, colors, "junction"))
    polys = [p for row in rows for lines in row[1].values() for p in lines]
    lo, hi = _bounds([pts, *polys, *(s.junctions for s in sets)])
    return _render(pts, rows, out, size=size, title=title, lo=lo, hi=hi)


def render_graph_preview(
    points,
    graph: PWLGraph,
    path: str | os.PathLike,
    *,
    gt_curves: CurveSet | None = None,
    size: tuple[int, int] | None = None,
    title: str | None = None,
    max_points: int = PREVIEW_MAX_POINTS,
) -> Path:
    """Write a PNG of the point cloud and a piecewise-linear graph in three views.

    Args:
        points: (N, 3) float point cloud.
        graph: the PWL graph; edges drawn as segments in :data:`GRAPH_COLOR`, vertices of
            degree other than 2 (ends and junctions) as black dots.
        path: output ``.png`` file; its folder must exist.
        gt_curves: ground-truth curves, drawn coloured by kind in a second row.
        size, title, max_points: as in :func:`render_preview`.

    Returns:
        ``path`` as a Path.

    Raises:
        NerveInputError: as in :func:`render_preview`.
    """
    out = check_output_file(path, suffix=".png")
    pts = _subsample(_check_points(points), max_points)
    v, e = graph.vertices, graph.edges
    segs = [v[e].reshape(-1, 2, 3)] if len(e) else []
    deg = graph.degrees()
    special = v[deg != 2] if len(v) else v
    lo, hi = _bounds([pts, v, *(_coarse_samples(gt_curves) if gt_curves else ())])
    rows = [
        (
            f"PWL graph ({len(v)} vertices, {len(e)} edges)",
            {"PWL edge": list(segs[0]) if segs else []},
            special,
            {"PWL edge": GRAPH_COLOR},
            "end / junction",
        )
    ]
    if gt_curves is not None:
        polylines = _curve_polylines(gt_curves, _sampling_step(lo, hi))
        rows.append(("ground truth", polylines, gt_curves.junctions, CURVE_COLORS, "junction"))
        lo, hi = _bounds([pts, v, *(p for ls in polylines.values() for p in ls)])
    return _render(pts, rows, out, size=size, title=title, lo=lo, hi=hi)

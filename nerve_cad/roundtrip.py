"""Round-trip figures of output curves against a source part's sharp curves (numpy only).

The computation behind ``nerve-cad roundtrip`` and the oracle round trip
(``benchmarks/oracle_roundtrip.py``): both curve sets are sampled uniformly by arc length
(step ``S``) in a frame (normally the source's bounding box, centre at the origin, largest
side spanning [-1, 1]: ``constants.ROUNDTRIP_HALF_EXTENT``), then

- ``cd_nerve``: NerVE's Chamfer distance, ``mean(d_so^2) + mean(d_os^2)``;
- ``cd_mean``: ``(mean(d_so) + mean(d_os)) / 2``;
- ``hd_nerve``: NerVE's Hausdorff distance, ``(max(d_so) + max(d_os)) / 2``;
- ``hd``: the true Hausdorff distance, ``max(max(d_so), max(d_os))``;
- ``recall`` / ``precision``: shares of source / output samples within the tolerance;
- ``curves_found``: source curves all of whose samples are within the tolerance of the
  output, and output curves all of whose samples are within it of the source.

``d_so`` is the distance from each source sample to the nearest output sample, ``d_os`` the
reverse. With cube edge ``l = 2 / r`` the defaults are step ``l / 10`` and tolerance
``l / 2`` (``constants.ROUNDTRIP_STEP_CUBES``, ``ROUNDTRIP_TOLERANCE_CUBES``).
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from . import constants, metrics
from .curves import transform_curve

if TYPE_CHECKING:
    from .fit import FitOptions
    from .refine import RefineOptions

__all__ = [
    "TYPE_ORDER",
    "type_counts",
    "ordered_counts",
    "sample_in_frame",
    "compare_curves",
    "OracleResult",
    "oracle_roundtrip",
]

#: Order of curve type names in the count dicts.
TYPE_ORDER = ("Line", "Circle", "Arc", "Ellipse", "BSpline", "Other")


def ordered_counts(counts) -> dict[str, int]:
    """Plain {type name: int} of a mapping, in ``TYPE_ORDER`` then alphabetical order."""
    d = {str(k): int(v) for k, v in dict(counts).items()}
    keys = [k for k in TYPE_ORDER if k in d] + sorted(k for k in d if k not in TYPE_ORDER)
    return {k: d[k] for k in keys}


def counts_text(counts) -> str:
    """"Line 32, Circle 8, Arc 7" for people; where there are arcs, says that a STEP file
    (and so ``inspect``, ``roundtrip`` and FreeCAD) counts them as trimmed circles."""
    d = ordered_counts(counts)
    text = ", ".join(f"{k} {v}" for k, v in d.items())
    if d.get("Arc"):
        text += f"; in the STEP file {d.get('Circle', 0) + d['Arc']} Circle, arcs being trimmed "
        text += "circles"
    return text


def type_counts(names) -> dict[str, int]:
    """Counts of curve type names, in ``TYPE_ORDER`` then alphabetical order."""
    d: dict[str, int] = {}
    for n in names:
        d[n] = d.get(n, 0) + 1
    return ordered_counts(d)


def sample_in_frame(curves: Sequence, frame, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Samples of every curve mapped into ``frame``.

    Args:
        curves: curve values in model coordinates.
        frame: ``nerve_cad.frame.Frame``.
        step: arc-length step in frame units.

    Returns:
        ((K, 3) float64 samples, (K,) int64 index of the curve of each sample).

    Raises:
        ValueError: no curves.
    """
    if not len(curves):
        raise ValueError("no curves to sample")
    inv = 1.0 / frame.scale
    pts, owner = [], []
    for i, c in enumerate(curves):
        p = np.asarray(transform_curve(c, inv, -frame.center * inv).sample(step), np.float64)
        pts.append(p)
        owner.append(np.full(len(p), i, dtype=np.int64))
    return np.concatenate(pts), np.concatenate(owner)


def compare_curves(
    source_curves: Sequence,
    output_curves: Sequence,
    frame,
    *,
    resolution: int = 32,
    tolerance: float | None = None,
    step: float | None = None,
    details: bool = False,
) -> dict:
    """The round-trip figures of ``output_curves`` against ``source_curves`` in ``frame``.

    Args:
        source_curves: the reference (sharp) curves, model coordinates.
        output_curves: the curves to evaluate, model coordinates.
        frame: the comparison frame (``Frame``; figures are in its units).
        resolution: r; cube edge ``l = 2 / r`` sets the default step and tolerance.
        tolerance: recall/precision distance in frame units (default ``l / 2``).
        step: sampling step in frame units (default ``l / 10``).
        details: also return ``"per_curve"``: for each source curve and each output curve
            its largest distance to the other set (frame units).

    Returns:
        dict with ``resolution``, ``step``, ``tolerance``, ``samples`` ({source, output}),
        ``cd_nerve``, ``cd_mean``, ``hd_nerve``, ``hd``, ``directed`` ({name:
        {source_to_output, output_to_source}}), ``recall``, ``precision``,
        ``curves_found`` ({source: [k, n], output: [k, n]}) and, with ``details``,
        ``per_curve`` ({source: [max distance...], output: [...]}).

    Raises:
        ValueError: a curve set is empty.
    """
    cube = 2.0 / int(resolution)
    tol = tolerance if tolerance is not None else constants.ROUNDTRIP_TOLERANCE_CUBES * cube
    step = step if step is not None else constants.ROUNDTRIP_STEP_CUBES * cube
    src, src_owner = sample_in_frame(source_curves, frame, step)
    out, out_owner = sample_in_frame(output_curves, frame, step)
    d_so = metrics.nearest_distances(src, out)
    d_os = metrics.nearest_distances(out, src)

    cdn = metrics.chamfer_nerve(src, out)
    cdm = metrics.chamfer_mean(src, out)
    hdn = metrics.hausdorff_nerve(src, out)
    hd = metrics.hausdorff(src, out)
    rp = metrics.recall_precision(src, out, tolerance=tol)

    def worst(d, owner, n):
        w = np.zeros(n)
        np.maximum.at(w, owner, d)
        return w

    w_src = worst(d_so, src_owner, len(source_curves))
    w_out = worst(d_os, out_owner, len(output_curves))

    def pair(r):
        return {"source_to_output": r.a_to_b, "output_to_source": r.b_to_a}

    report = {
        "resolution": int(resolution),
        "step": float(step),
        "tolerance": float(tol),
        "samples": {"source": int(len(src)), "output": int(len(out))},
        "cd_nerve": cdn.value,
        "cd_mean": cdm.value,
        "hd_nerve": hdn.value,
        "hd": hd.value,
        "directed": {
            "cd_nerve": pair(cdn),
            "cd_mean": pair(cdm),
            "hd_nerve": pair(hdn),
            "hd": pair(hd),
        },
        "recall": rp.recall,
        "precision": rp.precision,
        "curves_found": {
            "source": [int((w_src <= tol).sum()), int(len(source_curves))],
            "output": [int((w_out <= tol).sum()), int(len(output_curves))],
        },
    }
    if details:
        report["per_curve"] = {"source": w_src.tolist(), "output": w_out.tolist()}
    return report


class OracleResult(NamedTuple):
    """One resolution of the oracle round trip of a STEP model.

    Attributes:
        resolution: r.
        report: ``compare_curves`` of the written STEP's edges against the source's sharp
            curves (source frame, half-extent 1), with ``per_curve`` details, plus
            ``source_sharp`` / ``output_curves`` type counts.
        seconds: {"pwl", "refine", "fit", "backend" (refine + fit), "write"} wall times.
        curves: the fitted CurveSet in model coordinates.
        source_curves: the source's sharp curves (model coordinates).
        source_kinds: their OCC kinds (Line, Circle, Ellipse, BSpline, Other).
        cubes: occupied GT cubes.
        output: the STEP file written.
        backend: the ``BackendResult`` (PWL graph, refined graph, CurveSet in the frame).
        frame: the network frame (half-extent 0.9) the grid was built in.
        compare_frame: the comparison frame (half-extent 1) of ``report``.
        gt_polyline: the GT PWL (``labels.PolylineSet``, network frame).
    """

    resolution: int
    report: dict
    seconds: dict
    curves: object
    source_curves: tuple
    source_kinds: tuple
    cubes: int
    output: Path
    backend: object = None
    frame: object = None
    compare_frame: object = None
    gt_polyline: object = None


def oracle_roundtrip(
    step_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    resolutions: Sequence[int] = constants.DATASET_RESOLUTIONS,
    keep_protruding: bool = False,
    refine_options: RefineOptions | None = None,
    fit_options: FitOptions | None = None,
) -> list[OracleResult]:
    """The oracle round trip of one STEP model at each resolution.

    STEP -> sharp B-rep edges (``converters.step``) -> the network frame of the shape's box
    (half-extent 0.9, as the dataset's) -> GT labels at ``resolutions`` (one GT polyline,
    ``labels.build_labels``) -> ``backend.grid_to_curves`` -> model coordinates ->
    ``write_step`` (``{out_dir}/{stem}_r{r}.step``) -> the written file read back ->
    ``compare_curves`` against the source's sharp curves in the source's half-extent-1 frame
    (what ``nerve-cad roundtrip`` computes).

    ``keep_protruding``, ``refine_options`` (``refine.RefineOptions``, e.g.
    ``min_path_vertices``, ``multipath_distance_cubes``) and ``fit_options``
    (``fit.FitOptions``, e.g. ``line_tolerance_cubes``) go to ``backend.grid_to_curves``;
    without them the back end runs with its defaults.

    Raises:
        NerveInputError: unreadable STEP, or no sharp edge.
        ValueError: the back end returned no curves (the STEP write needs some).
    """
    from converters.step import read_step, shape_edges, step_edges
    from converters.step_export import shape_bounds, write_step

    from .backend import grid_to_curves
    from .errors import NerveInputError
    from .frame import Frame
    from .grid import curveset_from_frame
    from .labels import build_labels

    step_path = Path(step_path)
    shape = read_step(step_path)
    try:
        edges = shape_edges(shape)
        lo, hi = shape_bounds(shape)
    except ValueError as err:
        raise NerveInputError(step_path, f"{err}; the STEP geometry is not supported") from err
    sharp = [e for e in edges if e.sharp]
    if not sharp:
        raise NerveInputError(step_path, "has no sharp edges")
    curves = tuple(e.curve for e in sharp)
    kinds = tuple(e.kind for e in sharp)
    net_frame = Frame.from_bounds(lo, hi)
    cmp_frame = Frame.from_bounds(lo, hi, half_extent=constants.ROUNDTRIP_HALF_EXTENT)
    resolutions = tuple(int(r) for r in resolutions)
    labels = build_labels(curves, net_frame, resolutions)
    results = []
    for r in resolutions:
        grid = labels["grids"][r]
        be = grid_to_curves(grid, keep_protruding=keep_protruding,
                            refine_options=refine_options, fit_options=fit_options)
        if len(be.curves) == 0:
            raise ValueError(f"{step_path.name}: the back end gave no curves at r={r}")
        model_cs = curveset_from_frame(be.curves, net_frame)
        out = Path(out_dir) / f"{step_path.stem}_r{r}.step"
        t = time.perf_counter()
        write_step(model_cs, out)
        t_write = time.perf_counter() - t
        back = step_edges(out)
        rep = compare_curves(curves, [e.curve for e in back], cmp_frame, resolution=r,
                             details=True)
        rep["source_sharp"] = type_counts(kinds)
        rep["output_curves"] = type_counts(e.kind for e in back)
        sec = dict(be.seconds)
        sec["backend"] = sec["refine"] + sec["fit"]
        sec["write"] = t_write
        results.append(OracleResult(r, rep, sec, model_cs, curves, kinds, len(grid), out, be,
                                    net_frame, cmp_frame, labels["polyline"]))
    return results


"""Round trips through STEP files: the figures of ``nerve-cad roundtrip`` and the oracle.

``step_roundtrip`` reads a source part and a file of curves and hands both curve sets to
``nerve_cad.evaluation.roundtrip.compare_curves``. ``oracle_roundtrip`` runs the whole back end on a
part's ground truth (STEP -> GT grid -> curves -> STEP written and read back -> figures): what
discretisation and fitting alone cost (``benchmarks/oracle_roundtrip.py``).
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from nerve_cad import constants
from nerve_cad.errors import NerveInputError
from nerve_cad.evaluation.roundtrip import compare_curves, type_counts
from nerve_cad.fit import FitOptions
from nerve_cad.graph.refine import RefineOptions
from nerve_cad.labels.build import build_labels
from nerve_cad.pipeline.backend import grid_to_curves
from nerve_cad.values.frame import Frame
from nerve_cad.values.grid import curveset_from_frame

from .read import StepEdge, read_step_edges, step_edges
from .write import shape_bounds, write_step

__all__ = ["OracleResult", "SharpStep", "oracle_roundtrip", "read_sharp", "step_roundtrip"]


class SharpStep(NamedTuple):
    """A STEP part's sharp edges and its tight box (model units)."""

    shape: Any
    sharp: tuple[StepEdge, ...]
    lo: np.ndarray
    hi: np.ndarray


def read_sharp(path: str | os.PathLike) -> SharpStep:
    """The sharp edges and the bounds of a STEP part.

    Raises:
        NerveInputError: unreadable or unsupported STEP, or no sharp edge.
    """
    shape, edges = read_step_edges(path)
    try:
        lo, hi = shape_bounds(shape)
    except ValueError as err:
        raise NerveInputError(path, f"{err}; the STEP geometry is not supported") from err
    sharp = tuple(e for e in edges if e.sharp)
    if not sharp:
        raise NerveInputError(path, "has no sharp edges to compare against")
    return SharpStep(shape, sharp, lo, hi)


def step_roundtrip(
    source_path,
    edges_path,
    *,
    resolution: int = 32,
    tolerance: float | None = None,
    step: float | None = None,
    details: bool = False,
) -> dict:
    """The ``nerve-cad roundtrip`` report (its --json object) of EDGES.step against
    SOURCE.step: ``compare_curves`` in SOURCE's half-extent-1 frame (``details``: with its
    ``per_curve`` worst distances).

    Raises:
        NerveInputError: a file cannot be read, SOURCE has no sharp edge, EDGES has no edge,
            or the step is below ``MIN_STEP``.
    """
    src = read_sharp(source_path)
    frame = Frame.from_bounds(src.lo, src.hi, half_extent=constants.ROUNDTRIP_HALF_EXTENT)
    out_edges = step_edges(edges_path)
    if not out_edges:
        raise NerveInputError(edges_path, "has no edges; give a STEP file of curves")
    rt = compare_curves([e.curve for e in src.sharp], [e.curve for e in out_edges], frame,
                        resolution=resolution, tolerance=tolerance, step=step, details=details,
                        source_types=[e.kind for e in src.sharp],
                        output_types=[e.kind for e in out_edges])
    return {
        "source": str(source_path),
        "edges": str(edges_path),
        "frame": {
            "center": [float(x) for x in frame.center],
            "scale": frame.scale,
            "half_extent": constants.ROUNDTRIP_HALF_EXTENT,
        },
        **rt,
        "source_sharp": type_counts(e.kind for e in src.sharp),
        "output_curves": type_counts(e.kind for e in out_edges),
    }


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

    STEP -> sharp B-rep edges (``converters.step.read``) -> the network frame of the shape's box
    (half-extent 0.9, as the dataset's) -> GT labels at ``resolutions`` (one GT polyline,
    ``labels.build.build_labels``) -> ``backend.grid_to_curves`` -> model coordinates ->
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
    step_path = Path(step_path)
    src = read_sharp(step_path)
    curves = tuple(e.curve for e in src.sharp)
    kinds = tuple(e.kind for e in src.sharp)
    net_frame = Frame.from_bounds(src.lo, src.hi)
    cmp_frame = Frame.from_bounds(src.lo, src.hi, half_extent=constants.ROUNDTRIP_HALF_EXTENT)
    resolutions = tuple(int(r) for r in resolutions)
    labels = build_labels(curves, net_frame, resolutions)
    results = []
    for r in resolutions:
        grid = labels.grids[r]
        be = grid_to_curves(grid, exact=True, keep_protruding=keep_protruding,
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
                                    net_frame, cmp_frame, labels.polyline))
    return results


"""Compare an edge STEP file (e.g. from `nerve-cad curves`) with the source part's sharp curves.

SOURCE.step is the reference B-rep: its sharp edges (dihedral angle above the sharpness
threshold, and free edges) are the reference curves. EDGES.step is the output: all its edges
count. Both are sampled uniformly by arc length (step S) in the SOURCE's normalised frame:
the centre of SOURCE's bounding box at the origin and its largest side spanning [-1, 1]
(half-extent 1, not the 0.9 of the network's input frame), so the figures do not depend
on the part's size or units. With cube edge l = 2 / r for --resolution r:

  cd_nerve      NerVE's Chamfer distance: mean(d_so^2) + mean(d_os^2)  (squared frame units)
  cd_mean       (mean(d_so) + mean(d_os)) / 2                           (frame units)
  hd_nerve      NerVE's Hausdorff distance: (max(d_so) + max(d_os)) / 2
  hd            the true Hausdorff distance: max(max(d_so), max(d_os))
  recall        share of source samples within the tolerance (default l / 2) of the output
  precision     share of output samples within the tolerance of the source
  curves_found  source sharp curves all of whose samples are within the tolerance of the
                output, and output curves all of whose samples are within it of the source

d_so: distance from each source sample to the nearest output sample; d_os the reverse. The
"directed" entries give each direction separately. Counts by curve type (Line, Circle,
Ellipse, BSpline, Other) are given for the source's sharp curves and for the output curves.

--json prints one object: {"source", "edges", "frame": {"center", "scale", "half_extent"},
"resolution", "step", "tolerance", "samples": {"source", "output"}, "cd_nerve", "cd_mean",
"hd_nerve", "hd", "directed": {NAME: {"source_to_output", "output_to_source"}}, "recall",
"precision", "curves_found": {"source": [k, n], "output": [k, n]}, "source_sharp": {TYPE: n},
"output_curves": {TYPE: n}}. A bad input (missing or unreadable STEP, no sharp edges in
SOURCE, no edges in EDGES) is one line on stderr and exit status 2.

Examples:
  nerve-cad roundtrip part.step edges.step
  nerve-cad roundtrip part.step edges.step --json --resolution 64
  nerve-cad roundtrip part.step edges.step --tolerance 0.01 --step 0.002
"""

from __future__ import annotations

import argparse
import json

HELP = "CD, HD, recall and precision of an edge STEP against a source part's sharp curves"

__all__ = ["HELP", "add_arguments", "run", "roundtrip"]

TYPE_ORDER = ("Line", "Circle", "Ellipse", "BSpline", "Other")


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from err
    if not v > 0 or v != v or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return v


def _resolution(text: str) -> int:
    try:
        v = int(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from err
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def add_arguments(parser) -> None:
    parser.add_argument("source", metavar="SOURCE.step", help="the reference part (a B-rep)")
    parser.add_argument("edges", metavar="EDGES.step", help="the curves to evaluate")
    parser.add_argument(
        "--resolution",
        "-r",
        type=_resolution,
        default=32,
        help="grid resolution r; cube edge l = 2 / r sets the defaults below (default 32)",
    )
    parser.add_argument(
        "--tolerance",
        type=_positive_float,
        default=None,
        help="recall/precision distance in frame units (default l / 2)",
    )
    parser.add_argument(
        "--step",
        type=_positive_float,
        default=None,
        help="arc-length sampling step in frame units (default l / 10)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _counts(names) -> dict[str, int]:
    d: dict[str, int] = {}
    for n in names:
        d[n] = d.get(n, 0) + 1
    keys = [k for k in TYPE_ORDER if k in d] + sorted(k for k in d if k not in TYPE_ORDER)
    return {k: d[k] for k in keys}


def _sample(curves, frame, step: float):
    """Samples of every curve in the frame: (K, 3) array and the curve index of each row."""
    import numpy as np

    from nerve_cad.curves import transform_curve

    inv = 1.0 / frame.scale
    pts, owner = [], []
    for i, c in enumerate(curves):
        p = transform_curve(c, inv, -frame.center * inv).sample(step)
        pts.append(p)
        owner.append(np.full(len(p), i))
    return np.concatenate(pts), np.concatenate(owner)


def roundtrip(
    source_path,
    edges_path,
    *,
    resolution: int = 32,
    tolerance: float | None = None,
    step: float | None = None,
) -> dict:
    """The roundtrip report (the --json object) of EDGES.step against SOURCE.step.

    Raises:
        NerveInputError: a file cannot be read, SOURCE has no sharp edge, EDGES has no edge.
    """
    import numpy as np

    from converters.step import read_step, shape_edges, step_edges
    from converters.step_export import shape_bounds
    from nerve_cad import constants, metrics
    from nerve_cad.errors import NerveInputError
    from nerve_cad.frame import Frame

    cube = 2.0 / resolution
    tol = tolerance if tolerance is not None else constants.ROUNDTRIP_TOLERANCE_CUBES * cube
    step = step if step is not None else constants.ROUNDTRIP_STEP_CUBES * cube

    shape = read_step(source_path)
    try:
        src_edges = shape_edges(shape)
        lo, hi = shape_bounds(shape)
        frame = Frame.from_bounds(lo, hi, half_extent=constants.ROUNDTRIP_HALF_EXTENT)
    except ValueError as err:
        raise NerveInputError(source_path, f"{err}; the STEP geometry is not supported") from err
    sharp = [e for e in src_edges if e.sharp]
    if not sharp:
        raise NerveInputError(source_path, "has no sharp edges to compare against")
    out_edges = step_edges(edges_path)
    if not out_edges:
        raise NerveInputError(edges_path, "has no edges; give a STEP file of curves")

    src, src_owner = _sample([e.curve for e in sharp], frame, step)
    out, out_owner = _sample([e.curve for e in out_edges], frame, step)
    d_so = metrics.nearest_distances(src, out)
    d_os = metrics.nearest_distances(out, src)

    cdn = metrics.chamfer_nerve(src, out)
    cdm = metrics.chamfer_mean(src, out)
    hdn = metrics.hausdorff_nerve(src, out)
    hd = metrics.hausdorff(src, out)
    rp = metrics.recall_precision(src, out, tolerance=tol)

    def found(d, owner, n):
        bad = np.zeros(n, dtype=bool)
        np.logical_or.at(bad, owner, d > tol)
        return [int(n - bad.sum()), int(n)]

    def pair(r):
        return {"source_to_output": r.a_to_b, "output_to_source": r.b_to_a}

    return {
        "source": str(source_path),
        "edges": str(edges_path),
        "frame": {
            "center": [float(x) for x in frame.center],
            "scale": frame.scale,
            "half_extent": constants.ROUNDTRIP_HALF_EXTENT,
        },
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
            "source": found(d_so, src_owner, len(sharp)),
            "output": found(d_os, out_owner, len(out_edges)),
        },
        "source_sharp": _counts(e.kind for e in sharp),
        "output_curves": _counts(e.kind for e in out_edges),
    }


def run(args) -> int:
    report = roundtrip(
        args.source,
        args.edges,
        resolution=args.resolution,
        tolerance=args.tolerance,
        step=args.step,
    )
    if args.json:
        print(json.dumps(report))
        return 0
    r = report
    print(
        f"source  {r['source']}: {r['curves_found']['source'][1]} sharp curves {r['source_sharp']}"
    )
    print(f"edges   {r['edges']}: {r['curves_found']['output'][1]} curves {r['output_curves']}")
    print(
        f"frame   half-extent {r['frame']['half_extent']:g}, r = {r['resolution']}, "
        f"step {r['step']:.4g}, tolerance {r['tolerance']:.4g} (frame units)"
    )
    print(f"CD      nerve (sum of mean squared) {r['cd_nerve']:.6g}   mean {r['cd_mean']:.6g}")
    print(f"HD      nerve (mean of maxima) {r['hd_nerve']:.6g}   true {r['hd']:.6g}")
    print(f"recall  {r['recall']:.4f}   precision {r['precision']:.4f}")
    fs, fo = r["curves_found"]["source"], r["curves_found"]["output"]
    print(f"curves  source found {fs[0]}/{fs[1]}   output on source {fo[0]}/{fo[1]}")
    return 0

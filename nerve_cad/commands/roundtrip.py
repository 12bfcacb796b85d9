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
Ellipse, BSpline, Other) are given for the source's sharp curves and for the output curves,
and whether each came back as what it is:

  types         for each source curve type, the shares of its samples whose nearest output
                sample (within the tolerance) lies on a Line, Circle (full or arc), Ellipse
                or BSpline, or that are missed; agreement: the share of the covered source
                samples whose nearest output curve has their curve's type
  pieces        how many output curves each source curve that came back (half its samples
                covered) is cut into (an output curve counts when it is the nearest to a
                cube edge's worth of the source curve's samples, a cube edge or more from
                its ends): the mean, and the share of curves in one piece

--json prints one object: {"source", "edges", "frame": {"center", "scale", "half_extent"},
"resolution", "step", "tolerance", "samples": {"source", "output"}, "cd_nerve", "cd_mean",
"hd_nerve", "hd", "directed": {NAME: {"source_to_output", "output_to_source"}}, "recall",
"precision", "curves_found": {"source": [k, n], "output": [k, n]}, "types": {"agreement",
"output_agreement", "by_source": {TYPE: {"share", "Line", "Circle", "Ellipse", "BSpline",
"missed"}}}, "pieces": {"mean", "one_piece", "curves"}, "source_sharp": {TYPE: n},
"output_curves": {TYPE: n}}. A bad input (missing or unreadable STEP, no sharp edges in
SOURCE, no edges in EDGES, or files that OpenCascade crashes on or does not finish within
--timeout) is one line on stderr and exit status 2.

Examples:
  nerve-cad roundtrip part.step edges.step
  nerve-cad roundtrip part.step edges.step --json --resolution 64
  nerve-cad roundtrip part.step edges.step --tolerance 0.01 --step 0.002
"""

from __future__ import annotations

import argparse
import json

from . import add_timeout_argument

HELP = "CD, HD, recall and precision of an edge STEP against a source part's sharp curves"

__all__ = ["HELP", "add_arguments", "run"]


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
    add_timeout_argument(parser, "reading and sampling the two files")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args) -> int:
    from converters.step.roundtrip import step_roundtrip
    from nerve_cad.evaluation.roundtrip import sampling_step
    from nerve_cad.pool import call_isolated

    sampling_step(args.resolution, args.step)  # a step too fine is refused before reading
    # in a worker process: OpenCascade's parser can crash on a corrupt file
    report = call_isolated(step_roundtrip, args.source, args.edges, path=f"{args.source} / "
                           f"{args.edges}", what="reading these STEP files",
                           kwargs={"resolution": args.resolution, "tolerance": args.tolerance,
                                   "step": args.step},
                           timeout=args.timeout)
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
    t = r["types"]
    if t["agreement"] is not None:
        rows = "; ".join(f"{k} as " + ", ".join(f"{o} {v:.2f}" for o, v in row.items()
                                                 if o != "share" and v >= 0.005)
                         for k, row in t["by_source"].items())
        print(f"types   agreement {t['agreement']:.3f} (source {rows})")
    p = r["pieces"]
    if p["mean"] is not None:
        print(f"pieces  {p['mean']:.2f} output curves per source curve, {p['one_piece']:.0%} of "
              f"the {p['curves']} that came back in one piece")
    return 0

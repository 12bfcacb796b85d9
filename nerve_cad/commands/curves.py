"""Run the back end on a stored NerVE grid and write the fitted curves as STEP.

Reads the grid at one resolution from a dataset item (``{id}.npz`` with ``r{r}_cubes``,
``r{r}_faces``, ``r{r}_points``, ``frame_center``, ``frame_scale``; see
docs/dataset-format.md), turns it into PWL curves, refines them (reconnection, extra-edge
removal, multi-path merging; seed 000 Sec. A.2 with its defaults), fits lines, arcs,
circles and B-splines, maps them back to the model's own coordinates and writes an
edge-only STEP file. On ground-truth grids this is the *oracle* path: what discretisation
and fitting alone cost.

--json prints one object: {"item", "output", "resolution", "cubes", "pwl_vertices",
"pwl_edges", "refined_vertices", "refined_edges", "curves": {TYPE: n}, "junctions",
"seconds"}; TYPE is Line, Circle (full), Arc, Ellipse or BSpline.

Examples:
  nerve-cad curves data/00000050.npz -o edges.step
  nerve-cad curves data/00000050.npz -o edges64.step --resolution 64 --json
  nerve-cad curves data/00000050.npz -o edges.step --keep-protruding
"""

from __future__ import annotations

import json
import time

from ..errors import NerveInputError

HELP = "fit CAD curves to a stored grid (dataset item .npz) and write them as STEP"

__all__ = ["HELP", "add_arguments", "run", "load_item_grid"]


def add_arguments(parser) -> None:
    parser.add_argument("item", metavar="ITEM.npz", help="dataset item with a NerVE grid")
    parser.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="EDGES.step",
        help="STEP file to write (replaced atomically)",
    )
    parser.add_argument(
        "--resolution",
        type=int,
        default=None,
        metavar="R",
        help="grid resolution to use (default: the smallest in the item)",
    )
    parser.add_argument(
        "--keep-protruding",
        action="store_true",
        help="keep long dangling branches (no B-rep constraint)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object (see above)")


def load_item_grid(path, resolution: int | None = None):
    """(NerveGrid, Frame, exact) of a dataset item at ``resolution`` (default: the
    smallest); ``exact``: the grid is ground truth (the item holds its GT polyline, as
    build-dataset's items do; a grid saved by ``extract --save-grid`` does not).

    Raises:
        NerveInputError: missing or damaged item, no grid at that resolution, no frame.
    """
    from ..data.item import item_frame, item_grid, item_resolutions, load_item

    arrays = load_item(path, points=False)
    found = item_resolutions(arrays)
    if not found:
        raise NerveInputError(path, "holds no grid (no r{r}_cubes key); is it a dataset item?")
    r = found[0] if resolution is None else int(resolution)
    return item_grid(arrays, r, path), item_frame(arrays, path), "gt_points" in arrays


def run(args) -> int:
    from converters.step.write import write_step

    from ..pipeline.backend import grid_to_curves
    from ..values.grid import curveset_from_frame

    t = time.perf_counter()
    grid, frame, exact = load_item_grid(args.item, args.resolution)
    result = grid_to_curves(grid, exact=exact, keep_protruding=args.keep_protruding)
    cs, stats = result.curves, {"cubes": len(grid), **result.stats()}
    seconds = time.perf_counter() - t
    if len(cs) == 0:
        raise NerveInputError(
            args.item, f"no curves left after refinement at resolution {grid.resolution}"
        )
    out = write_step(curveset_from_frame(cs, frame), args.output)
    report = {
        "item": str(args.item),
        "output": str(out),
        "resolution": grid.resolution,
        **stats,
        "curves": cs.counts(),
        "junctions": int(len(cs.junctions)),
        "seconds": round(seconds, 4),
    }
    if args.json:
        print(json.dumps(report))
    else:
        from ..evaluation.roundtrip import counts_text

        counts = counts_text(report["curves"])
        print(
            f"{args.item}: r={grid.resolution}, {stats['cubes']} cubes -> "
            f"{len(cs)} curves ({counts}), {report['junctions']} junctions -> {out}"
        )
    return 0

"""Back-end time per model on ground-truth grids: grid -> PWL graph -> refinement -> fitting
-> STEP write.

For each STEP model: its sharp curves (converters.step.read.sharp_curves), the frame of their
bounding box, GT labels at the given resolutions (nerve_cad.labels.build.build_labels; not
timed), then the back end timed stage by stage (best of --repeat runs), and the STEP write
of the fitted curves (``write_step`` to a temp file, OCC loaded beforehand: the edges and
the writer, per model and per curve). Also prints the
oracle fit quality in the frame: NerVE's CD (sum of mean squared distances) and HD (mean of
the directed maxima) between samples of the fitted curves and the GT polyline (HD kp: the
same with --keep-protruding, i.e. no B-rep constraint), and the fitted curve counts.

Usage:
  python benchmarks/backend.py [STEP ...] [--resolutions 32 64] [--repeat 3]
                               [--drop 0.03 --jitter 0.3]   (perturbed GT grids)
  (default: every STEP file under ../shared/abc)
"""

from __future__ import annotations

import argparse
import glob
import os
import tempfile
import time

import numpy as np

from converters.step.read import sharp_curves
from converters.step.write import preload, write_step
from nerve_cad.evaluation.metrics import chamfer_nerve, hausdorff_nerve
from nerve_cad.fit import fit_curves
from nerve_cad.graph.pwl import grid_to_graph
from nerve_cad.graph.refine import RefineOptions, refine
from nerve_cad.labels.build import build_labels
from nerve_cad.values.frame import Frame
from nerve_cad.values.grid import CurveSet, NerveGrid, PWLGraph

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_GLOB = os.path.join(HERE, "..", "..", "shared", "abc", "*", "*.step")


def _best(fn, repeat, arg=None):
    """(best time, output) of ``repeat`` calls ``fn()``, or ``fn(arg())`` with ``arg()``
    made outside the timing."""
    best, out = np.inf, None
    for _ in range(repeat):
        x = None if arg is None else arg()
        t = time.perf_counter()
        out = fn() if arg is None else fn(x)
        best = min(best, time.perf_counter() - t)
    return best, out


def _fresh(graph: PWLGraph) -> PWLGraph:
    """A copy of ``graph`` without what it memoises (its traced paths...): each timed run
    starts from a graph no earlier run has seen, as in the back end."""
    return PWLGraph(graph.vertices.copy(), graph.edges.copy())


def _perturb(grid, drop: float, jitter: float):
    """The grid with a share ``drop`` of its cubes removed and its points jittered."""
    if drop <= 0 and jitter <= 0:
        return grid
    rng = np.random.default_rng(0)
    keep = rng.random(len(grid)) >= drop
    pts = grid.points[keep] + rng.normal(scale=jitter, size=(int(keep.sum()), 3))
    return NerveGrid(grid.resolution, grid.cubes[keep], grid.faces[keep], np.clip(pts, -1, 1))


def _quality(cs, gt, step):
    """(NerVE CD, NerVE HD) between samples of the fitted curves and the GT polyline."""
    if not len(cs):
        return float("nan"), float("nan")
    fitted = np.vstack([c.sample(step) for c in cs.curves])
    return chamfer_nerve(fitted, gt).value, hausdorff_nerve(fitted, gt).value


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("steps", nargs="*")
    ap.add_argument("--resolutions", type=int, nargs="+", default=[32, 64])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument(
        "--drop",
        type=float,
        default=0.0,
        help="perturb the GT grids: drop this share of cubes (seeded)",
    )
    ap.add_argument(
        "--jitter",
        type=float,
        default=0.0,
        help="perturb the GT grids: Gaussian noise on the cube-local points "
        "(cube-local units, the cube spans [-1, 1])",
    )
    args = ap.parse_args()
    paths = args.steps or sorted(glob.glob(DEFAULT_GLOB))
    header = (
        f"{'model':>10} {'r':>4} {'cubes':>6} {'graph ms':>9} {'refine ms':>10} "
        f"{'fit ms':>8} {'total ms':>9} {'write ms':>9} {'ms/curve':>8} {'CD':>9} {'HD':>7} "
        f"{'HD kp':>7}  curves"
    )
    preload()
    out_step = os.path.join(tempfile.mkdtemp(), "edges.step")
    print(header)
    totals: dict[int, list[float]] = {r: [] for r in args.resolutions}
    for path in paths:
        name = os.path.basename(path).split("_")[0]
        curves = sharp_curves(path)
        if not curves:
            print(f"{name:>10}  no sharp curves, skipped")
            continue
        pts = np.vstack([c.sample(max(c.length() / 64, 1e-9)) for c in curves])
        frame = Frame.from_points(pts)
        labels = build_labels(curves, frame, tuple(args.resolutions))
        gt_counts = " ".join(f"{k}={v}" for k, v in sorted(CurveSet(curves).counts().items()))
        print(f"{name:>10}   GT sharp curves: {gt_counts}")
        gt = labels.polyline.points
        step = 0.1 * 2.0 / max(args.resolutions)
        exact = not (args.drop or args.jitter)  # GT grids; perturbed ones stand for predictions
        for r in args.resolutions:
            grid = _perturb(labels.grids[r], args.drop, args.jitter)
            tg, graph = _best(lambda grid=grid: grid_to_graph(grid), args.repeat)
            tr, refined = _best(
                lambda g, r=r, exact=exact: refine(g, resolution=r, exact=exact), args.repeat,
                lambda g=graph: _fresh(g),
            )
            tf, cs = _best(
                lambda g, r=r, exact=exact: fit_curves(g, resolution=r, exact=exact), args.repeat,
                lambda g=refined: _fresh(g),
            )
            total = tg + tr + tf
            totals[r].append(total)
            tw, _ = _best(lambda cs=cs: write_step(cs, out_step), args.repeat)
            cd, hd = _quality(cs, gt, step)
            no_brep = RefineOptions(keep_protruding=True)
            kept = fit_curves(refine(graph, resolution=r, options=no_brep, exact=exact),
                              resolution=r, exact=exact)
            _, hd_kp = _quality(kept, gt, step)
            counts = " ".join(f"{k}={v}" for k, v in sorted(cs.counts().items()))
            print(
                f"{name:>10} {r:>4} {len(grid):>6} {tg * 1e3:>9.1f} {tr * 1e3:>10.1f} "
                f"{tf * 1e3:>8.1f} {total * 1e3:>9.1f} {tw * 1e3:>9.1f} "
                f"{tw * 1e3 / max(len(cs), 1):>8.2f} {cd:>9.2e} {hd:>7.4f} {hd_kp:>7.4f}"
                f"  {counts}"
            )
    for r, t in totals.items():
        if t:
            print(f"r={r}: mean back-end time {np.mean(t) * 1e3:.1f} ms over {len(t)} models")


if __name__ == "__main__":
    main()

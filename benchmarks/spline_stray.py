"""Fitted curves that stray from their own polyline, counted by type, on predicted grids.

Each item's cloud goes through the model (``predict_grid``, the model's thresholds and
passes) and the back end (``grid_to_curves``); each fitted curve is sampled as ``evaluate``
samples it, and its largest distance to the refined PWL graph's samples is compared with
``--cubes`` cube edges. A curve farther than that from the polyline it was fitted to has
left its data (docs/benchmarks.md, "B-splines that stray from their polyline").

Usage:
    python benchmarks/spline_stray.py DATASET [--split val] [--model M] [--resolution R]
        [--cubes 1.0] [--limit N]
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", type=Path)
    ap.add_argument("--split", default="val")
    ap.add_argument("--model", default=None, help="weights (default: the shipped model)")
    ap.add_argument("--resolution", type=int, default=None)
    ap.add_argument("--cubes", type=float, default=1.0,
                    help="a curve strays when farther than this many cube edges (1.0)")
    ap.add_argument("--limit", type=int, default=None)
    args = ap.parse_args(argv)

    from tqdm import tqdm

    from nerve_cad.data.item import load_item
    from nerve_cad.evaluation.evaluate import EVAL_STEP_CUBES, polyline_samples
    from nerve_cad.evaluation.metrics import nearest_distances
    from nerve_cad.model.data import list_items
    from nerve_cad.model.infer import load_inference_model
    from nerve_cad.model.predict import predict_grid
    from nerve_cad.pipeline.backend import grid_to_curves

    model = load_inference_model(args.model, resolution=args.resolution)
    r = int(model.config.resolution)
    step, bound = EVAL_STEP_CUBES * 2.0 / r, args.cubes * 2.0 / r
    items = list_items(args.dataset, None if args.split == "all" else args.split)
    items = items[: args.limit] if args.limit else items
    stray, total, parts = Counter(), Counter(), 0
    for _, path in tqdm(items, desc="spline_stray", unit="item"):
        be = grid_to_curves(predict_grid(model, load_item(path)["points"]))
        if len(be.curves) == 0:
            continue
        pwl = polyline_samples(be.refined.vertices, be.refined.edges, step)
        far = False
        for curve in be.curves.curves:
            kind = type(curve).__name__
            total[kind] += 1
            if nearest_distances(curve.sample(step), pwl).max() > bound:
                stray[kind] += 1
                far = True
        parts += far
    print(f"{args.dataset} split {args.split}, {len(items)} items, r = {r}, model "
          f"{args.model or 'shipped'}: curves farther than {args.cubes} l from their "
          f"polyline, in {parts} items\n")
    print("| type | stray | fitted |")
    print("|---|---|---|")
    for kind in sorted(total):
        print(f"| {kind} | {stray[kind]} | {total[kind]} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

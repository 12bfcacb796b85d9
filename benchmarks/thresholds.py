"""Occupancy thresholds and refinement options on predicted grids: grid and curve figures.

The network runs once per item (``predict_occupancy``, the model's passes); each pair then
thresholds the same averaged occupancy (``Occupancy.grid``: hysteresis, ``low = threshold``
being plain thresholding), runs the back end and scores it as ``nerve-cad evaluate`` does:
R_o / P_o of the cubes above the threshold, curve CD / HD (NerVE forms), the two directed
maxima of HD (produced -> GT: spurious curves; GT -> produced: missed ones) and curve recall /
precision at l/2; mean over items. ``--refine`` adds rows with ``RefineOptions`` fields
changed (``min_path_vertices=5,multipath_distance_cubes=2``: the paper's N_p and delta_p),
each on every pair.

Usage:
    python benchmarks/thresholds.py DATASET [--split val] [--model M] [--resolution R]
        [--pairs 0.7:0.7 0.7:0.4 ...] [--refine FIELD=V,FIELD=V ...] [--limit N]
        [--threads 1]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

DEFAULT_PAIRS = ("0.5:0.5", "0.6:0.6", "0.7:0.7", "0.8:0.8", "0.7:0.5", "0.7:0.4", "0.8:0.4",
                 "0.7:0.3")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", type=Path)
    ap.add_argument("--split", default="val")
    ap.add_argument("--model", default=None, help="weights (default: the shipped model)")
    ap.add_argument("--resolution", type=int, default=None)
    ap.add_argument("--pairs", nargs="+", default=list(DEFAULT_PAIRS),
                    help="threshold:low pairs (low = threshold: plain thresholding)")
    ap.add_argument("--refine", nargs="+", default=[], metavar="FIELD=V,...",
                    help="also these RefineOptions changes (each a row per pair)")
    ap.add_argument("--limit", type=int, default=None)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)

    from dataclasses import fields, replace

    import torch
    from tqdm import tqdm

    from nerve_cad.data.item import load_item
    from nerve_cad.evaluation import metrics
    from nerve_cad.evaluation.evaluate import (
        EVAL_STEP_CUBES,
        EVAL_TOLERANCE_CUBES,
        curveset_samples,
        scored_truth,
    )
    from nerve_cad.graph.refine import RefineOptions
    from nerve_cad.model import load_model
    from nerve_cad.model.data import list_items
    from nerve_cad.model.metrics import grid_metrics
    from nerve_cad.model.predict import predict_occupancy
    from nerve_cad.pipeline.backend import grid_to_curves

    torch.set_num_threads(args.threads)
    model = load_model(args.model, resolution=args.resolution, device="cpu")
    r = int(model.config.resolution)
    pairs = [tuple(float(x) for x in p.split(":")) for p in args.pairs]
    if any(not 0 <= low <= t <= 1 for t, low in pairs):
        print("thresholds: each pair is threshold:low with 0 <= low <= threshold <= 1",
              file=sys.stderr)
        return 2
    def value(field: str, text: str):
        default = getattr(RefineOptions(), field)
        if isinstance(default, bool):
            return text.lower() in ("1", "true", "yes")
        return text if isinstance(default, str) else type(default)(float(text))

    variants = {"defaults": RefineOptions()}
    names = {f.name for f in fields(RefineOptions)}
    for spec in args.refine:
        changes = dict(kv.split("=", 1) for kv in spec.split(","))
        if not set(changes) <= names:
            print(f"thresholds: unknown RefineOptions field in {spec!r}", file=sys.stderr)
            return 2
        variants[spec] = replace(RefineOptions(), **{k: value(k, v) for k, v in changes.items()})
    items = list_items(args.dataset, None if args.split == "all" else args.split)
    items = items[: args.limit] if args.limit else items
    step, tol = EVAL_STEP_CUBES * 2.0 / r, EVAL_TOLERANCE_CUBES * 2.0 / r
    rows = {(p, v): [] for p in pairs for v in variants}
    for _, path in tqdm(items, desc="thresholds", unit="item"):
        arrays = load_item(path)
        gt_grid, gt = scored_truth(arrays, r)  # a scan against what it saw, as evaluate does
        occupancy = predict_occupancy(model, arrays["points"])
        for (t, low), name in rows:
            g = grid_metrics(occupancy.grid(t, t), gt_grid)
            be = grid_to_curves(occupancy.grid(t, low), refine_options=variants[name])
            s = curveset_samples(be.curves, step)
            if len(s) == 0:  # nothing left: the item counts in the grid figures only
                rows[((t, low), name)].append([g.recall, g.precision] + [np.nan] * 6)
                continue
            d_pg, d_gp = metrics.nearest_distances(s, gt), metrics.nearest_distances(gt, s)
            f = metrics.from_distances(d_pg, d_gp)
            rows[((t, low), name)].append([
                g.recall, g.precision, f["cd_nerve"].value, *f["hd_nerve"],
                np.mean(d_gp <= tol), np.mean(d_pg <= tol)])
    print(f"{args.dataset} split {args.split}, {len(items)} items, r = {r}, model "
          f"{args.model or 'shipped'}, {model.passes} passes; mean over items\n")
    print("| threshold | low | refinement | R_o | P_o | CD (NerVE) | HD (NerVE) | "
          "max d spurious | max d missed | curve R | curve P | no curve |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for ((t, low), name), v in rows.items():
        v = np.asarray(v, np.float64)
        m = np.nanmean(v, axis=0)
        print(f"| {t} | {low} | {name} | {m[0]:.3f} | {m[1]:.3f} | {m[2]:.4f} | {m[3]:.3f} | "
              f"{m[4]:.3f} | {m[5]:.3f} | {m[6]:.3f} | {m[7]:.3f} | "
              f"{int(np.isnan(v[:, 2]).sum())} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

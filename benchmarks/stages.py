"""Where the curves lose their place: the predicted grid against the GT at each back-end stage.

For each item of a dataset split, the model (extract's default choice, ``--resolution``, or
the file ``--model``) predicts the grid once, with its thresholds, as ``evaluate`` does; the
back end (``grid_to_curves``, defaults) then runs on it. Four sets of samples are compared
with the item's GT polyline (samples every l / 10; a scan item against the GT its cloud saw,
as ``evaluate`` scores it):

  cube points   the curve point of every occupied cube (no edges)
  PWL graph     the cubes joined by their face flags (``BackendResult.graph``)
  refined       after reconnection and removal (``BackendResult.refined``)
  fitted        the fitted curves

For each set, the mean over items of: the share of its samples within l / 2 of the GT
(precision's form), the share of GT samples within l / 2 of it (recall's form), the two
directed maxima (GT -> set: missed; set -> GT: invented) and their mean (HD, NerVE's form),
in frame units. A stage that falls below the one before it is where the figure is lost.

    python benchmarks/stages.py DATASET [--split val] [--resolution auto|32|64] [--model M.pt]
        [--limit N] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nerve_cad.commands import resolution_arg  # noqa: E402

STAGES = ("cube points", "PWL graph", "refined", "fitted")
FIGURES = ("precision", "recall", "missed", "invented", "hd_nerve")


def _figures(produced, gt, tolerance: float) -> dict:
    from nerve_cad.evaluation import metrics

    d_pg, d_gp = metrics.nearest_both(produced, gt)
    hd = metrics.from_distances(d_pg, d_gp)["hd_nerve"]
    return {"precision": float((d_pg <= tolerance).mean()),
            "recall": float((d_gp <= tolerance).mean()), "missed": hd.b_to_a,
            "invented": hd.a_to_b, "hd_nerve": hd.value}


def _stage_samples(grid, step: float) -> dict:
    from nerve_cad.evaluation.evaluate import curveset_samples, polyline_samples
    from nerve_cad.pipeline.backend import grid_to_curves

    be = grid_to_curves(grid)
    out = {"cube points": grid.global_points()}
    for name, graph in (("PWL graph", be.graph), ("refined", be.refined)):
        if graph.edges.shape[0]:
            out[name] = polyline_samples(graph.vertices, graph.edges, step)
    if len(be.curves):
        out["fitted"] = curveset_samples(be.curves, step)
    return out


def inference_model(path: Path | None, resolution):
    """The numpy model that ``--model`` / ``--resolution`` name: the file at its own
    resolution (a resolution other than "auto" must be its), else the shipped model at
    ``resolution``, or for "auto" the ModelChoice of the two shipped ones that extract uses.

    Raises:
        NerveInputError: a missing or bad file, or one at another resolution.
    """
    from nerve_cad.model import ModelChoice, load_inference_model

    asked = None if resolution == "auto" else int(resolution)
    if path is not None:
        return load_inference_model(path, resolution=asked)
    if asked is None:
        return ModelChoice.shipped(load_inference_model)
    return load_inference_model(resolution=asked)


def item_stages(arrays: dict, model) -> dict:
    """{stage: figures} of one item (a stage left empty is absent), with "resolution"."""
    import numpy as np

    from nerve_cad.data.item import is_scan_item
    from nerve_cad.evaluation.evaluate import (
        EVAL_STEP_CUBES,
        EVAL_TOLERANCE_CUBES,
        polyline_samples,
        visible_truth,
    )
    from nerve_cad.model.choice import ModelChoice
    from nerve_cad.model.predict import occupancy_thresholds, predict_occupancy
    from nerve_cad.values.grid import NerveGrid

    pts = np.asarray(arrays["points"])
    if isinstance(model, ModelChoice):
        model = model.pick(pts).model
    r = int(model.config.resolution)
    l = 2.0 / r
    gt = polyline_samples(arrays["gt_points"], arrays["gt_edges"], EVAL_STEP_CUBES * l)
    if is_scan_item(arrays):
        gt = visible_truth(NerveGrid.from_arrays(arrays, r), gt, pts)[1]
    grid = predict_occupancy(model, pts).grid(*occupancy_thresholds(model))
    row: dict = {"resolution": r}
    if len(grid) and len(gt):
        for name, samples in _stage_samples(grid, EVAL_STEP_CUBES * l).items():
            row[name] = _figures(samples, gt, EVAL_TOLERANCE_CUBES * l)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("dataset", type=Path, help="dataset folder (build-dataset)")
    ap.add_argument("--split", default="val", help="train, val or test (default val)")
    ap.add_argument("--resolution", type=resolution_arg, default="auto")
    ap.add_argument("--model", type=Path, help="a model file in place of the shipped ones")
    ap.add_argument("--limit", type=int, default=0, help="the first N items only")
    ap.add_argument("--json", type=Path, help="write the per-item figures here")
    args = ap.parse_args(argv)

    from tqdm import tqdm

    from nerve_cad.data.item import load_item
    from nerve_cad.errors import NerveInputError
    from nerve_cad.model.data import list_items

    try:
        items = list_items(args.dataset, args.split)
        model = inference_model(args.model, args.resolution)
    except NerveInputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    items = items[: args.limit] if args.limit > 0 else items
    t0 = time.perf_counter()
    rows = {iid: item_stages(load_item(path), model)
            for iid, path in tqdm(items, desc="items", unit="item")}
    print(f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; {args.dataset} {args.split}: "
          f"{len(rows)} items, resolution {args.resolution}, model "
          f"{args.model or 'shipped'}, {time.perf_counter() - t0:.0f} s\n")
    print("| stage | items | within l/2 of the GT | GT within l/2 | missed max | invented max "
          "| HD (NerVE) |")
    print("|---|---|---|---|---|---|---|")
    for stage in STAGES:
        got = [row[stage] for row in rows.values() if stage in row]
        if not got:
            continue
        mean = {k: sum(g[k] for g in got) / len(got) for k in FIGURES}
        print(f"| {stage} | {len(got)} | {mean['precision']:.3f} | {mean['recall']:.3f} | "
              f"{mean['missed']:.4f} | {mean['invented']:.4f} | {mean['hd_nerve']:.4f} |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

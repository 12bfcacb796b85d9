"""Back-end options on a network's grids: each variant paired against the defaults.

The model (``--resolution``, or the file ``--model``) predicts each item's grid once, as
``evaluate`` does (4 passes, the model's thresholds; a scan item scored against the GT its
cloud saw), and the grids are cached (``--cache FILE``: a second run with the same file
skips the network). Every variant then runs the back end (``grid_to_curves``) on the same
grids with one ``RefineOptions`` or ``FitOptions`` field changed, and its fitted curves'
figures (evaluate's: NerVE-form HD and CD, recall and precision at l/2) are paired item by
item against the defaults' (``nerve_cad.evaluation.paired``: mean of B - A and its 95%
bootstrap interval).

A variant is ``refine:FIELD=VALUE`` or ``fit:FIELD=VALUE`` (a number, ``inf``, ``true`` or
``false``).

Usage:
    python benchmarks/backend_options.py DATASET [--split val] [--resolution 64]
        [--model M.pt] [--cache grids.pkl] refine:min_path_vertices=4 fit:knot_ratio=0.3 ...
"""

from __future__ import annotations

import argparse
import dataclasses
import pickle
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

FIGURES = (("fitted", "hd_nerve"), ("fitted", "cd_nerve"), ("fitted", "recall"),
           ("fitted", "precision"))


def _value(text: str):
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    number = float(text)
    return int(number) if number.is_integer() and "." not in text and "inf" not in low \
        else number


def _variant(spec: str):
    """(name, RefineOptions or None, FitOptions or None) of ``refine:F=V`` / ``fit:F=V``."""
    from nerve_cad.fit.options import FitOptions
    from nerve_cad.graph.refine import RefineOptions

    stage, _, assignment = spec.partition(":")
    field, _, value = assignment.partition("=")
    kinds = {"refine": RefineOptions, "fit": FitOptions}
    if stage not in kinds or not value:
        raise SystemExit(f"backend_options: bad variant {spec!r}: write refine:FIELD=VALUE "
                         "or fit:FIELD=VALUE")
    names = {f.name for f in dataclasses.fields(kinds[stage])}
    if field not in names:
        raise SystemExit(f"backend_options: {kinds[stage].__name__} has no field {field!r} "
                         f"(fields: {', '.join(sorted(names))})")
    options = kinds[stage](**{field: _value(value)})
    return (spec, options, None) if stage == "refine" else (spec, None, options)


def _predicted_grids(args) -> tuple[int, list]:
    """(r, [(item id, predicted grid, GT samples)]), from ``--cache`` when it exists."""
    import numpy as np
    from tqdm import tqdm

    from nerve_cad.data.item import load_item
    from nerve_cad.evaluation.evaluate import scored_truth
    from nerve_cad.model.data import list_items
    from nerve_cad.model.infer import load_inference_model
    from nerve_cad.model.predict import occupancy_thresholds, predict_occupancy

    if args.cache and args.cache.exists():
        with open(args.cache, "rb") as f:
            return pickle.load(f)
    model = load_inference_model(args.model, resolution=args.resolution)
    r = int(model.config.resolution)
    threshold, low = occupancy_thresholds(model, None, None)
    rows = []
    for iid, path in tqdm(list_items(args.dataset, args.split), desc="network", unit="item"):
        a = load_item(path)
        gt = scored_truth(a, r)[1]
        occupancy = predict_occupancy(model, np.asarray(a["points"]))
        rows.append((iid, occupancy.grid(threshold, low), gt))
    if args.cache:
        with open(args.cache, "wb") as f:
            pickle.dump((r, rows), f)
    return r, rows


def _score(r: int, rows: list, refine_options, fit_options) -> list[dict]:
    """evaluate-like items (id, status, fitted figures) of one back-end variant."""
    from nerve_cad.evaluation.evaluate import (
        EVAL_STEP_CUBES,
        EVAL_TOLERANCE_CUBES,
        curve_figures,
        curveset_samples,
    )
    from nerve_cad.pipeline.backend import grid_to_curves

    step, tol = EVAL_STEP_CUBES * 2.0 / r, EVAL_TOLERANCE_CUBES * 2.0 / r
    items = []
    for iid, grid, gt in rows:
        be = grid_to_curves(grid, refine_options=refine_options, fit_options=fit_options)
        if len(grid) == 0 or len(be.curves) == 0 or len(gt) == 0:
            items.append({"id": iid, "status": "failed"})
            continue
        fitted = curve_figures(curveset_samples(be.curves, step), gt, tol)._asdict()
        items.append({"id": iid, "status": "ok", "fitted": fitted})
    return items


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", type=Path)
    ap.add_argument("variants", nargs="+", help="refine:FIELD=VALUE or fit:FIELD=VALUE")
    ap.add_argument("--split", default="val")
    ap.add_argument("--resolution", type=int, default=64)
    ap.add_argument("--model", default=None, help="weights (default: the shipped model)")
    ap.add_argument("--cache", type=Path, help="predicted grids kept here between runs")
    args = ap.parse_args(argv)
    variants = [_variant(v) for v in args.variants]

    from nerve_cad.evaluation.paired import paired_figures

    r, rows = _predicted_grids(args)
    base = _score(r, rows, None, None)
    print(f"{args.dataset} split {args.split}, {len(rows)} items, r = {r}, model "
          f"{args.model or 'shipped'}; B - A against the defaults (95% interval)\n")
    head = " | ".join(f"{n}" for _, n in FIGURES)
    print(f"| variant | {head} |\n|---|" + "---|" * len(FIGURES))
    cells = [f"{p.mean_a:.4f}" for p in paired_figures(base, base, FIGURES, resamples=10)]
    print(f"| defaults | {' | '.join(cells)} |")
    for name, refine_options, fit_options in variants:
        paired = paired_figures(base, _score(r, rows, refine_options, fit_options), FIGURES)
        cells = [f"{p.mean_b:.4f} ({p.diff:+.4f}; {p.low:+.4f}, {p.high:+.4f})" for p in paired]
        print(f"| {name} | {' | '.join(cells)} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Do lines come back as lines and circles as circles? Curve types on a dataset's STEP parts.

For each item of the split whose source is a STEP file (``build-dataset`` items of
``../shared/abc_real``, say), the shipped models (extract's default choice, or
``--resolution``; or the model file ``--model``, at its own resolution) predict its grid
once; the back end then fits it with the default ``FitOptions`` and with each ``--variant``
(``NAME:FIELD=VALUE,...``), and the fitted curves are compared with the source's typed sharp
curves (``nerve_cad.evaluation.roundtrip.compare_curves``, the ``nerve-cad roundtrip``
figures: source frame, l = 2 / 32). Printed per variant, over the parts: for each source
curve type the shares of its length that come back as a Line, a Circle (full or arc), an
Ellipse or a BSpline, or are missed (samples pooled over the parts); the type agreement (the
covered source length whose nearest output curve has its type; pooled); how many output
curves a source curve comes back as (the round trip's ``pieces``: the mean, and the share in
one piece, pooled over the source curves that came back); and the mean over parts of HD
(NerVE form), CD, recall and precision.

    python benchmarks/curve_types.py DATASET [--split val] [--resolution auto|32|64]
        [--model M.pt] [--variant "paper:split_smooth=False,predicted_tolerance_cubes=0"]
        [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from stages import inference_model  # noqa: E402

from nerve_cad.commands import resolution_arg  # noqa: E402

KINDS = ("Line", "Circle", "Ellipse", "BSpline")


def _variant(text: str):
    """NAME:FIELD=VALUE,... -> (name, {field: value}) with Python literal values."""
    import ast

    name, _, body = text.partition(":")
    fields = {}
    for part in filter(None, body.split(",")):
        k, _, v = part.partition("=")
        fields[k.strip()] = ast.literal_eval(v.strip())
    if not name or not fields:
        raise argparse.ArgumentTypeError(f"--variant {text!r}: give NAME:FIELD=VALUE,...")
    return name, fields


def _pooled(figures: list[dict]) -> tuple[float, float, int]:
    """Pieces figures of several parts (``compare_curves``' ``pieces``, or one type's entry
    of it) pooled over their source curves: (mean pieces, share in one piece, curves);
    NaN figures where no curve came back."""
    back = [p for p in figures if p.get("curves")]
    n = sum(p["curves"] for p in back)
    if not n:
        return float("nan"), float("nan"), 0
    return (sum(p["mean"] * p["curves"] for p in back) / n,
            sum(p["one_piece"] * p["curves"] for p in back) / n, n)


def _items(dataset: Path, split: str):
    from nerve_cad.data.dataset import load_item

    man = json.loads((dataset / "manifest.json").read_text())
    for m in man["items"]:
        if m.get("split") == split and m.get("status") == "ok" and \
                str(m.get("source", "")).lower().endswith((".step", ".stp")):
            yield m["id"], load_item(dataset / f"{m['id']}.npz")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", type=Path)
    ap.add_argument("--split", default="val")
    ap.add_argument("--resolution", type=resolution_arg, default="auto")
    ap.add_argument("--model", type=Path, help="a model file (train --export) in place of "
                    "the shipped ones; --resolution, if given, must be its own")
    ap.add_argument("--variant", type=_variant, action="append", default=[],
                    help="NAME:FIELD=VALUE,... FitOptions fields for one more column")
    ap.add_argument("--json", type=Path, help="write the per-part figures here")
    args = ap.parse_args(argv)
    if not (args.dataset / "manifest.json").is_file():
        print(f"error: {args.dataset}: no manifest.json; build it with nerve-cad "
              "build-dataset", file=sys.stderr)
        return 2

    import numpy as np

    from converters.step.roundtrip import read_sharp
    from nerve_cad import constants
    from nerve_cad.errors import NerveInputError
    from nerve_cad.evaluation.roundtrip import compare_curves
    from nerve_cad.fit import FitOptions
    from nerve_cad.model import ModelChoice
    from nerve_cad.model.predict import occupancy_thresholds, predict_occupancy
    from nerve_cad.pipeline.backend import grid_to_curves
    from nerve_cad.values.frame import Frame
    from nerve_cad.values.grid import curveset_from_frame

    try:
        chosen = inference_model(args.model, args.resolution)
    except NerveInputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    variants = {"default": FitOptions(), **{n: replace(FitOptions(), **f) for n, f in args.variant}}
    parts: dict[str, list[dict]] = {n: [] for n in variants}
    seconds = {n: 0.0 for n in variants}
    t0 = time.perf_counter()
    for iid, item in _items(args.dataset, args.split):
        pts = np.asarray(item["points"])
        model = chosen.pick(pts).model if isinstance(chosen, ModelChoice) else chosen
        grid = predict_occupancy(model, pts).grid(*occupancy_thresholds(model))
        src = read_sharp(str(item["source"]))
        frame = Frame.from_bounds(src.lo, src.hi, half_extent=constants.ROUNDTRIP_HALF_EXTENT)
        item_frame = Frame(np.asarray(item["frame_center"]), float(item["frame_scale"]))
        for name, opts in variants.items():
            t = time.perf_counter()
            be = grid_to_curves(grid, fit_options=opts)
            seconds[name] += time.perf_counter() - t
            if not len(be.curves):
                continue
            out = curveset_from_frame(be.curves, item_frame).curves
            rep = compare_curves([e.curve for e in src.sharp], out, frame, resolution=32,
                                 source_types=[e.kind for e in src.sharp])
            parts[name].append({"id": iid, "resolution": grid.resolution,
                                "samples": rep["samples"]["source"], **{
                                    k: rep[k] for k in ("hd_nerve", "cd_nerve", "recall",
                                                        "precision", "types", "pieces")}})
    n = len(parts["default"])
    print(f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; {args.dataset} "
          f"{args.split}: {n} STEP parts, resolution "
          f"{args.resolution if isinstance(chosen, ModelChoice) else chosen.config.resolution}, "
          f"model {args.model or 'shipped'}, "
          f"{time.perf_counter() - t0:.0f} s\n")
    head = "| variant | agreement | " + " | ".join(f"{k} as {k}" for k in ("Line", "Circle")) + \
        " | Line as BSpline | Circle as BSpline | BSpline as BSpline | pieces | one piece | HD | " \
        "CD | recall | " \
        "precision | back end s/part |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for name, rows in parts.items():
        share = {}
        for k in KINDS:
            w = [(r["samples"] * r["types"]["by_source"][k]["share"], r["types"]["by_source"][k])
                 for r in rows if k in r["types"]["by_source"]]
            tot = sum(a for a, _ in w)
            share[k] = {o: sum(a * row[o] for a, row in w) / tot if tot else float("nan")
                        for o in KINDS + ("missed",)}
        covered = [r["samples"] * (1 - sum(row["share"] * row["missed"]
                                           for row in r["types"]["by_source"].values()))
                   for r in rows]
        agree = sum(c * (r["types"]["agreement"] or 0) for c, r in zip(covered, rows,
                                                                       strict=True)) / sum(covered)
        pieces, one, _ = _pooled([r["pieces"] for r in rows])
        mean = {k: float(np.mean([r[k] for r in rows])) for k in ("hd_nerve", "cd_nerve",
                                                                    "recall", "precision")}
        print(f"| {name} | {agree:.3f} | {share['Line']['Line']:.3f} | "
              f"{share['Circle']['Circle']:.3f} | {share['Line']['BSpline']:.3f} | "
              f"{share['Circle']['BSpline']:.3f} | {share['BSpline']['BSpline']:.3f} | "
              f"{pieces:.2f} | {one:.3f} | "
              f"{mean['hd_nerve']:.4f} | {mean['cd_nerve']:.5f} | {mean['recall']:.3f} | "
              f"{mean['precision']:.3f} | {seconds[name] / max(n, 1):.3f} |")
    print("\nPieces by source type (output curves per source curve that came back; share in "
          "one piece; curves):\n")
    head = "| variant | " + " | ".join(KINDS) + " |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for name, rows in parts.items():
        cells = []
        for k in KINDS:
            mean, one, n = _pooled([r["pieces"]["by_source"].get(k, {}) for r in rows])
            cells.append(f"{mean:.2f}, {one:.3f}, {n}" if n else "-")
        print(f"| {name} | " + " | ".join(cells) + " |")
    if args.json:
        args.json.write_text(json.dumps(parts))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Evaluate a trained model (and the oracle) on a dataset folder made by build-dataset.

Per item of the chosen split, at resolution r (cube edge l = 2 / r), in the item's frame
(the part's box in [-0.9, 0.9]^3):

  R_o, P_o   occupancy recall / precision of the predicted grid against the GT grid
  C_e        share of correctly occupied cubes whose three face flags are all right
  D_p        mean distance between predicted and GT curve points of those cubes (frame units)
  PWL        the refined PWL graph's edges (sampled) against the GT curves
  fitted     the fitted lines / arcs / circles / B-splines (sampled) against the GT curves
  oracle     PWL and fitted with the GT grid in place of the prediction

Curve distances in two forms (d_pg: produced sample -> nearest GT sample; d_gp reverse;
every set sampled every l / 10):

  CD   official NerVE: mean(d_pg^2) + mean(d_gp^2)      (squared frame units; "cd_nerve")
       plain: (mean(d_pg) + mean(d_gp)) / 2               (frame units; "cd_mean")
  HD   official NerVE: (max(d_pg) + max(d_gp)) / 2        ("hd_nerve")
       plain: the true Hausdorff max(max(d_pg), max(d_gp)) ("hd")

Curve recall / precision ("recall", "precision" of fitted and oracle_fitted): the shares of
GT samples within l / 2 of the produced curves and of produced samples within l / 2 of the
GT. Items whose cloud is a simulated scan (build-dataset --scan-views) are scored against
the GT their cloud saw: the GT cubes and curve samples within one cube of a cube holding a
point (--full-gt: against all of it).

The table shows the official forms; --json has both. The summary is the mean and median over
the items evaluated. An item whose prediction leaves no curve (nothing predicted, nothing left
after refinement) is "partial": listed with the reason, its R_o/P_o count, its CD/HD are
missing (the summary's "n" says how many items each figure covers). An item that fails (not
readable, no grid at r) is listed with its reason and the exit status is 1. The GT curves of
a preview are the item's GT polyline (drawn as degree-1 B-splines).

--model defaults to the shipped model at --resolution (nerve_cad/model/weights/nerve{r}.pt;
32 and 64 ship, 32 is the default; --resolution auto scores each item with the model that
extract's default picks for its cloud, "resolution" of each item's counts); at a resolution
none ships, the command says so and exits
2 (use --oracle-only, or pass --model). --json prints one
object: {"dataset", "model", "resolution", "split", "summary": {"items", "ok", "failed",
"mean": {GROUP: {NAME: x}}, "median": ...}, "items": [{"id", "status", "reason", "grid",
"pwl", "fitted", "oracle_pwl", "oracle_fitted", "counts", "seconds", "png"}]}; GROUP is
grid (recall, precision, face_accuracy, point_distance) or pwl / fitted / oracle_pwl /
oracle_fitted (cd_nerve, hd_nerve, cd_mean, hd; recall and precision for fitted and
oracle_fitted).

Examples:
  nerve-cad evaluate data/synth --limit 20
  nerve-cad evaluate data/synth --model model.pt --split test --json > eval.json
  nerve-cad evaluate data/synth --oracle-only --resolution 64 --png-dir previews
  nerve-cad evaluate dense --resolution 64 --points 32768   # as extract reads dense clouds
  nerve-cad evaluate /shared/ds --split all --scheduler tcp://head:8786 --json > eval.json
"""

from __future__ import annotations

import json
import os

from . import resolution_arg

HELP = "R_o, P_o, C_e, D_p and curve CD/HD of a model (and the oracle) on a dataset"

__all__ = ["HELP", "add_arguments", "run"]


def add_arguments(parser) -> None:
    parser.add_argument("dataset", metavar="DATASET", help="dataset folder (build-dataset)")
    parser.add_argument("--model", metavar="M", default=None,
                        help="checkpoint or exported weights (default: the shipped model)")
    parser.add_argument("--resolution", "-r", type=resolution_arg, default=None,
                        help="grid resolution: which shipped model (32, 64, or auto: per item "
                        "the one extract's default picks for its cloud), or the one --model "
                        "must have (default: the model's; 32 with --oracle-only)")
    parser.add_argument("--split", default="test",
                        help="train, val, test (default) or all")
    parser.add_argument("--limit", type=int, default=None, metavar="N",
                        help="evaluate at most N items")
    parser.add_argument("--oracle-only", action="store_true",
                        help="no network: the back end on the GT grids only")
    parser.add_argument("--no-oracle", action="store_true", help="skip the oracle column")
    parser.add_argument("--threshold", type=float, default=None,
                        help="occupancy threshold (default: the model's own)")
    parser.add_argument("--low-threshold", type=float, default=None,
                        help="hysteresis threshold, at most --threshold (default: the model's, "
                        "0.4; equal to --threshold: plain thresholding)")
    parser.add_argument("--passes", type=int, choices=(1, 2, 3, 4), default=None,
                        help="test-time augmentation passes (default: the model's own)")
    parser.add_argument("--points", type=int, default=None, metavar="N",
                        help="each pass reads at most N points of an item's cloud, its own "
                        "subsample where the cloud holds several, as extract reads a dense "
                        "scan (default: the whole cloud every pass)")
    parser.add_argument("--keep-protruding", action="store_true",
                        help="back end without the B-rep constraint (keep dangling branches)")
    parser.add_argument("--full-gt", action="store_true",
                        help="score scan items against all of their GT, also what the scan "
                             "did not see (default: the GT the cloud saw)")
    parser.add_argument("--png-dir", metavar="D", default=None,
                        help="write a PNG preview per item here (curves over points, GT below)")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="evaluate on a Dask cluster: a scheduler's address "
                        "(tcp://host:8786) or 'local' for a LocalCluster of --workers "
                        "processes here; each worker loads the model once (docs/cluster.md)")
    parser.add_argument("--workers", type=int, default=2,
                        help="--scheduler local: worker processes (default 2)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _f(x, fmt):
    return "-" if x is None or x != x else format(x, fmt)


def _row(it) -> str:
    g, p, f, op, of = it.grid, it.pwl, it.fitted, it.oracle_pwl, it.oracle_fitted

    def cd(c):
        return f"{_f(c.cd_nerve, '.2e') if c else '-':>9} {_f(c.hd_nerve, '.4f') if c else '-':>7}"

    grid = (f"{_f(g.recall, '.3f'):>6} {_f(g.precision, '.3f'):>6} {_f(g.face_accuracy, '.3f'):>6}"
            f" {_f(g.point_distance, '.4f'):>7}") if g else f"{'-':>6} {'-':>6} {'-':>6} {'-':>7}"
    return f"{it.id[:16]:16} {grid}  {cd(p)}  {cd(f)}  {cd(op)}  {cd(of)}"


def run(args) -> int:
    # checks every flag, then evaluates and prints: the command's script, top to bottom
    from ..errors import NerveInputError
    from ..evaluation.evaluate import evaluate_dataset

    if args.oracle_only and args.model:
        raise NerveInputError(args.model, "--oracle-only uses no model; drop one of the two")
    if args.limit is not None and args.limit < 1:
        raise NerveInputError(None, f"--limit must be >= 1, got {args.limit}")
    if args.oracle_only and args.no_oracle:
        raise NerveInputError(None, "--oracle-only with --no-oracle leaves nothing to evaluate")
    if args.png_dir is not None:
        try:
            import nerve_cad.evaluation.preview  # noqa: F401
        except ImportError as err:
            raise NerveInputError(args.png_dir, f"PNG previews are not available in this "
                                  f"install ({err}); drop --png-dir") from err
    model = None
    model_name = None
    if not args.oracle_only:
        import torch

        from ..model.checkpoint import load_model, shipped_weights
        from . import checked_thresholds

        if args.threads:
            torch.set_num_threads(int(args.threads))
        if args.resolution == "auto":
            if args.model is not None or args.scheduler is not None:
                raise NerveInputError(args.model, "--resolution auto picks between the "
                                      "shipped models on this machine; drop --model and "
                                      "--scheduler, or give a resolution")
            from ..model.choice import ModelChoice

            model = ModelChoice.shipped(load_model)
            models, r = model.models, None
            model_name = " / ".join(map(str, model.paths))
        else:
            path = args.model or shipped_weights(args.resolution)
            model = load_model(path, resolution=args.resolution)
            models, r = (model,), int(model.config.resolution)
            model_name = str(path)
        for m in models:
            if args.passes is not None:
                m.passes = args.passes
            checked_thresholds(m, args.threshold, args.low_threshold)
    elif args.resolution == "auto":
        raise NerveInputError(None, "--oracle-only needs a resolution, not auto")
    else:
        r = int(args.resolution or 32)
    if r is not None and r < 1:
        raise NerveInputError(None, f"--resolution must be >= 1, got {r}")
    split = None if args.split == "all" else args.split
    if split not in (None, "train", "val", "test"):
        raise NerveInputError(None, f"--split must be train, val, test or all, got "
                              f"{args.split!r}")
    if args.points is not None and args.points < 1:
        raise NerveInputError(None, f"--points must be >= 1, got {args.points}")
    if args.workers < 1:
        raise NerveInputError(None, f"--workers must be >= 1, got {args.workers}")
    if args.scheduler is not None:
        from ..cluster import require_dask

        require_dask()
    ev = evaluate_dataset(
        args.dataset, resolution=r, model=model, split=split, limit=args.limit,
        oracle=not args.no_oracle, threshold=args.threshold, low_threshold=args.low_threshold,
        keep_protruding=args.keep_protruding, visible_gt=False if args.full_gt else None,
        png_dir=args.png_dir,
        scheduler=args.scheduler, workers=args.workers,
        model_spec=(args.model and os.path.abspath(args.model), args.passes),
        pass_points=args.points,
    )
    status = 1 if ev.failed() else 0
    if args.json:
        print(json.dumps({
            "dataset": str(args.dataset), "model": model_name, "resolution": r or "auto",
            "split": args.split, "summary": ev.summary,
            "items": [it.to_json() for it in ev.items],
        }))
        return status
    print(f"dataset {args.dataset}, split {args.split}, r = {r or 'auto'}, model "
          f"{model_name or '(none: oracle only)'}")
    print("CD = NerVE's mean(d^2) sum (frame units^2), HD = NerVE's mean of the two maxima")
    head = (f"{'item':16} {'R_o':>6} {'P_o':>6} {'C_e':>6} {'D_p':>7}  "
            f"{'PWL CD':>9} {'HD':>7}  {'fit CD':>9} {'HD':>7}  "
            f"{'orPWL CD':>9} {'HD':>7}  {'orFit CD':>9} {'HD':>7}")
    print(head)
    for it in ev.items:
        if it.status != "failed":
            print(_row(it))
    s = ev.summary
    for stat in ("mean", "median"):
        m = s[stat]
        parts = []
        if "grid" in m:
            g = m["grid"]
            parts.append(f"R_o {_f(g.get('recall'), '.3f')} P_o {_f(g.get('precision'), '.3f')} "
                         f"C_e {_f(g.get('face_accuracy'), '.3f')} "
                         f"D_p {_f(g.get('point_distance'), '.4f')}")
        for grp in ("pwl", "fitted", "oracle_pwl", "oracle_fitted"):
            if grp in m:
                c = m[grp]
                rp = (f", curve recall {c['recall']:.3f} precision {c['precision']:.3f}"
                      if "recall" in c else "")
                parts.append(f"{grp} CD {c['cd_nerve']:.2e} HD {c['hd_nerve']:.4f} "
                             f"(plain CD {c['cd_mean']:.4f} HD {c['hd']:.4f}{rp})")
        print(f"{stat:6} over {s['ok'] + s['partial']} items: " + "; ".join(parts))
    for it in ev.partial():
        print(f"partial {it.id}: {it.reason}")
    for it in ev.failed():
        print(f"failed  {it.id}: {it.reason}")
    return status

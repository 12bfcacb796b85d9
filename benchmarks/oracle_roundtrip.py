"""Oracle round trip (issue 4): STEP -> GT grid -> back end -> STEP, against the source STEP.

For each model (the shared ABC STEP files, parts from ``nerve_cad.data.synth.make_part`` with a
seed outside the training corpus's, and a few hand-built cadquery parts), at each
resolution: ``converters.step.roundtrip.oracle_roundtrip`` (sharp B-rep edges -> frame -> GT
labels -> ``backend.grid_to_curves`` -> model coordinates -> ``write_step`` -> read back ->
the ``nerve-cad roundtrip`` figures in the source's half-extent-1 frame; tolerance l / 2
with l = 2 / r). Prints one markdown row per model and resolution, then the medians and
the share of models meeting the target (HD <= l / 2, recall and precision >= 0.98).

HD is the true Hausdorff distance between the samples of the written curves and the
source's sharp curves, in the source's frame (largest box side spanning [-1, 1]); HDn is
NerVE's (mean of the two directed maxima). Times: back end = refinement + fitting (the
PWL extraction is under a millisecond and not included), write = write_step.

--details lists, for each model and resolution off target, the source curves not found
(kind, length, worst distance in l) and the output curves off the source.

Usage:
    python benchmarks/oracle_roundtrip.py [--resolutions 32 64] [--synth-seed 999999]
        [--synth-count 8] [--no-abc] [--no-parts] [--details] [--stages]
        [--keep-protruding] [--min-path-vertices N] [--multipath-distance D]
        [--fit-tolerance T] [--paper] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from converters.step.roundtrip import oracle_roundtrip  # noqa: E402
from nerve_cad.fit import FitOptions  # noqa: E402
from nerve_cad.graph.refine import RefineOptions  # noqa: E402
from nerve_cad.values.curves import curve_type_name  # noqa: E402

HERE = Path(__file__).resolve().parents[1]
TARGET_RP = 0.98


def hand_parts():
    """(name, cadquery shape) of hand-built parts: what a mechanical part commonly has."""
    import cadquery as cq

    plate = (
        cq.Workplane("XY").box(80, 50, 10).edges("|Z").fillet(6)
        .faces(">Z").workplane().rect(56, 30, forConstruction=True).vertices().hole(6)
        .faces(">Z").workplane().slot2D(30, 10).cutBlind(-4)
    )
    flange = (
        cq.Workplane("XY").circle(40).extrude(8)
        .faces(">Z").workplane().circle(18).extrude(20)
        .faces(">Z").workplane().hole(16)
        .faces("<Z").workplane().polarArray(30, 0, 360, 6).hole(5)
        .edges(">Z").chamfer(1.5)
    )
    ell = (
        cq.Workplane("XY").box(60, 40, 12)
        .faces(">Z").workplane().ellipse(18, 9).cutBlind(-6)
        .faces(">Z").workplane().center(22, 12).circle(4).cutThruAll()
    )
    return [("hand_plate", plate.val()), ("hand_flange", flange.val()),
            ("hand_ellipse", ell.val())]


def synth_parts(seed: int, count: int):
    from nerve_cad.data.synth import make_part

    out = []
    for i in range(count):
        solid, spec = make_part(seed, i)
        out.append((f"s{seed}_{i:02d}", solid, spec.name))
    return out


def _row(name, res, l_cubes):
    r = res.report
    l = 2.0 / res.resolution
    fs, fo = r["curves_found"]["source"], r["curves_found"]["output"]
    ok = r["hd"] <= 0.5 * l and r["recall"] >= TARGET_RP and r["precision"] >= TARGET_RP
    return (
        f"| {name} | {res.resolution} | {fs[1]} | {res.cubes} | {fo[1]} | {r['recall']:.4f} | "
        f"{r['precision']:.4f} | {r['hd']:.4f} ({r['hd'] / l:.2f} l) | {r['hd_nerve']:.4f} | "
        f"{r['cd_nerve']:.2e} | {fs[0]}/{fs[1]} | {fo[0]}/{fo[1]} | "
        f"{res.seconds['backend']:.3f} | {res.seconds['write']:.3f} | "
        f"{'yes' if ok else 'no'} |"
    ), ok


def _details(name, res):
    r = res.report
    l = 2.0 / res.resolution
    tol = r["tolerance"]
    lines = []
    for i, w in enumerate(r["per_curve"]["source"]):
        if w > tol:
            c = res.source_curves[i]
            lines.append(f"    missed  source #{i} {res.source_kinds[i]} length "
                         f"{c.length():.4g} (model units), worst {w / l:.2f} l")
    for i, w in enumerate(r["per_curve"]["output"]):
        if w > tol:
            c = res.curves.curves[i] if i < len(res.curves.curves) else None
            kind = curve_type_name(c) if c is not None else "?"
            lines.append(f"    spurious output #{i} {kind}, worst {w / l:.2f} l")
    if lines:
        print(f"  {name} r={res.resolution}:")
        print("\n".join(lines))


def _segments(vertices, edges, step):
    """Dense samples (K, 3) of a polyline graph's segments."""
    v = np.asarray(vertices, np.float64)
    e = np.asarray(edges, np.int64).reshape(-1, 2)
    if e.shape[0] == 0:
        return v
    a, b = v[e[:, 0]], v[e[:, 1]]
    n = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / step).astype(int), 1)
    t = np.concatenate([np.linspace(0, 1, k + 1) for k in n])
    rep = np.repeat(np.arange(len(n)), n + 1)
    return a[rep] + t[:, None] * (b - a)[rep]


def stage_figures(res) -> dict:
    """recall / precision / HD (source frame) of each stage's curves vs the source's.

    Stages: gt (the GT polyline), grid (the grid's PWL graph: cube points joined along face
    flags), refined (after refinement), fitted (the CurveSet before the STEP write), step
    (the written file read back: the report).
    """
    from nerve_cad.evaluation import metrics
    from nerve_cad.evaluation.roundtrip import sample_in_frame

    r = res.report
    step, tol = r["step"], r["tolerance"]
    src, _ = sample_in_frame(res.source_curves, res.compare_frame, step)
    f, cf = res.frame, res.compare_frame

    def to_cmp(x):
        return cf.to_frame(f.from_frame(x))

    be = res.backend
    sets = {
        "gt": _segments(to_cmp(res.gt_polyline.points), res.gt_polyline.edges, step),
        "grid": _segments(to_cmp(be.graph.vertices), be.graph.edges, step),
        "refined": _segments(to_cmp(be.refined.vertices), be.refined.edges, step),
        "fitted": sample_in_frame(res.curves.curves, cf, step)[0],
    }
    out = {}
    for k, pts in sets.items():
        rp = metrics.recall_precision(src, pts, tolerance=tol)
        out[k] = (rp.recall, rp.precision, metrics.hausdorff(src, pts).value)
    out["step"] = (r["recall"], r["precision"], r["hd"])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--abc-dir", type=Path, default=HERE.parent / "shared" / "abc")
    ap.add_argument("--resolutions", type=int, nargs="+", default=[32, 64])
    ap.add_argument("--synth-seed", type=int, default=999999)
    ap.add_argument("--synth-count", type=int, default=8)
    ap.add_argument("--no-abc", action="store_true")
    ap.add_argument("--no-parts", action="store_true")
    ap.add_argument("--details", action="store_true")
    ap.add_argument("--keep-protruding", action="store_true",
                    help="refine without the B-rep constraint (keep dangling branches)")
    ap.add_argument("--min-path-vertices", type=int, default=None,
                    help="refinement N_p (default 3, the paper's 5)")
    ap.add_argument("--multipath-distance", type=float, default=None,
                    help="refinement delta_p in cubes (default 1, the paper's 2; 0 = no merging)")
    ap.add_argument("--fit-tolerance", type=float, default=None,
                    help="line and arc acceptance in cubes (defaults 0.5 and 0.35); "
                         "circles get 1.6x it")
    ap.add_argument("--paper", action="store_true",
                    help="the paper's refinement (mean-Chamfer multi-paths, 2-core B-rep rule, "
                         "isolated pairs removed) and the earlier fit tolerances (arcs 0.5, "
                         "circles 1 cube, corners always moved, no noise scaling, no tiny "
                         "circles, no conic-path test): the figures before issue 4's changes")
    ap.add_argument("--stages", action="store_true",
                    help="per stage (gt, grid, refined, fitted, step) recall/precision/HD")
    ap.add_argument("--json", type=Path, default=None, help="write all reports to this file")
    args = ap.parse_args(argv)
    refine_fields = {}
    fit_fields = {}
    if args.paper:
        refine_fields.update(multipath_metric="chamfer", protruding_keep_cubes=float("inf"),
                             keep_pairs=False, min_path_vertices=5, multipath_distance_cubes=2.0,
                             reconnect_distance_cubes=4.0)
        fit_fields = {"arc_tolerance_cubes": 0.5, "circle_max_deviation_cubes": 1.0,
                      "junction_on_line_cubes": float("inf"), "adapt_to_noise": False,
                      "tiny_circles": False, "smooth_conics": False}
    if args.min_path_vertices is not None:  # over --paper's values
        refine_fields["min_path_vertices"] = args.min_path_vertices
    if args.multipath_distance is not None:
        refine_fields["multipath_distance_cubes"] = args.multipath_distance
    if args.fit_tolerance is not None:  # over --paper's tolerances
        fit_fields.update(line_tolerance_cubes=args.fit_tolerance,
                          arc_tolerance_cubes=args.fit_tolerance,
                          circle_max_deviation_cubes=1.6 * args.fit_tolerance)
    refine_options = RefineOptions(**refine_fields)
    fit_options = FitOptions(**fit_fields)

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        models: list[tuple[str, Path, str]] = []
        if not args.no_abc:
            for p in sorted(args.abc_dir.glob("*/*.step")):
                models.append((p.name.split("_")[0], p, "ABC"))
        if not args.no_parts:
            parts = [(n, s, "hand") for n, s in hand_parts()]
            parts += [(n, s, spec) for n, s, spec in synth_parts(args.synth_seed,
                                                                 args.synth_count)]
            for n, s, what in parts:
                p = tmp / f"{n}.step"
                s.exportStep(str(p))
                models.append((n, p, what))
        print("| model | r | sharp | cubes | out | recall | precision | HD | HDn | CDn | "
              "source found | output on source | back end s | write s | on target |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
        per_r: dict[int, list] = {r: [] for r in args.resolutions}
        dump = []
        failed = []
        for name, path, what in models:
            t0 = time.perf_counter()
            try:
                results = oracle_roundtrip(path, tmp, resolutions=args.resolutions,
                                           keep_protruding=args.keep_protruding,
                                           refine_options=refine_options,
                                           fit_options=fit_options)
            except Exception as err:  # a model that fails is listed, not fatal
                failed.append((name, f"{type(err).__name__}: {err}"))
                print(f"| {name} | - | failed: {err} |", flush=True)
                continue
            for res in results:
                row, ok = _row(name, res, 2.0 / res.resolution)
                print(row, flush=True)
                per_r[res.resolution].append((res, ok))
                if args.details and not ok:
                    _details(name, res)
                if args.stages and not ok:
                    l = 2.0 / res.resolution
                    st = stage_figures(res)
                    print("  stages (recall/precision/HD in l): " + "; ".join(
                        f"{k} {a:.3f}/{b:.3f}/{c / l:.2f}" for k, (a, b, c) in st.items()))
                rep = {k: v for k, v in res.report.items()}
                dump.append({"model": name, "what": what, "resolution": res.resolution,
                             "cubes": res.cubes, "seconds": res.seconds, **rep,
                             "total_s": time.perf_counter() - t0})
        print()
        for r, rows in per_r.items():
            if not rows:
                continue
            l = 2.0 / r
            rep = [x.report for x, _ in rows]
            med = {k: float(np.median([x[k] for x in rep]))
                   for k in ("hd", "hd_nerve", "cd_nerve", "recall", "precision")}
            be = float(np.median([x.seconds["backend"] for x, _ in rows]))
            wr = float(np.median([x.seconds["write"] for x, _ in rows]))
            n_ok = sum(ok for _, ok in rows)
            print(f"r={r}: {len(rows)} models; median HD {med['hd']:.4f} "
                  f"({med['hd'] / l:.2f} l, target <= 0.5 l), HDn {med['hd_nerve']:.4f}, "
                  f"CDn {med['cd_nerve']:.2e}, recall {med['recall']:.4f}, precision "
                  f"{med['precision']:.4f}; back end {be:.3f} s, write {wr:.3f} s (median); "
                  f"{n_ok}/{len(rows)} models on target")
        for name, why in failed:
            print(f"failed: {name}: {why}")
    if args.json:
        args.json.write_text(json.dumps(dump, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Our back end against the official NerVE post-processing, on the same grids, same machine.

The official code (uhzoaix/NerVE ``utils/pwl2CAD/CAD_curve.py`` and the ``eval_cad_curve.py``
it imports) is not part of this project: fetch it into a folder of your own, with an
environment that has its dependencies (numpy, scipy, trimesh, scikit-learn,
timeout-decorator). Three steps, the first and last with this project's environment:

    python benchmarks/official_backend.py ours --work W      # grids + our times
    OFFICIAL_PYTHON benchmarks/official_backend.py official --work W --official-dir D
    python benchmarks/official_backend.py table --work W     # Markdown table, medians

Grids: the sharp curves of the shared ABC STEP models, GT labels at r = 32 and 64 (as
benchmarks/backend.py), unperturbed and with 3-5% of the cubes dropped and the cube points
jittered (``backend._perturb``). Ours: best of 3 of refine and fit (and the PWL graph);
theirs: best of 3 of ``PWLCurve`` (its KD-tree and neighbour lists), ``curve_cleaning``,
``construct_endpts_graph``, ``path_smoothing(niter=3)`` and ``CAD_fitting``, with the
parameters of its ``generate_CAD_curves`` and its grid size k set to the grid's r.
"""

from __future__ import annotations

import argparse
import glob
import os
import pickle
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROWS = [("gt", 32, 0.0, 0.0, "ground truth"), ("gt", 64, 0.0, 0.0, "ground truth"),
        ("p5_015", 32, 0.05, 0.15, "5% dropped, jitter 0.15 l"),
        ("p5_03", 64, 0.05, 0.3, "5% dropped, jitter 0.3 l"),
        ("p3_03", 64, 0.03, 0.3, "3% dropped, jitter 0.3 l")]
PARAM = {"query_ball_radius": 4, "extend_max_count": 6, "delete_max_length": 5,
         "closed_path_dist": 2, "only_extend": False}


def ours(work: Path, abc: Path) -> None:
    sys.path.insert(0, str(HERE.parent))
    sys.path.insert(0, str(HERE))
    from backend import _best, _fresh, _perturb

    from converters.step.read import sharp_curves
    from nerve_cad.fit import fit_curves
    from nerve_cad.graph.pwl import grid_to_graph
    from nerve_cad.graph.refine import refine
    from nerve_cad.labels.build import build_labels
    from nerve_cad.values.frame import Frame

    (work / "grids").mkdir(parents=True, exist_ok=True)
    times = {}
    for path in sorted(glob.glob(str(abc / "*" / "*.step"))):
        name = os.path.basename(path).split("_")[0]
        curves = sharp_curves(path)
        if not curves:
            continue
        pts = np.vstack([c.sample(max(c.length() / 64, 1e-9)) for c in curves])
        labels = build_labels(curves, Frame.from_points(pts), (32, 64))
        for tag, r, drop, jitter, _ in ROWS:
            grid = _perturb(labels.grids[r], drop, jitter)
            exact = not (drop or jitter)
            graph = grid_to_graph(grid)
            with open(work / "grids" / f"{name}_{tag}_{r}.pkl", "wb") as f:
                pickle.dump({"points": graph.vertices.copy(), "edges": graph.edges.tolist()}, f)
            tg, _ = _best(lambda grid=grid: grid_to_graph(grid), 3)
            tr, refined = _best(lambda g, r=r, exact=exact: refine(g, resolution=r, exact=exact),
                                3, lambda g=graph: _fresh(g))
            tf, _ = _best(lambda g, r=r, exact=exact: fit_curves(g, resolution=r, exact=exact),
                          3, lambda g=refined: _fresh(g))
            times[(name, tag, r)] = (tg, tr, tf)
            print(f"{name} {tag} r={r}: graph {tg * 1e3:.1f} refine {tr * 1e3:.1f} "
                  f"fit {tf * 1e3:.1f} ms", flush=True)
    with open(work / "ours.pkl", "wb") as f:
        pickle.dump(times, f)


def official(work: Path, official_dir: Path) -> None:
    sys.path.insert(0, str(official_dir))
    import CAD_curve  # the official module, from official_dir

    out = Path(tempfile.mkdtemp()) / "cad_curves.pkl"
    times = {}
    for path in sorted((work / "grids").glob("*.pkl")):
        name, rest = path.stem.split("_", 1)
        tag, r = rest.rsplit("_", 1)
        r = int(r)
        best, problem = np.inf, ""
        for _ in range(3):
            try:
                t = time.perf_counter()
                curve = CAD_curve.PWLCurve(str(path))
                # its grid size is fixed at 64: set the attributes that depend on it to r
                curve.k, curve.k_base = r, np.asarray([1, r, r * r])
                curve.step = 2.0 / r
                curve.points_idx = ((curve.points + 1) / curve.step).astype(int)
                curve.set_parameters(PARAM)
                curve.curve_cleaning()
                paths = curve.construct_endpts_graph()
                points = curve.path_smoothing(paths, niter=3)
                curve.CAD_fitting(points, paths, str(out))
                best = min(best, time.perf_counter() - t)
            except Exception as err:  # the official code's failures are counted, not fatal
                problem = f"{type(err).__name__}: {err}"
                break
        times[(name, tag, r)] = (best, problem)
        print(f"{name} {tag} r={r}: {best * 1e3:.1f} ms {problem}", flush=True)
    with open(work / "official.pkl", "wb") as f:
        pickle.dump(times, f)


def table(work: Path) -> None:
    with open(work / "ours.pkl", "rb") as f:
        mine = pickle.load(f)
    with open(work / "official.pkl", "rb") as f:
        theirs = pickle.load(f)
    print("| grids | r | models | official ms | ours refine + fit ms | ours graph + refine + "
          "fit ms | ratio (refine + fit) / official | per-model ratio median / max | "
          "official failures |")
    print("|---|---|---|---|---|---|---|---|---|")
    for tag, r, _, _, label in ROWS:
        keys = [k for k in mine if k[1:] == (tag, r) and k in theirs]
        ok = [k for k in keys if np.isfinite(theirs[k][0])]
        if not ok:
            continue
        off = np.median([theirs[k][0] for k in ok]) * 1e3
        rf = np.median([mine[k][1] + mine[k][2] for k in keys]) * 1e3
        allt = np.median([sum(mine[k]) for k in keys]) * 1e3
        per = [(mine[k][1] + mine[k][2]) / theirs[k][0] for k in ok]
        print(f"| {label} | {r} | {len(keys)} | {off:.1f} | {rf:.1f} | {allt:.1f} | "
              f"{rf / off:.2f} | {np.median(per):.2f} / {max(per):.2f} | "
              f"{len(keys) - len(ok)} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("step", choices=("ours", "official", "table"))
    ap.add_argument("--work", type=Path, required=True, help="folder for grids and times")
    ap.add_argument("--official-dir", type=Path, default=None,
                    help="folder holding the official CAD_curve.py (step 'official')")
    ap.add_argument("--abc", type=Path, default=HERE.parents[1] / "shared" / "abc")
    args = ap.parse_args(argv)
    if args.step == "ours":
        ours(args.work, args.abc)
    elif args.step == "official":
        if args.official_dir is None:
            ap.error("the official step needs --official-dir")
        official(args.work, args.official_dir)
    else:
        table(args.work)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

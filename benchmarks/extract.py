"""Extraction figures: whole-process time, time per stage, peak memory, scaling.

    python benchmarks/extract.py                 # all tables (several minutes on 2 cores)
    python benchmarks/extract.py --quick         # the 16384-point table only
    python benchmarks/extract.py --against ../old  # whole extract, this checkout / another
    python benchmarks/extract.py --dense 131072  # a dense cloud: default / --points 16384

Tables (Markdown, for docs/benchmarks.md):
1. `nerve-cad extract examples/scan.ply` as a user runs it (a fresh process each time):
   wall time, time per stage from --json, peak memory (max RSS of the child).
2. Network time, sparse vs dense path, same model, same cloud (in-process, warm).
3. extract against point count (4k .. 1M points sampled on examples/part.step), a fresh
   process each time: with the default subsampling (to the model's count, 32768 at 64^3 and
   16384 at 32^3) and with --points N (the network on every point).
4. Network time against resolution (32, 64, 128) at 16384 points: the shipped model at 32;
   at 64 and 128 an untrained network of the same shape (time does not depend on weights).
5. Back-end time (grid -> curves) against the number of occupied cubes, on the ground-truth
   grids of the shared STEP models at r = 32, 64, 128.
6. Whole extract against resolution, composed from 1, 4 and 5 (no trained model at 64 or
   128 ships, so the back end's time at those resolutions comes from ground-truth grids).

``--against DIR`` (a checkout of another commit, e.g. ``git worktree add ../old COMMIT``)
prints only a paired table: the two checkouts' extract of the example in alternating fresh
processes (``PYTHONPATH`` picks the checkout), medians of the wall time and of each stage,
and their ratio, so that a busy machine slows both alike.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
SCAN = REPO / "examples" / "scan.ply"
PART = REPO / "examples" / "part.step"


def _child(args: list[str], env: dict | None = None) -> tuple[float, dict, float]:
    """Run one command in a fresh process: (wall s, its --json report, peak MiB).

    The command runs under a small ``sh`` that forks it: a process forked straight from
    this one (which may hold torch and a model by now) would start with this process's
    resident set as its own high-water mark, and Linux keeps that mark across ``exec``.
    Peak MiB is the command's own ``peak_mib`` report (largest of its processes), else the
    ``sh``'s children's maximum.
    """
    wrapped = ["/bin/sh", "-c", '"$@"; rc=$?; exit $rc', "sh", *args]
    t = time.perf_counter()
    # a neutral working folder: ``python -m`` puts it first on sys.path, ahead of PYTHONPATH,
    # so run from a checkout it would import that checkout whatever PYTHONPATH says
    proc = subprocess.run(wrapped, capture_output=True, text=True, env=env,
                          cwd=tempfile.gettempdir())
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} failed: {proc.stderr.strip()}")
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    peak = report.get("peak_mib")
    if isinstance(peak, dict):
        peak = max(peak.values())
    if peak is None:
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    return wall, report, float(peak)


def _extract(scan, out, *extra, env: dict | None = None) -> tuple[float, dict, float]:
    return _child([sys.executable, "-m", "nerve_cad", "extract", str(scan), "-o", str(out),
                   "--json", *map(str, extra)], env=env)


def table_against(reps: int, tmp: Path, other: Path, resolution: int | None = None) -> None:
    """This checkout's extract of the example against ``other``'s, interleaved (at the
    shipped model of ``resolution``, default the default one)."""
    extra = [] if resolution is None else ["--resolution", resolution]
    trees = {"this": REPO, "other": other.resolve()}
    runs: dict[str, list] = {k: [] for k in trees}
    for _ in range(reps):
        for name, tree in trees.items():
            env = dict(os.environ, PYTHONPATH=str(tree))
            runs[name].append(_extract(SCAN, tmp / f"{name}.step", *extra, env=env))
    flag = "" if resolution is None else f" --resolution {resolution}"
    print(f"\n`nerve-cad extract examples/scan.ply{flag}`, {reps} fresh processes each, "
          "alternating; "
          f"this = {REPO}, other = {trees['other']}; medians:\n")
    stages = [k for k in runs["this"][0][1]["seconds"] if k in runs["other"][0][1]["seconds"]]
    print("| checkout | wall | " + " | ".join(stages) + " | peak MiB |")
    print("|---|---|" + "---|" * (len(stages) + 1))
    med = {}
    for name, rs in runs.items():
        med[name] = [statistics.median(r[0] for r in rs)] + [
            statistics.median(r[1]["seconds"][k] for r in rs) for k in stages]
        peak = statistics.median(r[2] for r in rs)
        print(f"| {name} | " + " | ".join(f"{v:.3f}" for v in med[name]) + f" | {peak:.0f} |")
    ratio = [a / b if b > 0 else float("nan") for a, b in zip(med["this"], med["other"],
                                                              strict=True)]
    print("| this / other | " + " | ".join(f"{v:.2f}" for v in ratio) + " | |")


def table_process(reps: int, tmp: Path) -> dict:
    runs = [_extract(SCAN, tmp / "e.step") for _ in range(reps)]
    walls = [r[0] for r in runs]
    stages = runs[-1][1]["seconds"]
    print(f"\n`nerve-cad extract examples/scan.ply` (16384 points, 32^3), "
          f"{reps} fresh processes:\n")
    print(f"- whole process wall time: median {statistics.median(walls):.2f} s "
          f"(min {min(walls):.2f}, max {max(walls):.2f}); peak memory {runs[-1][2]:.0f} MiB")
    print(f"- curves: {runs[-1][1]['curves']}, cubes {runs[-1][1]['cubes']}\n")
    print("| stage | " + " | ".join(stages) + " |")
    print("|---|" + "---|" * len(stages))
    med = {k: statistics.median(r[1]["seconds"][k] for r in runs) for k in stages}
    print("| seconds (median) | " + " | ".join(f"{v:.3f}" for v in med.values()) + " |")
    mem = runs[-1][1]["peak_mib"]
    print("\n(`total` is inside the process, after Python start-up and imports; the wall time "
          f"includes them. Peak memory: the larger of the main process ({mem['main']:.0f} MiB) "
          f"and the STEP writer process it forks ({mem.get('writer', 0):.0f} MiB); together "
          "at most their sum, less the pages they share.)")
    return {"wall": statistics.median(walls), "seconds": med, "peak_mib": runs[-1][2]}


def table_sparse_dense(reps: int) -> None:
    import torch

    from converters.points import load_points
    from nerve_cad.model import load_model, predict_grid
    from nerve_cad.pipeline.scan import prepare_scan

    pts = prepare_scan(load_points(SCAN).points).points.astype(np.float32)
    print("\nNetwork time, same shipped model and cloud (16384 points), warm, "
          f"torch threads {torch.get_num_threads()}:\n")
    print("| path | median s | cubes |")
    print("|---|---|---|")
    for mode in ("sparse", "dense"):
        model = load_model(mode=mode, device="cpu")
        predict_grid(model, pts)
        ts, n = [], 0
        for _ in range(reps):
            t = time.perf_counter()
            n = len(predict_grid(model, pts))
            ts.append(time.perf_counter() - t)
        print(f"| {mode} | {statistics.median(ts):.3f} | {n} |")


def _part_cloud(n: int, tmp: Path) -> Path:
    from converters.step.mesh import mesh_shape
    from converters.step.read import read_step
    from nerve_cad.data.sampling import sample_surface

    shape = read_step(PART)
    mesh = mesh_shape(shape, linear_deflection=0.05)
    pts = sample_surface(mesh.vertices, mesh.faces, n, seed=0)
    path = tmp / f"cloud_{n}.npy"
    np.save(path, pts.astype(np.float32))
    return path


def _net(report: dict) -> float:
    """kNN search + network seconds of an extract --json report."""
    return report["seconds"].get("knn", 0.0) + report["seconds"]["network"]


def table_points(tmp: Path, counts) -> None:
    print("\nextract against point count (examples/part.step sampled; fresh process each):\n")
    print("| points | wall s (default: the model's count) | kNN + network s | peak MiB "
          "| wall s (--points N) | kNN + network s | peak MiB |")
    print("|---|---|---|---|---|---|---|")
    for n in counts:
        cloud = _part_cloud(n, tmp)
        a = _extract(cloud, tmp / "a.step")
        b = _extract(cloud, tmp / "b.step", "--points", n)
        print(f"| {n} | {a[0]:.2f} | {_net(a[1]):.3f} | {a[2]:.0f} "
              f"| {b[0]:.2f} | {_net(b[1]):.3f} | {b[2]:.0f} |")


def table_dense(reps: int, tmp: Path, n: int) -> None:
    """A cloud of ``n`` points sampled on examples/part.step: extract's default (each model
    reads its own count a pass) against ``--points 16384`` (16384 a pass), alternating."""
    cloud = _part_cloud(n, tmp)
    runs = {"default": [], "--points 16384": []}
    for _ in range(reps):
        runs["default"].append(_extract(cloud, tmp / "a.step"))
        runs["--points 16384"].append(_extract(cloud, tmp / "b.step", "--points", 16384))
    print(f"\nextract of {n} points sampled on examples/part.step, {reps} fresh processes "
          "each, alternating; medians:\n")
    print("| run | points used | per pass | resolution | wall s | network s | peak MiB | curves |")
    print("|---|---|---|---|---|---|---|---|")
    for name, rs in runs.items():
        rep = rs[-1][1]
        print(f"| {name} | {rep['points']['used']} | {rep['points']['per_pass']} "
              f"| {rep['resolution']} "
              f"| {statistics.median(r[0] for r in rs):.2f} "
              f"| {statistics.median(r[1]['seconds']['network'] for r in rs):.3f} "
              f"| {statistics.median(r[2] for r in rs):.0f} | {sum(rep['curves'].values())} |")


def _resolution_child(r: int, reps: int) -> None:
    """In a fresh process: the network at resolution r on the example scan (JSON line)."""
    import torch

    from converters.points import load_points
    from nerve_cad.model import NerveConfig, NerveNet, load_model, predict_grid
    from nerve_cad.pipeline.scan import prepare_scan

    pts = prepare_scan(load_points(SCAN).points).points.astype(np.float32)
    shipped = load_model(mode="sparse", device="cpu")
    if r == shipped.config.resolution:
        model, what = shipped, "shipped"
    else:
        cfg = {**shipped.config.to_dict(), "resolution": r}
        model, what = NerveNet(NerveConfig(**cfg), mode="sparse").eval(), "untrained"
    with torch.no_grad():
        decoded = len(model(torch.as_tensor(pts)).cubes)
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        predict_grid(model, pts)
        ts.append(time.perf_counter() - t)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps({"r": r, "weights": what, "seconds": statistics.median(ts),
                      "decoded": decoded, "peak_mib": peak}))


def table_resolution(reps: int) -> dict:
    print("\nNetwork against resolution (16384 points, sparse path, warm; a fresh process per "
          "r: peak memory of read + prepare + network):\n")
    print("| r | weights | median s | decoded cubes | peak MiB |")
    print("|---|---|---|---|---|")
    rows = {}
    for r in (32, 64, 128):
        _, row, _ = _child([sys.executable, __file__, "--resolution-child", str(r),
                            "--reps", str(reps)])
        rows[r] = row
        print(f"| {r} | {row['weights']} | {row['seconds']:.3f} | {row['decoded']} "
              f"| {row['peak_mib']:.0f} |")
    return rows


def table_backend() -> dict:
    from converters.step.read import step_edges
    from nerve_cad.labels.build import build_labels
    from nerve_cad.pipeline.backend import grid_to_curves
    from nerve_cad.values.frame import Frame

    print("\nBack-end time (grid -> curves) against occupied cubes, ground-truth grids of the "
          "shared STEP models:\n")
    print("| model | r | occupied cubes | back end s |")
    print("|---|---|---|---|")
    times: dict[int, list[float]] = {}
    abc = Path(os.environ.get("NERVE_CAD_ABC_DIR", REPO.parent / "shared" / "abc"))
    for step in sorted(abc.glob("*/*.step")):
        curves = [e.curve for e in step_edges(step) if e.sharp]
        pts = np.vstack([c.sample(max(c.length(), 1e-9) / 64) for c in curves])
        frame = Frame.from_points(pts)
        labels = build_labels(curves, frame, (32, 64, 128))
        for r, grid in sorted(labels.grids.items()):
            t = time.perf_counter()
            grid_to_curves(grid, exact=True)
            times.setdefault(r, []).append(time.perf_counter() - t)
            print(f"| {step.name[:8]} | {r} | {len(grid)} | {times[r][-1]:.3f} |")
    return {r: statistics.median(v) for r, v in times.items()}


def table_estimate(process: dict, resolution: dict, backend: dict) -> None:
    """Whole extract at r = 64, 128 composed from measured parts (no trained model there)."""
    stage = process["seconds"]
    base = process["wall"] - stage["knn"] - stage["network"] - stage["refine"] - stage["fit"] \
        - stage["pwl"]
    print("\nWhole extract against resolution, composed from measured parts: the example's "
          "wall time at 32 without its network and back end, plus the network time above "
          "and the median back-end time on the shared models' ground-truth grids at r "
          "(no trained model at 64 or 128, so an estimate):\n")
    print("| r | network s | back end s (median GT) | estimated whole extract s | peak MiB |")
    print("|---|---|---|---|---|")
    for r in (32, 64, 128):
        net, be = resolution[r]["seconds"], backend[r]
        peak = max(process["peak_mib"], resolution[r]["peak_mib"])
        print(f"| {r} | {net:.3f} | {be:.3f} | {base + net + be:.2f} | {peak:.0f} |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="only the 16384-point tables")
    ap.add_argument("--counts", type=int, nargs="+",
                    default=[4096, 16384, 65536, 262144, 1048576])
    ap.add_argument("--against", type=Path, default=None, metavar="DIR",
                    help="only the paired whole-extract table against another checkout")
    ap.add_argument("--resolution", type=int, default=None,
                    help="with --against: the shipped model of this resolution")
    ap.add_argument("--dense", type=int, default=None, metavar="N",
                    help="only the table of a cloud of N points: the default against "
                    "--points 16384")
    ap.add_argument("--resolution-child", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.resolution_child:
        _resolution_child(args.resolution_child, args.reps)
        return 0
    print(f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} CPUs")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if args.against is not None:
            table_against(args.reps, tmp, args.against, args.resolution)
            return 0
        if args.dense is not None:
            table_dense(args.reps, tmp, args.dense)
            return 0
        process = table_process(args.reps, tmp)
        table_sparse_dense(args.reps)
        if not args.quick:
            table_points(tmp, args.counts)
            resolution = table_resolution(args.reps)
            backend = table_backend()
            table_estimate(process, resolution, backend)
    return 0


if __name__ == "__main__":
    sys.exit(main())

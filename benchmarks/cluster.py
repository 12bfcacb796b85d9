"""build-dataset throughput: the local process pool against a Dask LocalCluster.

For each mode (pool, LocalCluster) and worker count, builds the first --models models of
../shared/abc_real into a fresh folder at the given resolutions and prints models per second
(wall time of the whole ``build_dataset`` call, start-up included), the peak resident memory
of the build processes (the largest ``max_rss_kb`` an item reports: each model is built in a
child process, locally and on a Dask worker alike) and the scheduler's overhead per model
(the LocalCluster's wall time minus the pool's, per model, at the same worker count).

Usage:
    python benchmarks/cluster.py [--models 40] [--resolution 32 64] [--workers 1 2]
        [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

REPO = Path(__file__).resolve().parents[1]


def run(sources, options_kw: dict, *, workers: int, scheduler: str | None) -> dict:
    from converters.cad_model import READER
    from nerve_cad.data.dataset import BuildOptions, build_dataset

    with tempfile.TemporaryDirectory() as tmp:
        opts = BuildOptions(out_dir=tmp, **options_kw)
        t0 = time.perf_counter()
        manifest = build_dataset(sources, tmp, opts, reader=READER, workers=workers,
                                 scheduler=scheduler, progress=False)
        wall = time.perf_counter() - t0
    built = [i for i in manifest.items if i.status == "ok"]
    return {"mode": scheduler or "pool", "workers": workers, "models": len(manifest.items),
            "built": len(built), "failed": manifest.count("failed"), "wall_s": wall,
            "models_per_s": len(manifest.items) / wall,
            "peak_rss_mib": max((i.max_rss_kb for i in built), default=0) / 1024.0,
            "build_s_per_model": sum(i.seconds for i in built) / max(len(built), 1)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--abc-real", type=Path, default=REPO.parent / "shared" / "abc_real")
    ap.add_argument("--models", type=int, default=40, help="first N models (40)")
    ap.add_argument("--resolution", type=int, nargs="+", default=[32, 64])
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)

    from converters.cad_model import find_sources

    sources = find_sources([args.abc_real])[: args.models]
    kw = {"resolutions": tuple(args.resolution), "points": 16384, "seed": 1,
          "split": (0.8, 0.2, 0.0)}
    rows = []
    for w in args.workers:
        for scheduler in (None, "local"):
            rows.append(run(sources, kw, workers=w, scheduler=scheduler))
            print(json.dumps(rows[-1]), file=sys.stderr)
    print(f"build-dataset, {len(sources)} models of abc_real, r = {args.resolution}, "
          "16384 points")
    print("| mode | workers | models/s | wall s | peak RSS per build process MiB | "
          "build s/model | overhead s/model |")
    print("|---|---|---|---|---|---|---|")
    for row in rows:
        pool = next(r for r in rows if r["mode"] == "pool" and r["workers"] == row["workers"])
        over = (row["wall_s"] - pool["wall_s"]) / row["models"] if row["mode"] != "pool" else 0
        row["overhead_s_per_model"] = over
        print(f"| {row['mode']} | {row['workers']} | {row['models_per_s']:.3f} | "
              f"{row['wall_s']:.1f} | {row['peak_rss_mib']:.0f} | "
              f"{row['build_s_per_model']:.2f} | {over:.3f} |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""build-dataset throughput and worker memory on the shared STEP models.

For each resolution, builds every STEP file of the shared ABC folder into a fresh temporary
folder with ``--workers`` processes and prints models/s (ok items over wall time), the
mean per-model time, and the peak resident memory of the worker processes
(``resource.getrusage`` maxrss: the largest of the per-item reports and of
RUSAGE_CHILDREN after the pool has shut down).

    python benchmarks/build_dataset.py [--abc ../shared/abc] [--workers 2] [--points 16384]
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from converters.cad_model import build_cad_dataset  # noqa: E402
from nerve_cad.data.dataset import BuildOptions  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--abc", default=str(REPO.parent / "shared" / "abc"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--points", type=int, default=16384)
    ap.add_argument("--resolutions", type=int, nargs="+", default=[32, 64])
    args = ap.parse_args()
    steps = sorted(Path(args.abc).glob("*/*.step"))
    if not steps:
        print(f"no STEP files under {args.abc}", file=sys.stderr)
        return 2
    print(f"{len(steps)} STEP models, workers={args.workers}, points={args.points}")
    for r in args.resolutions:
        with tempfile.TemporaryDirectory() as tmp:
            opts = BuildOptions(out_dir=tmp, resolutions=(r,), points=args.points)
            t0 = time.perf_counter()
            m = build_cad_dataset([str(s) for s in steps], tmp, opts, workers=args.workers,
                              progress=False)
            wall = time.perf_counter() - t0
        ok = [i for i in m.items if i.status == "ok"]
        children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        peak = max(i.max_rss_kb for i in m.items)
        per = sum(i.seconds for i in ok) / max(len(ok), 1)
        cubes = sum(i.counts.get(f"r{r}_cubes", 0) for i in ok) / max(len(ok), 1)
        print(f"r={r}: {len(ok)}/{len(m.items)} ok, {len(ok) / wall:.2f} models/s "
              f"(wall {wall:.1f} s), {per:.2f} s/model in a worker, "
              f"mean {cubes:.0f} cubes, peak worker RSS {peak / 1024:.0f} MiB "
              f"(RUSAGE_CHILDREN so far {children / 1024:.0f} MiB)")
        for i in m.items:
            if i.status == "failed":
                print(f"  failed {i.id}: {i.reason[:120]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

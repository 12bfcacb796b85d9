"""Training throughput (items per second) of ``nerve-cad train`` on a CPU, by width,
resolution and precision.

Each configuration trains from scratch for --seconds on the dataset's train split (the
training command's own loop: augmentation, forward, loss, backward, Adam step; validation
off), with the same seed and augmentation (8192-16384 points, noise on 30% of the clouds),
and reports the loop's own items/s (loading and augmenting the items included, start-up
excluded). Run it on an otherwise idle machine.

Usage:
    python benchmarks/train_throughput.py DATASET [--widths 64 128] [--resolutions 32 64]
        [--precisions float32 bfloat16] [--seconds 40] [--threads 2] [--procs 1 2]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", nargs="+")
    ap.add_argument("--widths", type=int, nargs="+", default=[64, 128])
    ap.add_argument("--resolutions", type=int, nargs="+", default=[32, 64])
    ap.add_argument("--precisions", nargs="+", default=["float32", "bfloat16"])
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--threads", type=int, default=2, help="torch threads per process")
    ap.add_argument("--procs", type=int, nargs="+", default=[1],
                    help="training processes (train --procs), each measured")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)

    from nerve_cad.model.network import NerveConfig
    from nerve_cad.model.train import TrainOptions, train

    rows = []
    for r in args.resolutions:
        for w in args.widths:
            for prec in args.precisions:
                for procs in args.procs:
                    opts = TrainOptions(epochs=1, min_points=8192, max_points=16384,
                                        noise_probability=0.3, threads=args.threads,
                                        max_minutes=args.seconds / 60.0, progress=False,
                                        precision=prec, procs=procs)
                    with tempfile.TemporaryDirectory() as tmp:
                        res = train(args.dataset, Path(tmp) / "m.pt",
                                    config=NerveConfig(resolution=r, width=w), options=opts)
                    rows.append({"resolution": r, "width": w, "precision": prec,
                                 "procs": procs, "threads": args.threads, "items": res.items,
                                 "items_per_s": res.items_per_s})
                    print(json.dumps(rows[-1]), file=sys.stderr)
    print("| r | width | precision | processes x threads | items/s |")
    print("|---|---|---|---|---|")
    for row in rows:
        print(f"| {row['resolution']} | {row['width']} | {row['precision']} | "
              f"{row['procs']} x {row['threads']} | {row['items_per_s']:.2f} |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

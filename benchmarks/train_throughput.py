"""Training throughput (items per second) of ``nerve-cad train`` on a CPU, by width,
resolution and precision.

Each configuration trains from scratch for --seconds on the dataset's train split (the
training command's own loop: augmentation, forward, loss, backward, Adam step; validation
off), with the same seed and augmentation (8192-16384 points, noise on 30% of the clouds),
and reports the loop's own items/s (loading and augmenting the items included, start-up
excluded). Run it on an otherwise idle machine.

``--against DIR`` (a checkout of another commit, e.g. ``git worktree add ../old COMMIT``)
prints a paired table instead: for ``--rounds`` rounds, each configuration runs in a fresh
process of the other checkout (its own copy of this script, one process of --threads
threads: older checkouts have no ``--procs``) and then of this one for each --procs value
(the threads shared out: ``max(1, threads // procs)`` each), so that a busy machine slows
both alike; the other checkout's items/s is its own definition (before 60dba3a it left the
loading of the items out).

Usage:
    python benchmarks/train_throughput.py DATASET [--widths 64 128] [--resolutions 32 64]
        [--precisions float32 bfloat16] [--seconds 40] [--threads 2] [--procs 1 2]
    python benchmarks/train_throughput.py DATASET --against ../old --widths 64 \
        --resolutions 32 --precisions float32 --procs 1 2 --rounds 2
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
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
    ap.add_argument("--against", type=Path, default=None,
                    help="another checkout: a paired table, this one against it")
    ap.add_argument("--rounds", type=int, default=2, help="with --against (2)")
    args = ap.parse_args(argv)
    if args.against is not None:
        return _paired(args)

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


def _run(checkout: Path, datasets, r, w, prec, seconds, threads, procs=None) -> float:
    """items/s of one configuration, in a fresh process of ``checkout``'s script."""
    cmd = [sys.executable, str(checkout / "benchmarks" / "train_throughput.py"), *datasets,
           "--widths", str(w), "--resolutions", str(r), "--precisions", prec,
           "--seconds", str(seconds), "--threads", str(threads)]
    if procs is not None:
        cmd += ["--procs", str(procs)]
    env = dict(os.environ, PYTHONPATH=str(checkout))
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=checkout)
    rows = [json.loads(line) for line in proc.stderr.splitlines()
            if line.startswith("{") and "items_per_s" in line]
    if proc.returncode != 0 or not rows:
        raise SystemExit(f"train_throughput in {checkout} failed: {proc.stderr[-500:]}")
    return float(rows[-1]["items_per_s"])


def _paired(args) -> int:
    here = Path(__file__).resolve().parents[1]
    other = args.against.resolve()
    datasets = [str(Path(d).resolve()) for d in args.dataset]
    configs = [(r, w, p) for r in args.resolutions for w in args.widths for p in args.precisions]
    got: dict = {}
    for _ in range(args.rounds):
        for r, w, prec in configs:
            got.setdefault((r, w, prec, "other"), []).append(
                _run(other, datasets, r, w, prec, args.seconds, args.threads))
            for procs in args.procs:
                threads = max(1, args.threads // procs)
                got.setdefault((r, w, prec, procs), []).append(
                    _run(here, datasets, r, w, prec, args.seconds, threads, procs))
            print(json.dumps({"resolution": r, "width": w, "precision": prec,
                              "items_per_s": {str(k[3]): v for k, v in got.items()
                                              if k[:3] == (r, w, prec)}}), file=sys.stderr)
    heads = [f"this, {p} x {max(1, args.threads // p)}" for p in args.procs]
    print(f"this = {here}, other = {other} (1 x {args.threads}); items/s of each round, "
          "ratio of the best median to the other's median")
    print("| r | width | precision | other | " + " | ".join(heads) + " | ratio |")
    print("|---|---|---|---|" + "---|" * len(heads) + "---|")
    for r, w, prec in configs:
        base = got[(r, w, prec, "other")]
        mine = [got[(r, w, prec, p)] for p in args.procs]
        best = max(statistics.median(m) for m in mine)
        cells = [", ".join(f"{x:.2f}" for x in m) for m in mine]
        print(f"| {r} | {w} | {prec} | {', '.join(f'{x:.2f}' for x in base)} | "
              + " | ".join(cells) + f" | {best / statistics.median(base):.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

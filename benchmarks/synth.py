"""Synthetic corpus benchmark: build speed, YAML/STEP sharp agreement, curve-type mix vs ABC.

1. Times ``nerve-cad synth -n T --workers W`` (default 50 parts, 2 workers) into a fresh folder
   and extrapolates to 1000 parts.
2. Builds (or reuses) a corpus of N parts (default 300) and checks every part with
   :func:`converters.abc.write.check_sharp_agreement` (YAML sharp flags vs the edges of the
   written STEP, matched by geometry).
3. Prints the sharp-curve type histogram of the corpus and of the shared ABC samples (their
   features YAML via converters.abc.load), pooled and per-model averaged, and the corpus' parts by
   sharp-curve count.

Usage:
  python benchmarks/synth.py                      # 50-part timing + 300-part check
  python benchmarks/synth.py -n 100 --timing-n 20 --out /tmp/synth_bench
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

TYPES = ("Line", "Circle", "Ellipse", "BSpline", "Other")


def _shares(c: Counter) -> dict[str, float]:
    total = max(sum(c.values()), 1)
    return {t: round(100.0 * c.get(t, 0) / total, 1) for t in TYPES}


def _synth(n: int, out: Path, seed: int, workers: int) -> tuple[dict, float]:
    cmd = [
        sys.executable,
        "-m",
        "nerve_cad",
        "synth",
        "-n",
        str(n),
        "-o",
        str(out),
        "--seed",
        str(seed),
        "--workers",
        str(workers),
        "--json",
    ]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if r.returncode not in (0, 1):
        raise SystemExit(f"synth failed ({r.returncode}): {r.stderr}")
    return json.loads(r.stdout), dt


def abc_sharp_types(abc_dir: Path) -> tuple[Counter, dict[str, float], int, dict[str, int]]:
    """Pooled sharp-curve type counts, per-model mean shares (%), model count, count bins."""
    from converters.abc.load import find_abc_models, load_features
    from converters.synth_corpus import SHARP_COUNT_BINS, bin_label, bin_of

    pooled: Counter = Counter()
    bins = {bin_label(i): 0 for i in range(len(SHARP_COUNT_BINS))}
    per_model = []
    for m in find_abc_models(abc_dir):
        f = m.files.get("features")
        if f is None:
            continue
        c = Counter(x.type for x in load_features(f).curves if x.sharp)
        pooled.update(c)
        bins[bin_of(sum(c.values()))] += 1
        if sum(c.values()):
            per_model.append(_shares(c))
    mean = {t: round(sum(s[t] for s in per_model) / max(len(per_model), 1), 1) for t in TYPES}
    return pooled, mean, len(per_model), bins


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=300, help="parts checked for sharp agreement")
    ap.add_argument("--timing-n", type=int, default=50, help="parts in the timing run (0: skip)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=None, help="corpus folder (default: temp)")
    ap.add_argument(
        "--abc",
        type=Path,
        default=Path(__file__).resolve().parents[2] / "shared" / "abc",
        help="shared ABC samples folder",
    )
    args = ap.parse_args(argv)

    from converters.abc.load import find_abc_models
    from converters.abc.write import check_sharp_agreement

    tmp = tempfile.TemporaryDirectory()
    if args.timing_n:
        s, dt = _synth(args.timing_n, Path(tmp.name) / "timing", args.seed + 1000, args.workers)
        print(
            f"timing: {s['written']} parts, {args.workers} workers: {dt:.1f} s "
            f"({dt / max(s['written'], 1):.2f} s/part) -> 1000 parts ~ "
            f"{1000 * dt / max(s['written'], 1) / 60:.1f} min; failed {len(s['failed'])}"
        )
    out = args.out or Path(tmp.name) / "corpus"
    s, dt = _synth(args.n, out, args.seed, args.workers)
    print(
        f"corpus: {out}: {s['written']} written, {s['skipped']} skipped, "
        f"{len(s['failed'])} failed in {dt:.1f} s"
    )
    t0 = time.perf_counter()
    totals = Counter()
    bad = []
    for m in find_abc_models(out):
        a = check_sharp_agreement(m.files)
        totals.update(
            curves=a.n_curves,
            sharp=a.n_sharp,
            unmatched=a.unmatched,
            disagree=a.disagree,
            count_mismatch=int(a.n_curves != a.n_step_edges),
            parts=1,
        )
        if not a.ok:
            bad.append((m.model_id, a))
    print(
        f"sharp agreement over {totals['parts']} parts ({time.perf_counter() - t0:.1f} s): "
        f"{totals['curves']} curves, {totals['sharp']} sharp, {totals['unmatched']} unmatched, "
        f"{totals['disagree']} sharp flags differing from the STEP, "
        f"{totals['count_mismatch']} parts with a curve-count mismatch"
    )
    for mid, a in bad[:10]:
        print(f"  {mid}: {a}")
    corpus = Counter(s["sharp_curve_types"])
    print(f"corpus sharp curves {sum(corpus.values())}: {dict(corpus)}")
    print(f"  shares %: {_shares(corpus)}")
    print(f"corpus parts by sharp-curve count: {s['sharp_count_bins']}")
    pooled, mean, n_models, abc_bins = abc_sharp_types(args.abc)
    print(
        f"ABC samples ({n_models} models with sharp curves) sharp curves "
        f"{sum(pooled.values())}: {dict(pooled)}"
    )
    print(f"  pooled shares %: {_shares(pooled)}")
    print(f"  per-model mean shares %: {mean}")
    print(f"ABC samples' features files by sharp-curve count: {abc_bins}")
    return 0 if not bad and not s["failed"] else 1


if __name__ == "__main__":
    sys.exit(main())

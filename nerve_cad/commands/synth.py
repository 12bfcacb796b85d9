"""Build a synthetic CAD corpus of random mechanical parts, laid out like the ABC dataset.

Part i (0 <= i < N) is drawn from the seed and i alone (nerve_cad.data.synth.make_part), so the
corpus is the same whatever --workers; it is written to DIR/{i:08d}/ as ABC writes a model:

  {i:08d}_{hash}_step_000.step       the B-rep part
  {i:08d}_{hash}_features_000.yml    curves (with sharp flags) and surfaces, ABC's schema
  {i:08d}_{hash}_trimesh_000.obj     the triangle mesh the YAML's vertex indices point into

{hash} is 24 hex digits from the seed and i. A part whose three files exist is skipped, so
an interrupted run can be resumed with the same command. Each try of a part runs in a worker
process; a try that fails, crashes or runs past --part-timeout seconds (an OpenCascade boolean
or fillet that never returns: the worker is killed) is redrawn from the next attempt, which
is still deterministic since the attempt is part of the draw's seed. A part with no success
after 24 tries (or 3 timeouts) is reported and left out (exit 1). DIR/synth_manifest.jsonl
lists every part's recipe, mix, curve counts, tries and timed-out attempts: a line is appended
as each part finishes (a killed run keeps its record; the last line of an index counts), and the
finished run rewrites it sorted, one line per part.

--mix picks the draw table: "default" (the historic corpus, byte for byte) or "real-misses"
(adds flanges with bolt circles, bent sheets and covers with hole rows, grooved shafts, hole
patterns, slot arrays, hexagonal recesses and grooves: what the model misses on real parts).
A folder holds one mix: resuming it with another is refused.

At the end it prints a histogram of the sharp curves' types and of the parts by their number
of sharp curves; --json prints the same as one JSON object:
  {"out": DIR, "parts": N, "seed": S, "mix": M, "written": n, "skipped": n,
   "failed": [{"index", "error"}], "timed_out": [{"index", "attempt"}], "seconds": s,
   "curve_types": {TYPE: n}, "sharp_curve_types": {TYPE: n}, "sharp_count_bins": {"0-9": n, ...}}

Examples:
  nerve-cad synth -n 20 -o corpus_small --seed 1
  nerve-cad synth -n 1000 -o corpus --seed 1 --workers 2
  nerve-cad synth -n 1000 -o corpus --seed 1 --workers 2 --json > corpus_stats.json
  nerve-cad synth -n 1200 -o corpus --seed 1 --workers 2 --part-timeout 60
  nerve-cad synth -n 400 -o corpus_miss --seed 7 --mix real-misses --workers 2
"""

from __future__ import annotations

import json
import sys
import time
from collections import Counter
from pathlib import Path

from converters.synth_corpus import (
    PART_TIMEOUT_S,
    SHARP_COUNT_BINS,
    bin_label,
    bin_of,
    build_corpus,
)
from nerve_cad.data.synth import MIXES
from nerve_cad.errors import NerveInputError

HELP = "build a synthetic ABC-layout corpus of random mechanical parts (STEP, YAML, OBJ)"

__all__ = ["HELP", "add_arguments", "run"]

def add_arguments(parser) -> None:
    parser.add_argument("-n", type=int, required=True, metavar="N", help="number of parts")
    parser.add_argument("-o", "--out", required=True, metavar="DIR", help="corpus folder")
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="corpus seed (0)")
    parser.add_argument("--workers", type=int, default=1, metavar="W", help="worker processes (1)")
    parser.add_argument(
        "--part-timeout",
        type=float,
        default=PART_TIMEOUT_S,
        metavar="S",
        help=f"seconds one try of a part may take before its worker is killed and the part "
        f"redrawn from the next attempt; 0: no limit ({PART_TIMEOUT_S:g})",
    )
    parser.add_argument(
        "--mix",
        choices=MIXES,
        default="default",
        help="draw table: default (the historic corpus) or real-misses (adds the part families "
        "the model misses on real parts; see above) (default)",
    )
    parser.add_argument(
        "--json", action="store_true", help="print one JSON object (see above) instead of text"
    )


def _histogram_lines(title: str, counts: dict[str, int]) -> list[str]:
    total = max(sum(counts.values()), 1)
    lines = [title]
    for k, v in counts.items():
        bar = "#" * round(40 * v / total)
        lines.append(f"  {k:>8} {v:7d} {100 * v / total:5.1f}% {bar}")
    return lines


def run(args) -> int:
    from tqdm import tqdm

    from nerve_cad.evaluation.roundtrip import ordered_counts
    from nerve_cad.io import check_output_folder

    out = Path(args.out)
    if args.n < 1:
        raise NerveInputError(out, f"-n must be at least 1, got {args.n}")
    if args.workers < 1:
        raise NerveInputError(out, f"--workers must be at least 1, got {args.workers}")
    if not args.part_timeout >= 0:
        raise NerveInputError(out, f"--part-timeout must be >= 0 s, got {args.part_timeout}")
    check_output_folder(out)
    t0 = time.perf_counter()
    bar = tqdm(
        total=args.n, desc="synth", unit="part", file=sys.stderr, disable=not sys.stderr.isatty()
    )
    records = build_corpus(
        args.seed,
        args.n,
        out,
        workers=args.workers,
        part_timeout=args.part_timeout,
        on_record=lambda _rec: bar.update(1),
        mix=args.mix,
    )
    bar.close()
    curve_types: Counter = Counter()
    sharp_types: Counter = Counter()
    bins = Counter({bin_label(i): 0 for i in range(len(SHARP_COUNT_BINS))})
    for r in records:
        if r["status"] == "failed":
            continue
        curve_types.update(r["curve_types"])
        sharp_types.update(r["sharp_types"])
        bins[bin_of(sum(r["sharp_types"].values()))] += 1
    failed = [
        {"index": r["index"], "error": r["error"]} for r in records if r["status"] == "failed"
    ]
    summary = {
        "out": str(out),
        "parts": args.n,
        "seed": args.seed,
        "mix": args.mix,
        "written": sum(r["status"] == "written" for r in records),
        "skipped": sum(r["status"] == "skipped" for r in records),
        "failed": failed,
        "timed_out": [{"index": r["index"], "attempt": a} for r in records for a in r["timed_out"]],
        "seconds": round(time.perf_counter() - t0, 3),
        "curve_types": ordered_counts(curve_types),
        "sharp_curve_types": ordered_counts(sharp_types),
        "sharp_count_bins": {
            bin_label(i): bins[bin_label(i)] for i in range(len(SHARP_COUNT_BINS))
        },
    }
    for t in summary["timed_out"]:
        print(
            f"nerve-cad synth: part {t['index']}: attempt {t['attempt']} timed out after "
            f"{args.part_timeout:g} s (its worker was killed)",
            file=sys.stderr,
        )
    for f in failed:
        print(f"nerve-cad synth: part {f['index']}: {f['error']}", file=sys.stderr)
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"{out}: {summary['written']} written, {summary['skipped']} skipped, "
            f"{len(failed)} failed of {args.n} parts in {summary['seconds']:.1f} s"
        )
        for line in _histogram_lines("sharp curves by type:", summary["sharp_curve_types"]):
            print(line)
        for line in _histogram_lines("parts by sharp-curve count:", summary["sharp_count_bins"]):
            print(line)
    return 1 if failed else 0

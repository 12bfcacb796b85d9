"""Build a synthetic CAD corpus of random mechanical parts, laid out like the ABC dataset.

Part i (0 <= i < N) is drawn from the seed and i alone (nerve_cad.synth.make_part), so the
corpus is the same whatever --workers; it is written to DIR/{i:08d}/ as ABC writes a model:

  {i:08d}_{hash}_step_000.step       the B-rep part
  {i:08d}_{hash}_features_000.yml    curves (with sharp flags) and surfaces, ABC's schema
  {i:08d}_{hash}_trimesh_000.obj     the triangle mesh the YAML's vertex indices point into

{hash} is 24 hex digits from the seed and i. A part whose three files exist is skipped, so
an interrupted run can be resumed with the same command. A part that fails is redrawn
(deterministically) and, failing again, reported and left out (exit 1). DIR/synth_manifest.jsonl
lists every part's recipe and curve counts.

At the end it prints a histogram of the sharp curves' types and of the parts by their number
of sharp curves; --json prints the same as one JSON object:
  {"out": DIR, "parts": N, "seed": S, "written": n, "skipped": n, "failed": [{"index", "error"}],
   "seconds": s, "curve_types": {TYPE: n}, "sharp_curve_types": {TYPE: n},
   "sharp_count_bins": {"0-9": n, ...}}

Examples:
  nerve-cad synth -n 20 -o corpus_small --seed 1
  nerve-cad synth -n 1000 -o corpus --seed 1 --workers 2
  nerve-cad synth -n 1000 -o corpus --seed 1 --workers 2 --json > corpus_stats.json
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections import Counter
from pathlib import Path

HELP = "build a synthetic ABC-layout corpus of random mechanical parts (STEP, YAML, OBJ)"

__all__ = ["HELP", "add_arguments", "run", "build_one", "SHARP_COUNT_BINS"]

TYPE_ORDER = ("Line", "Circle", "Ellipse", "BSpline", "Other")
#: Lower edges of the bins of parts by sharp-curve count (last bin open).
SHARP_COUNT_BINS = (0, 10, 25, 50, 100, 200)
_WRITE_RETRIES = 3


def add_arguments(parser) -> None:
    parser.add_argument("-n", type=int, required=True, metavar="N", help="number of parts")
    parser.add_argument("-o", "--out", required=True, metavar="DIR", help="corpus folder")
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="corpus seed (0)")
    parser.add_argument("--workers", type=int, default=1, metavar="W", help="worker processes (1)")
    parser.add_argument(
        "--json", action="store_true", help="print one JSON object (see above) instead of text"
    )


def _counts(d) -> dict[str, int]:
    d = {str(k): int(v) for k, v in dict(d).items()}
    keys = [k for k in TYPE_ORDER if k in d] + sorted(k for k in d if k not in TYPE_ORDER)
    return {k: d[k] for k in keys}


def _bin_label(i: int) -> str:
    lo = SHARP_COUNT_BINS[i]
    if i + 1 < len(SHARP_COUNT_BINS):
        return f"{lo}-{SHARP_COUNT_BINS[i + 1] - 1}"
    return f"{lo}+"


def _bin_of(n: int) -> str:
    i = max(k for k, lo in enumerate(SHARP_COUNT_BINS) if n >= lo)
    return _bin_label(i)


def _counts_from_yaml(path: Path) -> tuple[Counter, Counter]:
    import yaml

    with open(path, encoding="utf-8") as fh:
        doc = yaml.load(fh, Loader=yaml.CSafeLoader)
    curves = doc.get("curves") or []
    return (
        Counter(c["type"] for c in curves),
        Counter(c["type"] for c in curves if c.get("sharp")),
    )


def build_one(seed: int, index: int, out: str) -> dict:
    """Build and write part ``index`` (skipped when complete); a plain dict for the pool.

    Returns {"index", "status": "written"|"skipped"|"failed", "name", "curve_types",
    "sharp_types", "seconds", "error"}.
    """
    from converters.abc_write import is_complete, model_hash, model_paths, write_abc_model
    from converters.occ import quiet
    from nerve_cad.synth import MAX_ATTEMPTS, make_part

    t0 = time.perf_counter()
    h = model_hash(seed, index)
    rec = {
        "index": index,
        "id": f"{index:08d}",
        "hash": h,
        "name": None,
        "seconds": 0.0,
        "error": None,
    }
    if is_complete(out, index, h):
        try:
            types, sharp = _counts_from_yaml(model_paths(out, index, h)["features"])
            rec.update(status="skipped", curve_types=dict(types), sharp_types=dict(sharp))
            return rec
        except Exception:  # unreadable leftover: rebuild it
            pass
    attempt, err = 0, None
    for _ in range(_WRITE_RETRIES):
        spec = None
        try:
            with quiet():
                solid, spec = make_part(seed, index, first_attempt=attempt)
                model = write_abc_model(solid.wrapped, out, index, h)
            rec.update(
                status="written",
                name=spec.name,
                attempt=spec.attempt,
                curve_types=dict(model.curve_types),
                sharp_types=dict(model.sharp_types),
                seconds=time.perf_counter() - t0,
            )
            return rec
        except Exception as e:  # redraw from the next attempt
            err = f"{type(e).__name__}: {e}"
            attempt = spec.attempt + 1 if spec is not None else attempt + MAX_ATTEMPTS
    rec.update(
        status="failed", error=err, curve_types={}, sharp_types={}, seconds=time.perf_counter() - t0
    )
    return rec


def _write_manifest(out: Path, records: list[dict]) -> None:
    path = out / "synth_manifest.jsonl"
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        for r in sorted(records, key=lambda r: r["index"]):
            fh.write(json.dumps(r, sort_keys=True) + "\n")
    os.replace(tmp, path)


def _histogram_lines(title: str, counts: dict[str, int]) -> list[str]:
    total = max(sum(counts.values()), 1)
    lines = [title]
    for k, v in counts.items():
        bar = "#" * round(40 * v / total)
        lines.append(f"  {k:>8} {v:7d} {100 * v / total:5.1f}% {bar}")
    return lines


def run(args) -> int:
    from tqdm import tqdm

    from nerve_cad.errors import NerveInputError

    out = Path(args.out)
    if args.n < 1:
        raise NerveInputError(out, f"-n must be at least 1, got {args.n}")
    if args.workers < 1:
        raise NerveInputError(out, f"--workers must be at least 1, got {args.workers}")
    if out.exists() and not out.is_dir():
        raise NerveInputError(out, "exists and is not a folder; give a corpus folder")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    records: list[dict] = []
    bar = tqdm(
        total=args.n, desc="synth", unit="part", file=sys.stderr, disable=not sys.stderr.isatty()
    )
    if args.workers == 1:
        for i in range(args.n):
            records.append(build_one(args.seed, i, str(out)))
            bar.update(1)
    else:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            futures = [pool.submit(build_one, args.seed, i, str(out)) for i in range(args.n)]
            for fut in as_completed(futures):
                records.append(fut.result())
                bar.update(1)
    bar.close()
    records.sort(key=lambda r: r["index"])
    _write_manifest(out, records)
    curve_types: Counter = Counter()
    sharp_types: Counter = Counter()
    bins = Counter({_bin_label(i): 0 for i in range(len(SHARP_COUNT_BINS))})
    for r in records:
        if r["status"] == "failed":
            continue
        curve_types.update(r["curve_types"])
        sharp_types.update(r["sharp_types"])
        bins[_bin_of(sum(r["sharp_types"].values()))] += 1
    failed = [
        {"index": r["index"], "error": r["error"]} for r in records if r["status"] == "failed"
    ]
    summary = {
        "out": str(out),
        "parts": args.n,
        "seed": args.seed,
        "written": sum(r["status"] == "written" for r in records),
        "skipped": sum(r["status"] == "skipped" for r in records),
        "failed": failed,
        "seconds": round(time.perf_counter() - t0, 3),
        "curve_types": _counts(curve_types),
        "sharp_curve_types": _counts(sharp_types),
        "sharp_count_bins": {
            _bin_label(i): bins[_bin_label(i)] for i in range(len(SHARP_COUNT_BINS))
        },
    }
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

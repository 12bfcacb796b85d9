"""Stress tests of seed 000's Table 2: HD of fitted curves on noisy, resampled, scanned clouds.

Rebuilds the table from a fresh checkout in one command. The models: ``make_part(--seed, i)``
for i < --parts (a seed outside the training corpus's, written as STEP), or with
--from-dataset the sources of one split of a dataset built earlier (e.g. the real ABC val
split: ``--from-dataset data/real --split val``). One dataset per condition is built with
the dataset code (``converters.cad_model.build_cad_dataset``, GT at r = 32 and 64, every
item in the ``test`` split; noise in cube edges of r = 32, so that both shipped models
meet the same clouds):

  clean          16384 points (the dataset default), no noise
  noise l/4      16384 points, Gaussian noise sigma = l/4 per axis (l = 2/32, frame units)
  noise l/2      16384 points, sigma = l/2
  16384 points   resampled (another sampling seed), no noise
  8192 points    no noise
  4096 points    no noise
  1 / 2 / 3 views  simulated scans (``build-dataset --scan-views N``: ray casting with
                 range- and angle-dependent depth noise, dropouts, outliers; at most 16384
                 points), scored against the GT the scan saw (``evaluate --full-gt`` off)

and, only when named in --conditions, clouds denser than the dataset default (what a
scanner gives): "32768 points", "49152 points", "65536 points", "noise l/4 at 32768
points", "3 views at 32768 points". With --points N each test-time
pass reads at most N points of a cloud, its own subsample where the cloud holds several (as
``extract`` reads a dense scan; ``evaluate --points``); by default every pass reads it all.

and evaluated with ``nerve_cad.evaluation.evaluate.evaluate_dataset`` and the shipped model (or
--model). Printed per condition: the paper's "Ours" HD, our HD (NerVE's form: mean of the
two directed maxima, fitted curves vs the GT curves, in the frame where the part's box spans
[-0.9, 0.9]; mean and median over the items with curves), the true HD, NerVE's CD, curve
recall / precision at l/2, R_o / P_o, the oracle's HD on the same items, and how many items
had no curves (partial) or failed. --work keeps the condition datasets, so that a second
model is evaluated on the same clouds.

Without shipped weights (nerve_cad/model/weights/nerve32.pt) and no --model it stops with
exit status 2 and says so.

Usage:
    python benchmarks/stress.py [--model M | --resolution 64] [--parts 40] [--seed 999999]
        [--work DIR]
        [--from-dataset DATASET --split val] [--workers 2] [--limit N] [--json OUT.json]
        [--conditions clean "noise l/4" "3 views"]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nerve_cad.commands import resolution_arg  # noqa: E402
from nerve_cad.errors import NerveInputError  # noqa: E402

#: (name, points, noise in cube edges, sampling seed, scan views, the paper's HD of "Ours").
CONDITIONS = (
    ("clean", 16384, 0.0, 0, 0, 0.071),
    ("noise l/4", 16384, 0.25, 0, 0, 0.097),
    ("noise l/2", 16384, 0.5, 0, 0, 0.110),
    ("16384 points", 16384, 0.0, 1, 0, 0.095),
    ("8192 points", 8192, 0.0, 1, 0, 0.112),
    ("4096 points", 4096, 0.0, 1, 0, 0.146),
    ("1 view", 16384, 0.0, 0, 1, None),
    ("2 views", 16384, 0.0, 0, 2, None),
    ("3 views", 16384, 0.0, 0, 3, None),
)
#: Clouds denser than the dataset default (what a scanner gives): run only when named.
DENSER = (
    ("32768 points", 32768, 0.0, 1, 0, None),
    ("49152 points", 49152, 0.0, 1, 0, None),
    ("65536 points", 65536, 0.0, 1, 0, None),
    ("noise l/4 at 32768 points", 32768, 0.25, 0, 0, None),
    ("3 views at 32768 points", 32768, 0.0, 0, 3, None),
)
#: Table 2's resolution: noise sigma is in its cube edges l = 2 / 32 whatever the model's.
RESOLUTION = 32
#: The GT grids every condition's items hold: both shipped models meet the same clouds.
RESOLUTIONS = (32, 64)


def build_parts(out: Path, seed: int, count: int) -> list[Path]:
    """STEP files of ``make_part(seed, i)``, i < count (existing files are kept)."""
    from nerve_cad.data.synth import make_part

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(count):
        p = out / f"s{seed}_{i:04d}.step"
        if not p.is_file():
            solid, _ = make_part(seed, i)
            tmp = p.with_name(f".{p.name}.tmp.step")
            solid.exportStep(str(tmp))
            tmp.replace(p)
        paths.append(p)
    return paths


def dataset_sources(dataset: Path, split: str) -> list[Path]:
    """The models of a dataset's split, as build-dataset was given them: a STEP file, or the
    folder of an ABC-layout model (a relative source is taken from the working directory,
    else from the folder above the dataset, where build-dataset ran). An item that a later
    build-dataset run skipped (already built from the same file) is one of them."""
    from nerve_cad.data.dataset import MANIFEST_NAME

    try:
        items = json.loads((dataset / MANIFEST_NAME).read_text())["items"]
    except (OSError, ValueError, KeyError) as err:
        raise NerveInputError(dataset, f"no readable {MANIFEST_NAME} ({err})") from None
    out = []
    for it in items:
        if it.get("status") not in ("ok", "skipped") or it.get("split") != split:
            continue
        p = Path(it["source"])
        if not p.is_absolute() and not p.exists():
            p = dataset.resolve().parent / p
        out.append(p if p.suffix.lower() in (".step", ".stp") else p.parent)
    if not out:
        raise NerveInputError(dataset, f"no built items in the {split!r} split")
    return out


def build_condition(sources: list[Path], out: Path, points: int, noise: float, seed: int,
                    views: int, workers: int):
    """One condition's dataset, GT at ``RESOLUTIONS`` (noise in cube edges of the first)."""
    from converters.cad_model import build_cad_dataset
    from nerve_cad.data.dataset import BuildOptions

    opts = BuildOptions(out_dir=str(out), resolutions=RESOLUTIONS, points=points,
                        noise=noise, seed=seed, split=(0.0, 0.0, 1.0), scan_views=views)
    return build_cad_dataset(sources, out, opts, workers=workers)


def _stat(summary, group, name, stat="mean"):
    return summary[stat].get(group, {}).get(name)


def _fmt(x, f):
    return "-" if x is None else format(x, f)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=None, help="checkpoint (default: the shipped model)")
    ap.add_argument("--resolution", type=resolution_arg, default=None,
                    help="the shipped model at this resolution, or auto: per cloud the one "
                    "extract's default picks (default: the 32^3 model)")
    ap.add_argument("--parts", type=int, default=40, help="test parts (default 40)")
    ap.add_argument("--seed", type=int, default=999999, help="make_part seed (999999)")
    ap.add_argument("--from-dataset", type=Path, default=None, metavar="DATASET",
                    help="the models of this dataset's --split instead of make_part parts")
    ap.add_argument("--split", default="val", help="with --from-dataset: the split (val)")
    ap.add_argument("--work", type=Path, default=None,
                    help="keep parts and datasets here (re-runs reuse them)")
    ap.add_argument("--workers", type=int, default=2, help="dataset build processes")
    ap.add_argument("--limit", type=int, default=None, help="evaluate at most N items each")
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    ap.add_argument("--points", type=int, default=None, metavar="N",
                    help="each pass reads at most N points, its own subsample where the "
                    "cloud holds several (default: the whole cloud every pass)")
    ap.add_argument("--conditions", nargs="+", default=None,
                    help="only these conditions (names as in the table, e.g. 'clean')")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args(argv)

    from nerve_cad.evaluation.evaluate import evaluate_dataset
    from nerve_cad.model import DEFAULT_WEIGHTS, load_model, shipped_weights

    try:
        if args.model is None and not DEFAULT_WEIGHTS.is_file():
            raise NerveInputError(DEFAULT_WEIGHTS, "no shipped model weights yet; train one "
                                  "and pass --model CKPT")
        if args.resolution == "auto":  # what extract's default does: per cloud, one model
            from nerve_cad.model import ModelChoice

            model = ModelChoice.shipped(load_model)
            r, model_name = None, "auto (" + " / ".join(p.name for p in model.paths) + ")"
        else:
            model = load_model(args.model, resolution=args.resolution)
            r = int(model.config.resolution)
            model_name = f"{args.model or shipped_weights(r)} (r = {r})"
    except NerveInputError as err:
        print(f"stress: {err}", file=sys.stderr)
        return 2
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    conditions = (list(CONDITIONS) if args.conditions is None else
                  [c for c in CONDITIONS + DENSER if c[0] in args.conditions])
    if not conditions:
        print(f"stress: no condition named {args.conditions}; names: "
              f"{[c[0] for c in CONDITIONS + DENSER]}", file=sys.stderr)
        return 2

    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        t0 = time.perf_counter()
        if args.from_dataset is not None:
            try:
                sources = dataset_sources(args.from_dataset, args.split)
            except NerveInputError as err:
                print(f"stress: {err}", file=sys.stderr)
                return 2
            what = f"{len(sources)} models of {args.from_dataset}'s {args.split} split"
        else:
            sources = build_parts(work / "parts", args.seed, args.parts)
            what = f"{len(sources)} parts of make_part seed {args.seed}"
        print(f"{what}, {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        rows = []
        for name, points, noise, seed, views, paper in conditions:
            slug = name.replace(" ", "_").replace("/", "")
            t = time.perf_counter()
            man = build_condition(sources, work / slug, points, noise, seed, views,
                                  args.workers)
            t_build = time.perf_counter() - t
            t = time.perf_counter()
            ev = evaluate_dataset(work / slug, resolution=r, model=model,
                                  split="test", limit=args.limit, pass_points=args.points)
            s = ev.summary
            rows.append({
                "condition": name, "points": points, "noise_cubes": noise,
                "views": views, "paper_hd": paper,
                "hd_nerve": _stat(s, "fitted", "hd_nerve"), "hd": _stat(s, "fitted", "hd"),
                "hd_nerve_median": _stat(s, "fitted", "hd_nerve", "median"),
                "cd_nerve": _stat(s, "fitted", "cd_nerve"),
                "curve_recall": _stat(s, "fitted", "recall"),
                "curve_precision": _stat(s, "fitted", "precision"),
                "recall": _stat(s, "grid", "recall"), "precision": _stat(s, "grid", "precision"),
                "oracle_hd_nerve": _stat(s, "oracle_fitted", "hd_nerve"),
                "items": s["items"], "partial": s["partial"], "failed": s["failed"],
                "build_failed": man.count("failed"),
                "build_s": t_build, "evaluate_s": time.perf_counter() - t,
                "summary": s, "per_item": [it.to_json() for it in ev.items],
            })
    print(f"Stress tests (seed 000 Table 2; noise in l = 2/{RESOLUTION}), model {model_name}, "
          f"{what}")
    print("| condition | paper HD (Ours) | HD (NerVE) | HD median | HD (true) | CD (NerVE) | "
          "curve recall | curve precision | R_o | P_o | oracle HD | items (partial, failed) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['condition']} | {_fmt(r['paper_hd'], '.3f')} | "
              f"{_fmt(r['hd_nerve'], '.3f')} | {_fmt(r['hd_nerve_median'], '.3f')} | "
              f"{_fmt(r['hd'], '.3f')} | {_fmt(r['cd_nerve'], '.2e')} | "
              f"{_fmt(r['curve_recall'], '.3f')} | {_fmt(r['curve_precision'], '.3f')} | "
              f"{_fmt(r['recall'], '.3f')} | {_fmt(r['precision'], '.3f')} | "
              f"{_fmt(r['oracle_hd_nerve'], '.3f')} | {r['items']} ({r['partial']}, "
              f"{r['failed'] + r['build_failed']}) |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

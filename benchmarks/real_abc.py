"""The real-ABC table of issue 11: the model and the oracle on the real val split.

Builds (or reuses: a re-run skips what is built) the dataset of ``../shared/abc_real`` with
the options the shipped models were trained with (r = 32 and 64, 16384 points, seed 1, split
0.8 / 0.2 / 0 by id hash), evaluates its ``val`` split with
``nerve_cad.evaluation.evaluate`` and prints

- the summary: R_o, P_o, C_e, D_p, fitted CD / HD in NerVE's forms and plain, mean and
  median over models, with the oracle (ground-truth grid) beside them;
- how many models were left with no curve at all ("partial");
- the five worst models by fitted HD (NerVE form; models with no curve first), with their
  PNG previews when ``--png-dir`` is given;
- with ``--per-model``, one row per model.

Usage:
    python benchmarks/real_abc.py --work /tmp/real | --dataset DIR [--model M] [--resolution 32]
        [--passes P] [--threshold T] [--low-threshold L] [--png-dir D] [--per-model]
        [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nerve_cad.errors import NerveInputError  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
#: The build that the shipped models' real training items come from (docs/training.md).
BUILD = {"resolutions": (32, 64), "points": 16384, "seed": 1, "split": (0.8, 0.2, 0.0)}
COLUMNS = (("grid", "recall", "R_o", ".3f"), ("grid", "precision", "P_o", ".3f"),
           ("grid", "face_accuracy", "C_e", ".3f"), ("grid", "point_distance", "D_p", ".4f"),
           ("fitted", "cd_nerve", "CD (NerVE)", ".4f"), ("fitted", "hd_nerve", "HD (NerVE)", ".3f"),
           ("fitted", "cd_mean", "CD (plain)", ".4f"), ("fitted", "hd", "HD (plain)", ".3f"),
           ("fitted", "recall", "curve R", ".3f"), ("fitted", "precision", "curve P", ".3f"))


def _get(d, group, name):
    v = (d or {}).get(group) or {}
    return v.get(name)


def _fmt(x, f):
    return "-" if x is None else format(x, f)


def build(work: Path, abc_real: Path, workers: int):
    from converters.cad_model import build_cad_dataset
    from nerve_cad.data.dataset import BuildOptions

    out = work / "real"
    opts = BuildOptions(out_dir=str(out), **BUILD)
    return out, build_cad_dataset([abc_real], out, opts, workers=workers)


def table(summary: dict) -> list[str]:
    head = "| | " + " | ".join(c[2] for c in COLUMNS) + " |"
    rows = [head, "|---" * (len(COLUMNS) + 1) + "|"]
    for stat in ("mean", "median"):
        rows.append(f"| model, {stat} | " + " | ".join(
            _fmt(_get(summary[stat], g, n), f) for g, n, _, f in COLUMNS) + " |")
    for stat in ("mean", "median"):
        cells = [_fmt(_get(summary[stat], "oracle_" + g, n), f) if g == "fitted" else ""
                 for g, n, _, f in COLUMNS]
        rows.append(f"| oracle, {stat} | " + " | ".join(cells) + " |")
    return rows


def worst(items: list[dict], count: int = 5) -> list[dict]:
    """The models with no curve, then the highest fitted HD (NerVE form)."""
    ev = [i for i in items if i["status"] in ("ok", "partial")]
    return sorted(ev, key=lambda i: (i["fitted"] is not None,
                                     -((i["fitted"] or {}).get("hd_nerve") or 0.0)))[:count]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=None, help="dataset folder home (reused)")
    ap.add_argument("--dataset", type=Path, default=None,
                    help="an existing build of abc_real with these options: skip the build")
    ap.add_argument("--abc-real", type=Path, default=REPO.parent / "shared" / "abc_real",
                    help="the real ABC models (default ../shared/abc_real)")
    ap.add_argument("--model", default=None, help="weights (default: the shipped model)")
    ap.add_argument("--resolution", type=int, default=None,
                    help="r: which shipped model, or the one --model has (default: the model's)")
    ap.add_argument("--passes", type=int, choices=(1, 2, 3, 4), default=None,
                    help="test-time passes (default: the model's)")
    ap.add_argument("--threshold", type=float, default=None, help="(default: the model's)")
    ap.add_argument("--low-threshold", type=float, default=None,
                    help="hysteresis (default: the model's; equal to --threshold: plain)")
    ap.add_argument("--workers", type=int, default=2, help="dataset build processes (2)")
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    ap.add_argument("--limit", type=int, default=None, help="evaluate at most N models")
    ap.add_argument("--png-dir", type=Path, default=None, help="previews of every model here")
    ap.add_argument("--per-model", action="store_true", help="print one row per model")
    ap.add_argument("--json", type=Path, default=None, help="write every figure here")
    args = ap.parse_args(argv)

    from nerve_cad.evaluation.evaluate import evaluate_dataset
    from nerve_cad.model import load_model
    from nerve_cad.model.predict import occupancy_thresholds

    try:
        model = load_model(args.model, resolution=args.resolution, device="cpu")
        if args.passes is not None:
            model.passes = args.passes
        thresholds = occupancy_thresholds(model, args.threshold, args.low_threshold)
        if not args.abc_real.is_dir():
            raise NerveInputError(args.abc_real, "not a folder; pass --abc-real")
    except (NerveInputError, ValueError) as err:
        print(f"real_abc: {err}", file=sys.stderr)
        return 2
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    r = args.resolution or int(model.config.resolution)
    t0 = time.perf_counter()
    if args.dataset is not None:
        root = args.dataset
    elif args.work is not None:
        root, manifest = build(args.work, args.abc_real, args.workers)
        print(f"dataset {root}: {manifest.count('ok') + manifest.count('skipped')} items, "
              f"{manifest.count('failed')} models failed ({time.perf_counter() - t0:.0f} s)",
              file=sys.stderr)
    else:
        print("real_abc: give --work (build there) or --dataset (an existing build)",
              file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    ev = evaluate_dataset(root, resolution=r, model=model, split="val", limit=args.limit,
                          threshold=args.threshold, low_threshold=args.low_threshold,
                          png_dir=args.png_dir)
    items = [i.to_json() for i in ev.items]
    s = ev.summary
    print(f"Real ABC val split ({s['items']} models, r = {r}, model {args.model or 'shipped'}, "
          f"{model.passes} passes, thresholds {thresholds[0]} / {thresholds[1]}; "
          f"{time.perf_counter() - t0:.0f} s)\n")
    print("\n".join(table(s)))
    print(f"\nmodels with no curve: {s['partial']}; failed: {s['failed']}\n")
    print("five worst (no curve first, then fitted HD, NerVE form):")
    for i in worst(items):
        g = i["grid"] or {}
        print(f"- {i['id']}: HD {_fmt(_get(i, 'fitted', 'hd_nerve'), '.3f')}, R_o "
              f"{_fmt(g.get('recall'), '.3f')}, P_o {_fmt(g.get('precision'), '.3f')}, "
              f"GT cubes {i['counts'].get('gt_cubes', '-')}"
              + (f", {i['reason']}" if i["reason"] else "") + (f", {i['png']}" if i["png"] else ""))
    if args.per_model:
        print("\n| model | " + " | ".join(c[2] for c in COLUMNS) + " | oracle HD |")
        print("|---" * (len(COLUMNS) + 2) + "|")
        for i in items:
            print(f"| {i['id']} | " + " | ".join(_fmt(_get(i, g, n), f) for g, n, _, f in COLUMNS)
                  + f" | {_fmt(_get(i, 'oracle_fitted', 'hd_nerve'), '.3f')} |")
    if args.json:
        args.json.write_text(json.dumps({"resolution": r, "model": args.model,
                                         "passes": model.passes, "summary": s,
                                         "items": items}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Test-time passes beyond the shipped four: a split evaluated with up to 8 grid symmetries.

The shipped models average their output over the 4 exact grid symmetries of
``TTA_TRANSFORMS`` (``predict.averaged_occupancy``). This script adds 4 more (two cyclic
axis permutations and two swaps, with sign flips) for its own run only, evaluates one split
with the shipped model of --resolution (the numpy network, the model's thresholds, no
oracle) at --passes, and writes the ``nerve-cad evaluate --json`` layout, so that two runs
compare item by item with ``benchmarks/paired.py``.

Usage:
    python benchmarks/more_passes.py data/real --split val --resolution 32 --passes 4 -o p4.json
    python benchmarks/more_passes.py data/real --split val --resolution 32 --passes 8 -o p8.json
    python benchmarks/paired.py p4.json p8.json --groups fitted
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

#: The 4 symmetries after the shipped ones, as (perm, signs) (``config.TTA_TRANSFORMS``).
EXTRA_TRANSFORMS = (
    ((1, 2, 0), (1, 1, 1)),
    ((2, 0, 1), (1, -1, 1)),
    ((0, 2, 1), (-1, 1, -1)),
    ((1, 0, 2), (-1, -1, 1)),
)


def main(argv=None) -> int:
    import nerve_cad.model.predict as predict
    from nerve_cad.errors import NerveInputError
    from nerve_cad.evaluation.evaluate import evaluate_dataset
    from nerve_cad.model.infer import load_inference_model

    predict.TTA_TRANSFORMS = predict.TTA_TRANSFORMS + EXTRA_TRANSFORMS
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("dataset", help="dataset folder (build-dataset)")
    ap.add_argument("--split", default="val", help="train, val or test (default val)")
    ap.add_argument("--resolution", type=int, default=32, help="shipped model (32 or 64)")
    ap.add_argument("--passes", type=int, default=8,
                    choices=range(1, len(predict.TTA_TRANSFORMS) + 1),
                    help="test-time passes (default 8)")
    ap.add_argument("-o", "--output", required=True, help="JSON file to write")
    args = ap.parse_args(argv)

    try:
        model = load_inference_model(resolution=args.resolution)
        model.passes = args.passes
        ev = evaluate_dataset(args.dataset, resolution=args.resolution, model=model,
                              split=args.split, oracle=False)
    except NerveInputError as err:
        print(f"more_passes: {err}", file=sys.stderr)
        return 2
    fitted = ev.summary["mean"]["fitted"]
    print(f"{args.passes} passes, {args.resolution}^3, {ev.summary['items']} items: fitted HD "
          f"{fitted['hd_nerve']:.4f}, CD {fitted['cd_nerve']:.4f}, recall "
          f"{fitted['recall']:.3f}, precision {fitted['precision']:.3f}")
    Path(args.output).write_text(json.dumps({"items": [i.to_json() for i in ev.items]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Compare two `nerve-cad evaluate --json` outputs of the same items, item by item.

Prints, per figure, the two means, the mean of B - A with its bootstrap 95% interval, and
how many items B made better / worse / left the same (``nerve_cad.evaluation.paired``). A
change whose interval holds 0 is within the spread that any small change of the output
gives.

Usage:
    nerve-cad evaluate real --split val --resolution 64 --no-oracle --json > a.json
    nerve-cad evaluate real --split val --resolution 64 --no-oracle --passes 3 --json > b.json
    python benchmarks/paired.py a.json b.json [--groups grid fitted] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _items(path: str) -> list[dict]:
    try:
        data = json.loads(Path(path).read_text())
        return list(data["items"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path}: not an `evaluate --json` output ({err}); give the files "
                         "that `nerve-cad evaluate ... --json` printed") from None


def main(argv=None) -> int:
    from nerve_cad.evaluation.evaluate import FIGURES
    from nerve_cad.evaluation.paired import paired_figures

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("a", help="evaluate --json output of the baseline")
    ap.add_argument("b", help="evaluate --json output of the change")
    ap.add_argument("--groups", nargs="+", default=["grid", "fitted"],
                    help="figure groups to compare (default: grid fitted)")
    ap.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
    ap.add_argument("--json", default=None, help="also write the rows to this JSON file")
    args = ap.parse_args(argv)
    figures = [f for f in FIGURES if f[0] in args.groups]
    try:
        rows = paired_figures(_items(args.a), _items(args.b), figures, seed=args.seed)
    except ValueError as err:
        print(f"paired.py: {err}", file=sys.stderr)
        return 2
    print("| figure | items | A | B | B - A (95% interval) | better / worse / same |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r.group} {r.name} | {r.n} | {r.mean_a:.4f} | {r.mean_b:.4f} | "
              f"{r.diff:+.4f} ({r.low:+.4f}, {r.high:+.4f}) | {r.better} / {r.worse} / "
              f"{r.same} |")
    if args.json:
        Path(args.json).write_text(json.dumps([r._asdict() for r in rows], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Load time of every shared ABC features YAML (and its OBJ), as a markdown table.

For each features file: size, the C loader's parse time alone (``yaml.CSafeLoader``),
``converters.abc.load.load_features`` (parse + typed records), and ``load_obj`` of the model's
trimesh OBJ where one is present; the smallest CPU time (``time.process_time``) of
``--repeat`` runs. ``--pure MODEL`` also times
PyYAML's pure-Python ``SafeLoader`` once on that model's features file.

Usage:
    python benchmarks/abc_load.py [--abc-dir ../shared/abc] [--repeat 3] [--pure 00000026]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from converters.abc import load as abc  # noqa: E402


def best(fn, repeat: int) -> float:
    """Smallest CPU time (process_time, s) of ``repeat`` calls: less sensitive than wall
    time to the other processes sharing the machine's cores."""
    times = []
    for _ in range(max(repeat, 1)):
        t = time.process_time()
        fn()
        times.append(time.process_time() - t)
    return min(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    here = Path(__file__).resolve().parents[1]
    ap.add_argument("--abc-dir", type=Path, default=here.parent / "shared" / "abc")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--pure", default="00000026", help="model id of the pure-Python run, '' skips")
    args = ap.parse_args(argv)

    files = sorted(args.abc_dir.glob("*/*_features_*.yml")) + sorted(
        args.abc_dir.glob("_variants/*/*_features_*.yml")
    )
    print(
        "| file | MB | curves | surfaces | C parse (s) | load_features (s) | OBJ verts "
        "| load_obj (s) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    total = 0.0
    for p in files:
        data = p.read_bytes()
        t_parse = best(lambda d=data: yaml.load(d, Loader=yaml.CSafeLoader), args.repeat)
        t_load = best(lambda q=p: abc.load_features(q), args.repeat)
        total += t_load
        f = abc.load_features(p)
        objs = sorted(p.parent.glob("*_trimesh_*.obj")) if "_variants" not in p.parts else []
        if objs:
            t_obj = best(lambda o=objs[0]: abc.load_obj(o), args.repeat)
            n_v = len(abc.load_obj(objs[0])[0])
            obj_cols = f"{n_v} | {t_obj:.3f}"
        else:
            obj_cols = "- | -"
        name = ("_variants/" if "_variants" in p.parts else "") + p.name[:8]
        print(
            f"| {name} | {len(data) / 1e6:.2f} | {len(f.curves)} | {len(f.surfaces)} | "
            f"{t_parse:.3f} | {t_load:.3f} | {obj_cols} |"
        )
    print(f"\nall {len(files)} features files: {total:.2f} s with load_features")
    if args.pure:
        p = next(args.abc_dir.glob(f"{args.pure}/*_features_*.yml"))
        data = p.read_bytes()
        t_c = best(lambda: yaml.load(data, Loader=yaml.CSafeLoader), args.repeat)
        t = time.process_time()
        yaml.load(data, Loader=yaml.SafeLoader)
        t_py = time.process_time() - t
        print(
            f"{p.name[:8]} ({len(data) / 1e6:.1f} MB): pure-Python SafeLoader {t_py:.1f} s vs "
            f"CSafeLoader {t_c:.2f} s ({t_py / t_c:.0f}x)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

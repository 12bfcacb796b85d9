"""Oracle STEP round trip on the shared ABC STEP files, as a markdown table.

For each ABC model with a STEP file: its sharp curves (``converters.step.read.step_edges``) are
written with ``converters.step.write.write_step``, then compared with the source by
``nerve-cad roundtrip`` (``converters.step.roundtrip.step_roundtrip``, defaults r = 32) and,
where ``freecadcmd`` is installed, imported with FreeCAD's ``Import.insert``. Prints sharp
curve counts by type, recall, precision, the true HD (frame units), whether FreeCAD
imported every edge with its type, and the write and roundtrip times (wall, s).

Usage:
    python benchmarks/step_export_roundtrip.py [--abc-dir ../shared/abc] [--no-freecad]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from converters.step.read import step_edges  # noqa: E402
from converters.step.roundtrip import step_roundtrip  # noqa: E402
from converters.step.write import write_step  # noqa: E402
from nerve_cad.values.grid import CurveSet  # noqa: E402

FC_NAME = {"Line": "Line", "Circle": "Circle", "Ellipse": "Ellipse", "BSpline": "BSplineCurve"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    here = Path(__file__).resolve().parents[1]
    ap.add_argument("--abc-dir", type=Path, default=here.parent / "shared" / "abc")
    ap.add_argument("--no-freecad", action="store_true")
    args = ap.parse_args(argv)
    use_fc = not args.no_freecad and shutil.which("freecadcmd") is not None
    if use_fc:
        from converters.freecad import freecad_import
    print(
        "| model | sharp curves | recall | precision | HD | FreeCAD insert | write s | "
        "roundtrip s |"
    )
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for d in sorted(p for p in args.abc_dir.iterdir() if p.is_dir()):
            hits = sorted(d.glob(f"{d.name}_*_step_*"))
            if not hits:
                continue
            step = hits[0]
            sharp = [e for e in step_edges(step) if e.sharp]
            t = time.perf_counter()
            out = write_step(CurveSet(tuple(e.curve for e in sharp)), Path(tmp) / f"{d.name}.step")
            t_write = time.perf_counter() - t
            t = time.perf_counter()
            r = step_roundtrip(step, out)
            t_rt = time.perf_counter() - t
            fc = "not run"
            if use_fc:
                f = freecad_import(out)
                want = {}
                for e in sharp:
                    want[FC_NAME.get(e.kind, "BSplineCurve")] = (
                        want.get(FC_NAME.get(e.kind, "BSplineCurve"), 0) + 1
                    )
                fc = "all edges, types kept" if f["ok"] and f["types"] == want else f"FAILED {f}"
            kinds = ", ".join(f"{k} {v}" for k, v in r["source_sharp"].items())
            print(
                f"| {d.name} | {len(sharp)} ({kinds}) | {r['recall']:.4f} | "
                f"{r['precision']:.4f} | {r['hd']:.2g} | {fc} | {t_write:.2f} | {t_rt:.2f} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())

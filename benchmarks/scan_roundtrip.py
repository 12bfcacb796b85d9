"""Learned extraction vs the oracle (issue 5): scan -> extract -> STEP -> roundtrip vs the source.

For each model (the shared ABC STEP files, hand-built cadquery parts and
``make_part(999999, i)``, none in the training corpus): the source STEP is meshed
(``converters.step.mesh.mesh_shape``) and 16384 points are sampled on its surface
(area-uniform, seeded) -- the "scan"; ``nerve_cad.pipeline.extract.extract_curves`` with the shipped
model (or --model) gives curves in the part's own coordinates; they are written with
``write_step``, read back, and compared with the source's sharp curves by
``nerve_cad.evaluation.roundtrip.compare_curves`` (the ``nerve-cad roundtrip`` figures: source box
centred, largest side spanning [-1, 1]; CD = NerVE's sum of mean squared distances; HD =
true Hausdorff; recall/precision at l/2, l = 2/32 whatever the model's resolution, so that
the rows of the 32^3 and 64^3 models compare; types: the share of the covered source length
that came back as its own curve type, ``types.agreement``; pieces: output curves per source
curve that came back, ``pieces.mean``). Beside each row: the oracle figures (the
ground-truth grid at the model's resolution through the same back end, ``oracle_roundtrip``).

    python benchmarks/scan_roundtrip.py [--model M | --resolution 64 | --resolution auto]
        [--synth-count 8]
        [--points 16384]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from oracle_roundtrip import hand_parts, synth_parts  # noqa: E402

from nerve_cad.commands import resolution_arg  # noqa: E402


def _models(synth_count: int, abc: Path, tmp: Path):
    from converters.abc.write import write_step_file

    out = [(p.name[:8], p) for p in sorted(abc.glob("*/*.step"))]
    for name, shape in hand_parts():
        out.append((name, write_step_file(getattr(shape, "wrapped", shape), tmp / f"{name}.step")))
    for name, solid, _ in synth_parts(999999, synth_count):
        out.append((name, write_step_file(getattr(solid, "wrapped", solid), tmp / f"{name}.step")))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=None, help="model file (default: the shipped model)")
    ap.add_argument("--resolution", type=resolution_arg, default=None,
                    help="which shipped model (default: the default one); auto: extract's "
                    "default choice per cloud (the oracle at the picked model's resolution)")
    ap.add_argument("--synth-count", type=int, default=8)
    ap.add_argument("--points", type=int, default=16384)
    ap.add_argument("--abc", type=Path,
                    default=Path(__file__).resolve().parents[2] / "shared" / "abc")
    args = ap.parse_args(argv)

    import numpy as np

    from converters.part_mesh import step_surface_mesh
    from converters.step.read import step_edges
    from converters.step.roundtrip import oracle_roundtrip, read_sharp
    from converters.step.write import write_step
    from nerve_cad import constants
    from nerve_cad.data.sampling import sample_surface
    from nerve_cad.evaluation.roundtrip import compare_curves
    from nerve_cad.model import load_model
    from nerve_cad.pipeline.extract import extract_curves
    from nerve_cad.values.frame import Frame

    if args.resolution == "auto":
        from nerve_cad.model import ModelChoice

        model = ModelChoice.shipped(lambda path: load_model(path, device="cpu"))
        said = "shipped (auto: 32^3 or 64^3 per cloud, as extract picks)"
    else:
        model = load_model(args.model, resolution=args.resolution, device="cpu")
        said = (f"{args.model or 'shipped'} (r = {model.config.resolution}, threshold "
                f"{model.threshold})")
    print(f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; model {said}; "
          f"{args.points} points\n")
    print("| model | sharp | out | CD | HD (l) | recall | precision | types | pieces "
          "| oracle HD (l) | oracle recall | oracle precision | oracle types | oracle pieces |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    rows, failed = [], []
    l = 2.0 / 32
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        (tmp / "oracle").mkdir()
        for name, step in _models(args.synth_count, args.abc, tmp):
            try:
                src = read_sharp(step)
                lo, hi = src.lo, src.hi
                vertices, faces = step_surface_mesh(src.shape, step, float(np.linalg.norm(hi - lo)))
                pts = sample_surface(vertices, faces, args.points, seed=0)
                source = [e.curve for e in src.sharp]
                res = extract_curves(pts, model, max_points=args.points)
                out = tmp / f"{name}_edges.step"
                write_step(res.curves, out)
                back_edges = step_edges(out)
                back = [e.curve for e in back_edges]
                frame = Frame.from_bounds(lo, hi, half_extent=constants.ROUNDTRIP_HALF_EXTENT)
                rep = compare_curves(source, back, frame, resolution=32,
                                     source_types=[e.kind for e in src.sharp],
                                     output_types=[e.kind for e in back_edges])
                r = res.model.config.resolution
                orc = oracle_roundtrip(step, tmp / "oracle", resolutions=(r,))[0].report
            except Exception as err:  # a benchmark lists failures, it does not stop
                failed.append((name, f"{type(err).__name__}: {err}"))
                print(f"| {name} | failed: {type(err).__name__}: {str(err)[:80]} |")
                continue
            row = (rep["cd_nerve"], rep["hd"], rep["recall"], rep["precision"],
                   orc["hd"], orc["recall"], orc["precision"],
                   rep["types"]["agreement"] or 0.0, orc["types"]["agreement"] or 0.0,
                   rep["pieces"]["mean"] or 0.0, orc["pieces"]["mean"] or 0.0)
            rows.append(row)
            print(f"| {name} | {len(source)} | {len(back)} | {row[0]:.5f} | {row[1] / l:.2f} "
                  f"| {row[2]:.3f} | {row[3]:.3f} | {row[7]:.3f} | {row[9]:.2f} "
                  f"| {row[4] / l:.2f} | {row[5]:.3f} | {row[6]:.3f} | {row[8]:.3f} "
                  f"| {row[10]:.2f} |")
    if rows:
        med = [statistics.median(r[i] for r in rows) for i in range(11)]
        print(f"\nMedians over {len(rows)} models: extract CD {med[0]:.5f}, HD {med[1]:.4f} "
              f"({med[1] / l:.2f} l), recall {med[2]:.3f}, precision {med[3]:.3f}, type "
              f"agreement {med[7]:.3f}, pieces per source curve {med[9]:.2f}; oracle HD "
              f"{med[4]:.4f} ({med[4] / l:.2f} l), recall {med[5]:.3f}, precision "
              f"{med[6]:.3f}, type agreement {med[8]:.3f}, pieces {med[10]:.2f}.")
    for name, why in failed:
        print(f"failed: {name}: {why}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Extract a part's sharp feature curves from a scan and write them as STEP edges.

Reads the scan (PLY, XYZ, PCD, NPY point files, or an OBJ/STL/OFF mesh, sampled to points),
normalises it, predicts the NerVE grid with the network (a model shipped inside the package:
by default the 64^3 one for a clean cloud of at least 3 points per occupied 32^3 cube, a
32^3 one trained to read more neighbours per point for a noisy cloud, and the 32^3 one for
a sparser clean cloud, each where it reads best, and extract says which; --resolution 32
or 64 asks for the plain model of that resolution, --model for another file; the shipped
models average the network's output over 4 exact axis flips of the cloud, --passes 1 is
one pass and faster), turns the grid into
curves (refinement and fitting: lines, circles, arcs, ellipses, B-splines) and writes them
as a STEP file in the scan's own coordinates and units. Clouds larger than --points are
subsampled (reported; by default to what the model reads best: 32768 points at 64^3, 16384
at 32^3, and auto picks on 16384); a cloud of at least twice --points gives each pass its
own subsample of that many (up to one per pass: the passes see more of a dense scan);
isolated outliers are dropped before normalising.

A noisy cloud (Gaussian-like noise of more than about a tenth of a cube) is said so, and its
curve cubes are linked at a lower face-flag threshold (docs/benchmarks.md, "ninth session").

--json prints one object: {"input", "output", "points": {"read", "outliers", "used",
"per_pass"},
"resolution", "model_choice" (why --resolution auto picked that model; null otherwise),
"cubes", "threshold", "low_threshold", "passes", "noise": {"level",
"face_logit"}, "curves": {TYPE: n}, "junctions",
"seconds": {stage: s}, "peak_mib": {"main": MiB, "writer": MiB}} (the STEP file is written
by a second process that loads OpenCascade while the first reads the scan and runs the
network; "writer" is absent where that process could not be used and the first wrote the
file).

Examples:
  nerve-cad extract examples/scan.ply -o edges.step
  nerve-cad extract scan.xyz -o edges.step --json
  nerve-cad extract part.stl -o edges.step --points 16384 --save-grid grid.npz
  nerve-cad extract scan.ply -o edges.step --resolution 32
  nerve-cad extract scan.ply -o edges.step --model my_model.pt --keep-protruding
  nerve-cad extract scan.ply -o edges.step --passes 1 --threshold 0.8
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from ..constants import MODEL_POINTS
from ..errors import NerveInputError
from ..io import check_output_file
from . import resolution_arg

#: the console script exits without the interpreter's teardown once run() has returned
#: (nerve_cad.cli.entry): every file is written and closed, the writer process joined
EXIT_WITHOUT_TEARDOWN = True
HELP = "scan (points or mesh) -> sharp feature curves as STEP edges"
#: Largest --points: the network's cost grows with the points (the defaults: MODEL_POINTS).
MAX_POINTS = 2_000_000


def add_arguments(parser) -> None:
    parser.add_argument("scan", help="point file (.ply .xyz .pcd .npy) or mesh (.obj .stl .off)")
    parser.add_argument("-o", "--output", required=True, help="STEP file to write")
    parser.add_argument("--model", default=None,
                        help="trained model (.pt); default: the model shipped in the package")
    parser.add_argument("--resolution", type=resolution_arg, default=None,
                        help="grid resolution: which shipped model, 32, 64 (finer features, "
                        "slower) or auto (the default: 64 for a clean, dense cloud, 32 for a "
                        "noisy (the noisy-cloud model) or sparse one), or the one --model "
                        "must have")
    parser.add_argument("--points", type=int, default=None,
                        help="points one pass reads: a larger cloud is subsampled, one "
                        "of twice as many gives each pass its own subsample (default: the "
                        "model's: 32768 at 64^3, 16384 at 32^3; a mesh is sampled to the "
                        "larger)")
    parser.add_argument("--threshold", type=float, default=None,
                        help="occupancy probability for a cube to hold a curve "
                        "(default: the model's, chosen on its validation split)")
    parser.add_argument("--low-threshold", type=float, default=None,
                        help="hysteresis: a cube above this probability holds a curve too when "
                        "such cubes join it to one above --threshold (default 0.4, at most "
                        "--threshold; equal to it: plain thresholding)")
    parser.add_argument("--passes", type=int, choices=(1, 2, 3, 4), default=None,
                        help="test-time augmentation: average the network's output (occupancy, "
                        "curve points, face flags) over this many exact flips of the cloud "
                        "(default: the model's)")
    parser.add_argument("--keep-protruding", action="store_true",
                        help="keep long dangling branches (no B-rep constraint)")
    parser.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    parser.add_argument("--save-grid", metavar="G.npz", default=None,
                        help="also save the predicted grid and the frame as .npz")
    parser.add_argument("--png", metavar="PREVIEW.png", default=None,
                        help="also render a three-view preview of cloud and curves")
    parser.add_argument("--json", action="store_true", help="print one JSON object (see above)")


def _load_model(args, writer):
    """The model of --model / --resolution (each run sharing the cores with the writer), or
    a ModelChoice of the shipped ones for --resolution auto (the default without
    --model)."""
    from ..model.choice import ModelChoice
    from ..model.infer import load_inference_model

    if args.model is not None and args.resolution == "auto":
        raise NerveInputError(args.model, "--resolution auto picks one of the shipped models; "
                              "with --model give the model's resolution or none")
    if args.model is not None or args.resolution not in (None, "auto"):
        return _SharingCores(load_inference_model(args.model, resolution=args.resolution),
                             writer)
    return ModelChoice.shipped(lambda path: _SharingCores(load_inference_model(path), writer))


def _check_distinct(scan: Path, outputs: list[Path]) -> None:
    """Refuse an output that is the scan itself or another output (one would overwrite the
    other)."""
    seen: dict[Path, Path] = {scan.resolve(): scan}
    for path in outputs:
        key = path.resolve()
        if key in seen:
            what = "the input scan" if seen[key] == scan else f"another output ({seen[key]})"
            raise NerveInputError(path, f"is {what}; give each output its own file name")
        seen[key] = path


def _save_grid(path: Path, result) -> None:
    import numpy as np

    from ..io import atomic_open

    arrays = {**result.grid.to_arrays(), "frame_center": result.scan.frame.center,
              "frame_scale": np.float64(result.scan.frame.scale),
              "points": result.scan.points.astype(np.float32)}
    with atomic_open(path, "wb") as f:
        np.savez_compressed(f, **arrays)


class _SharingCores:
    """The model, run with one BLAS thread fewer than this process may use for each network
    pass that starts while the STEP writer still loads OpenCascade on a core of its own (a
    BLAS thread that shares a core with it stalls the others: the network ran 1.6x slower
    so on 2 cores); all of them once it has loaded."""

    def __init__(self, model, writer):
        import os

        self.model, self.writer = model, writer
        cores = (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                 else os.cpu_count())
        self.fewer = max(1, (cores or 1) - 1)

    def __getattr__(self, name):
        return getattr(self.model, name)

    def decode(self, *args, **kwargs):
        from threadpoolctl import threadpool_limits

        with threadpool_limits(self.fewer if self.writer.loading else None):
            return self.model.decode(*args, **kwargs)


def _peak_mib(writer) -> dict:
    """Peak resident memory (MiB) of this process and of the STEP writer process, if any."""
    import resource

    main = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    out = {"main": round(main, 1)}
    if writer.child_peak_mib is not None:
        out["writer"] = round(writer.child_peak_mib, 1)
    return out


def run(args) -> int:
    t_start = time.perf_counter()
    out = Path(args.output)
    outputs = [out] + [Path(p) for p in (args.save_grid, args.png) if p]
    for path in outputs:
        check_output_file(path)
    _check_distinct(Path(args.scan), outputs)
    if args.points is not None and not 1 <= args.points <= MAX_POINTS:
        raise NerveInputError(None, f"--points must be between 1 and {MAX_POINTS}, got "
                              f"{args.points}")

    t0 = time.perf_counter()
    from converters.step.background import BackgroundStepWriter

    # OpenCascade and scipy load in a forked process while this one imports trimesh and
    # scipy, reads the scan and predicts: forked first, so that the imports of both run
    # on two cores at once (the child then writes the file)
    with BackgroundStepWriter() as writer:
        import scipy.interpolate  # noqa: F401  (fit evaluates splines)

        from converters.points import load_points

        from ..model.config import TTA_TRANSFORMS

        # a mesh gives each pass its own sample (as a dense cloud does)
        per_pass = args.points or max(MODEL_POINTS.values())
        passes = args.passes or len(TTA_TRANSFORMS)
        cloud = load_points(args.scan, mesh_points=per_pass * passes, seed=args.seed)
        t_read = time.perf_counter() - t0
        return _extract(args, cloud, out, writer, t_start, t_read)


def _extract(args, cloud, out: Path, writer, t_start: float, t_read: float) -> int:
    from ..model.choice import ModelChoice
    from ..pipeline.extract import extract_curves
    from . import checked_thresholds

    given = _load_model(args, writer)
    for m in given.models if isinstance(given, ModelChoice) else (given,):
        checked_thresholds(m, args.threshold, args.low_threshold)
    result = extract_curves(cloud.points, given, source=args.scan,
                            max_points=args.points, seed=args.seed, threshold=args.threshold,
                            keep_protruding=args.keep_protruding, passes=args.passes,
                            low_threshold=args.low_threshold)
    model = result.model
    threshold, low_threshold = checked_thresholds(model, args.threshold, args.low_threshold)
    if len(result.curves) == 0:
        raise NerveInputError(
            args.scan, f"no sharp curves found ({len(result.grid)} cubes predicted); "
            "is it a scan of a part with sharp edges?")
    # every output or none: the extras first (each atomic), removed if a later one fails
    written: list[Path] = []
    try:
        if args.save_grid:
            _save_grid(Path(args.save_grid), result)
            written.append(Path(args.save_grid))
        if args.png:
            from ..evaluation.preview import render_preview

            render_preview(result.scan.frame.from_frame(result.scan.points), result.curves,
                           Path(args.png), title=Path(args.scan).name)
            written.append(Path(args.png))
        t0 = time.perf_counter()
        writer.write(result.curves, out)
        t_write = time.perf_counter() - t0
    except BaseException:
        for path in written:
            path.unlink(missing_ok=True)
        raise
    seconds = {"read": t_read, **result.seconds, "step_write": t_write,
               "total": time.perf_counter() - t_start}
    from ..model.predict import face_logit

    face = face_logit(result.noise)
    report = {
        "input": str(args.scan),
        "output": str(out),
        "points": {"read": result.scan.n_input, "outliers": result.scan.n_outliers,
                   "used": result.scan.n_used, "per_pass": result.scan.pass_points},
        "resolution": model.config.resolution,
        "model_choice": result.choice or None,
        "cubes": len(result.grid),
        "threshold": threshold,
        "low_threshold": low_threshold,
        "passes": args.passes if args.passes is not None else model.passes,
        "noise": {"level": round(result.noise, 4), "face_logit": round(face, 3)},
        "curves": result.curves.counts(),
        "junctions": int(len(result.curves.junctions)),
        "seconds": {k: round(v, 4) for k, v in seconds.items()},
        "peak_mib": _peak_mib(writer),
    }
    if args.json:
        print(json.dumps(report))
    else:
        from ..evaluation.roundtrip import counts_text

        counts = counts_text(report["curves"])
        sub = ""
        if result.scan.pass_points < result.scan.n_used:
            sub = (f" ({result.scan.n_used // result.scan.pass_points} subsamples of "
                   f"{result.scan.pass_points}, one per pass)")
        elif result.scan.n_used < result.scan.n_input - result.scan.n_outliers:
            sub = f" (subsampled to {result.scan.n_used})"
        noisy = (f", noisy (level {result.noise:.2f}: face flags above logit {face:.2f})"
                 if face < 0 else "")
        chosen = f" ({result.choice})" if result.choice else ""
        print(f"{args.scan}: {result.scan.n_input} points{sub}, "
              f"{result.scan.n_outliers} outliers dropped{noisy}, "
              f"{model.config.resolution}^3 model{chosen}, {len(result.grid)} cubes -> "
              f"{len(result.curves)} curves ({counts}) -> {out} "
              f"in {seconds['total']:.2f} s")
    return 0

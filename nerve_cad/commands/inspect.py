"""Summarise one input file: a STEP part, an ABC features YAML, a mesh or a point cloud.

What each kind reports (``--json`` prints exactly one JSON object to stdout):

  STEP (.step .stp)          {"kind": "step", "edges": {TYPE: n}, "sharp": {TYPE: n}}
                             unique B-rep edges by curve type, and the sharp ones among them
  features (.yml .yaml)      {"kind": "abc-features", "curves": {TYPE: n},
                              "sharp": {TYPE: n}, "surfaces": {TYPE: n}}
                             an ABC features file; when the model's OBJ lies beside it
                             (same name with "trimesh" for "features", .obj), its vertex
                             and face counts are checked against the YAML's indices:
                             curve vertices or surface faces beyond the OBJ are bad
                             input (a cut OBJ or another model's, exit 2); surface
                             vertices beyond it while the rest fits (some real ABC
                             pairs) only a warning line on stderr, the summary unchanged
  mesh (.obj .stl .off,      {"kind": "mesh", "vertices": n, "faces": n,
        .ply with faces)      "bbox": [[xmin, ymin, zmin], [xmax, ymax, zmax]]}
  points (.ply .xyz .txt     {"kind": "points", "points": n,
          .pcd .npy)          "bbox": [[xmin, ymin, zmin], [xmax, ymax, zmax]]}

TYPE is Line, Circle, Ellipse, BSpline or Other (the ABC names). Coordinates are the
file's own, in its units. A bad file (missing, a folder, empty, unreadable, truncated, not
the kind its suffix says) is one line on stderr naming the file and the problem, exit 2.

Examples:
  nerve-cad inspect examples/part.step
  nerve-cad inspect examples/scan.ply --json
  nerve-cad inspect 00000050_80d90bfdd2e74e709956122a_features_000.yml --json
  nerve-cad inspect model_trimesh_000.obj
"""

from __future__ import annotations

import json
from pathlib import Path

from ..constants import WORKER_TIMEOUT_S
from . import add_timeout_argument

HELP = "summarise a STEP, ABC features YAML, mesh or point file (--json for scripts)"

__all__ = ["HELP", "add_arguments", "run", "inspect_file"]

STEP_SUFFIXES = (".step", ".stp")
FEATURES_SUFFIXES = (".yml", ".yaml")


def add_arguments(parser) -> None:
    parser.add_argument("file", metavar="FILE", help="STEP, features YAML, mesh or point file")
    parser.add_argument(
        "--json", action="store_true", help="print one JSON object (see above) instead of text"
    )
    add_timeout_argument(parser, "reading a STEP file")


def _bbox(points) -> list[list[float]]:
    return [[float(x) for x in points.min(axis=0)], [float(x) for x in points.max(axis=0)]]


def step_summary(path: Path) -> dict:
    from converters.step.read import summarize_step
    from nerve_cad.evaluation.roundtrip import ordered_counts

    s = summarize_step(path)
    return {"kind": "step", "edges": ordered_counts(s["edges"]),
            "sharp": ordered_counts(s["sharp"])}


def _summarize_step(path: Path, timeout: float | None) -> dict:
    from ..pool import call_isolated

    # in a worker process: OpenCascade's parser can crash on a corrupt file
    return call_isolated(step_summary, path, path=path, what="reading this STEP file",
                         timeout=timeout)


def sibling_obj(path: Path) -> Path | None:
    """The ABC OBJ of a features YAML in the same folder (``_features_`` -> ``_trimesh_``)."""
    name = path.name
    if "_features_" not in name:
        return None
    obj = path.with_name(name.replace("_features_", "_trimesh_")).with_suffix(".obj")
    return obj if obj.is_file() else None


def _check_surface_indices(features, n_vertices: int, n_faces: int, obj: Path) -> str | None:
    """Surface indices against the OBJ: the warning line for vertices past it, else None.

    Raises:
        NerveInputError: a surface names a face the OBJ does not have (cut or other OBJ).
    """
    import numpy as np

    from ..errors import NerveInputError

    def top(arrays) -> int:
        return max((int(np.max(a)) for a in arrays if len(a)), default=-1)

    top_f = top(s.face_indices for s in features.surfaces)
    if top_f >= n_faces:
        raise NerveInputError(
            features.path,
            f"surfaces name faces up to {top_f} (0-based) but {obj} has {n_faces} faces; "
            "the OBJ is cut or of another model: use the trimesh .obj of the same model id "
            "and index",
        )
    top_v = top(s.vert_indices for s in features.surfaces)
    if top_v < n_vertices:
        return None
    return (f"warning: {features.path}: surfaces index vertices up to {top_v} (0-based), "
            f"the OBJ has {n_vertices} ({obj.name}); curves are fine")


def _summarize_features(path: Path, warnings: list[str]) -> dict:
    from converters.abc import load as abc
    from nerve_cad.evaluation.roundtrip import ordered_counts

    features = abc.load_features(path)
    s = abc.summarize_features(features)
    out = {
        "kind": "abc-features",
        "curves": ordered_counts(s["curves"]),
        "sharp": ordered_counts(s["sharp"]),
        "surfaces": ordered_counts(s["surfaces"]),
    }
    obj = sibling_obj(path)
    if obj is not None:
        vertices, faces = abc.load_obj(obj)
        # curve vertices or surface faces beyond the OBJ: a cut OBJ or another model's (bad
        # input); surface vertices a little beyond it while curves and faces fit happens in
        # real ABC pairs (00000026, 00002300): a warning
        abc.check_indices(features, len(vertices), obj, scope="curves")
        line = _check_surface_indices(features, len(vertices), len(faces), obj)
        if line is not None:
            warnings.append(line)
    return out


def _summarize_geometry(path: Path) -> dict:
    from converters.points import read_file

    data = read_file(path)
    if isinstance(data, tuple):  # a mesh: (vertices, faces)
        return {
            "kind": "mesh",
            "vertices": len(data.vertices),
            "faces": len(data.faces),
            "bbox": _bbox(data.vertices),
        }
    return {"kind": "points", "points": len(data), "bbox": _bbox(data)}


def inspect_file(path, *, warnings: list[str] | None = None,
                 timeout: float | None = WORKER_TIMEOUT_S) -> dict:
    """The ``--json`` object for one file (see the module docstring).

    Args:
        path: the file.
        warnings: when given, warning lines (``"warning: ..."``) are appended to it.
        timeout: seconds a STEP file's reading may take (None: no limit).

    Raises:
        NerveInputError: the file is missing, a folder, empty, unreadable, past ``timeout``
            (STEP), or its suffix is not one of the supported kinds.
    """
    from converters.points import check_file, supported_suffixes

    from ..errors import NerveInputError

    p = check_file(path)
    suffix = p.suffix.lower()
    if suffix in STEP_SUFFIXES:
        return _summarize_step(p, timeout)
    if suffix in FEATURES_SUFFIXES:
        return _summarize_features(p, [] if warnings is None else warnings)
    if suffix in supported_suffixes():
        return _summarize_geometry(p)
    known = sorted(set(STEP_SUFFIXES + FEATURES_SUFFIXES + tuple(supported_suffixes())))
    raise NerveInputError(
        p, f"unknown file type {suffix or '(no suffix)'!r}; inspect reads " + ", ".join(known)
    )


def _line(label: str, counts: dict[str, int]) -> str:
    total = sum(counts.values())
    parts = ", ".join(f"{n} {k}" for k, n in counts.items())
    return f"  {label:<9}{total}" + (f" ({parts})" if parts else "")


def _text(path: str, s: dict) -> str:
    lines = [f"{path}: {s['kind']}"]
    if s["kind"] == "step":
        lines += [_line("edges", s["edges"]), _line("sharp", s["sharp"])]
    elif s["kind"] == "abc-features":
        lines += [
            _line("curves", s["curves"]),
            _line("sharp", s["sharp"]),
            _line("surfaces", s["surfaces"]),
        ]
    else:
        if s["kind"] == "mesh":
            lines += [f"  vertices {s['vertices']}", f"  faces    {s['faces']}"]
        else:
            lines += [f"  points   {s['points']}"]
        lo, hi = s["bbox"]
        size = [h - lo_ for lo_, h in zip(lo, hi, strict=True)]
        lines += [
            "  bbox     ["
            + ", ".join(f"{x + 0.0:.6g}" for x in lo)
            + "] .. ["
            + ", ".join(f"{x + 0.0:.6g}" for x in hi)
            + "]",
            "  size     " + " x ".join(f"{x:.6g}" for x in size),
        ]
    return "\n".join(lines)


def run(args) -> int:
    import sys

    warnings: list[str] = []
    summary = inspect_file(args.file, warnings=warnings, timeout=args.timeout)
    for line in warnings:
        print(line, file=sys.stderr)
    if args.json:
        print(json.dumps(summary))
    else:
        print(_text(args.file, summary))
    return 0

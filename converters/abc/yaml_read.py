"""ABC dataset files: features YAML, trimesh OBJ and the ABC file naming.

Covers

* typed, frozen records for every curve and surface type of the ABC features YAML
  (ABC supplementary, Sec. 2.3): curves ``Line``, ``Circle``, ``Ellipse``, ``BSpline``,
  ``Other``; surfaces ``Plane``, ``Cylinder``, ``Cone``, ``Sphere``, ``Torus``,
  ``Revolution``, ``Extrusion``, ``BSpline``, ``Other``;
* :func:`load_features` (libyaml's C loader; PyYAML's pure-Python loader is about 4x
  slower, 7 s of CPU on 00000026's 3.4 MB file, see docs/benchmarks.md);
* :func:`feature_curve_to_value`: a feature curve as a :mod:`nerve_cad.values.curves` value;
* :func:`find_abc_models` / :func:`parse_abc_name`: ABC file names
  ``{8-digit id}_{24-hex}_{kind}_{3-digit index}.{ext}``;
* :func:`load_obj` and :func:`check_indices`: the trimesh OBJ, in the file's vertex order,
  and the check that the YAML's vertex indices fit it;
* :func:`summarize_features`: counts by type for ``nerve-cad inspect --json``.

Quirks of the real files handled here (see ``shared/abc/README.md``):

* **Index base.** The chunk files' ``vert_indices`` are 0-based; the copy on the ABC web
  page is 1-based. Rule (:func:`detect_index_base`): a file is 1-based when the smallest
  valid vertex index over all curves and surfaces is 1, i.e. vertex 0 appears nowhere.
  The surfaces of a features file cover every mesh vertex, so a 0-based file always
  names vertex 0. Indices are normalised to 0-based and ``Features.index_base`` records
  what the file used. ``face_indices`` are 0-based in both copies and are not shifted.
* **Invalid indices.** ``-1`` entries in ``vert_indices`` (00000002) are removed together
  with their ``vert_parameters`` entry; each record's ``n_invalid`` and
  ``Features.n_invalid`` count them. The file's first and last parameters are kept in
  ``t_range`` before removal, so a curve's range does not depend on them.
* **Scaled interior parameters.** For many curves (circles, ellipses, cubic B-splines)
  the interior ``vert_parameters`` are 1000 times the true parameter while the two end
  values are right (``[0.0, 51.93, ..., 6231.26, 6.283]``). Curve ranges come from the
  end values; :meth:`FeatureCurve.parameters` returns the interior values divided by 1000
  when all of them then fall in the end range and not all of them did before.
* **Closed circles** repeat their first vertex index at the end; such a circle (or one
  whose end parameters are 2 pi apart) is a full circle.
"""

from __future__ import annotations

import os
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nerve_cad.constants import (
    ABC_FULL_CIRCLE_TOLERANCE,
    ABC_INTERIOR_PARAMETER_SCALE,
    ABC_PARAMETER_RANGE_TOLERANCE,
)
from nerve_cad.errors import NerveInputError, first_line
from nerve_cad.values.curves import BSpline, Circle, Curve, Ellipse, Line

__all__ = [
    "CURVE_TYPES",
    "SURFACE_TYPES",
    "ABC_KINDS",
    "FeatureCurve",
    "AbcLine",
    "AbcCircle",
    "AbcEllipse",
    "AbcBSplineCurve",
    "AbcOtherCurve",
    "FeatureSurface",
    "AbcPlane",
    "AbcCylinder",
    "AbcCone",
    "AbcSphere",
    "AbcTorus",
    "AbcRevolution",
    "AbcExtrusion",
    "AbcBSplineSurface",
    "AbcOtherSurface",
    "Features",
    "load_features",
    "detect_index_base",
    "feature_curve_to_value",
    "curve_value_parameters",
    "AbcModel",
    "AbcName",
    "parse_abc_name",
    "find_abc_models",
    "load_obj",
    "check_indices",
    "summarize_features",
]

#: ABC curve and surface type names (ABC supplementary, Sec. 2.3).
CURVE_TYPES = ("Line", "Circle", "Ellipse", "BSpline", "Other")
SURFACE_TYPES = (
    "Plane",
    "Cylinder",
    "Cone",
    "Sphere",
    "Torus",
    "Revolution",
    "Extrusion",
    "BSpline",
    "Other",
)
#: ABC file kinds and the extension each is written with.
ABC_KINDS = {
    "step": "step",
    "features": "yml",
    "trimesh": "obj",
    "stats": "yml",
    "metadata": "yml",
    "featurescript": "yml",
}

TWO_PI = 2.0 * np.pi


# --------------------------------------------------------------------------- records


@dataclass(frozen=True, eq=False, kw_only=True)
class FeatureCurve:
    """One entry of the features file's ``curves`` list (common fields).

    Attributes:
        type: the ABC type name as written in the file (``Line``, ``Circle``, ...).
        index: position of the curve in the file's ``curves`` list.
        sharp: True when the curve is a sharp feature curve.
        vert_indices: (K,) int64 mesh vertex indices, 0-based, ``-1`` entries removed.
        vert_parameters: (K,) float64 curve parameters of those vertices, as in the file
            (``parameters`` holds the corrected ones).
        t_range: the file's first and last parameter (before any removal), or None when
            the curve lists no vertex.
        closed_loop: True when the file's ``vert_indices`` start and end on one vertex.
        n_invalid: how many ``-1`` indices were removed.
        parameters: (K,) float64 parameters of ``vert_indices`` with the 1000x quirk
            undone: the interior values (all but the file's first and last entries) are
            divided by ``ABC_INTERIOR_PARAMETER_SCALE`` when all of them then lie in the
            end range ``t_range`` and not all of them did as written; otherwise equal to
            ``vert_parameters``.
        interior_scaled: True when ``parameters`` undid that scaling.
    """

    type: str
    index: int
    sharp: bool
    vert_indices: np.ndarray
    vert_parameters: np.ndarray
    t_range: tuple[float, float] | None
    closed_loop: bool
    n_invalid: int
    parameters: np.ndarray
    interior_scaled: bool

    def to_curve(self, *, trim: bool = True) -> Curve | None:
        """This curve as a :mod:`nerve_cad.values.curves` value, None for ``Other``
        (see :func:`feature_curve_to_value`).

        Raises:
            NerveInputError: a field the type needs is missing or malformed.
        """
        return feature_curve_to_value(self, trim=trim)


@dataclass(frozen=True, eq=False, kw_only=True)
class AbcLine(FeatureCurve):
    """Line ``c(t) = location + t * direction``; location, direction (3,) float64."""

    location: np.ndarray | None = None
    direction: np.ndarray | None = None


@dataclass(frozen=True, eq=False, kw_only=True)
class AbcCircle(FeatureCurve):
    """Circle ``c(t) = location + r cos(t) x_axis + r sin(t) y_axis``; vectors (3,)."""

    location: np.ndarray | None = None
    z_axis: np.ndarray | None = None
    radius: float | None = None
    x_axis: np.ndarray | None = None
    y_axis: np.ndarray | None = None


@dataclass(frozen=True, eq=False, kw_only=True)
class AbcEllipse(FeatureCurve):
    """Ellipse ``c(t) = center + rx cos(t) x_axis + ry sin(t) y_axis``.

    ``center`` is ``location`` when the file gives one, else the foci's midpoint. The
    files write the radii as ``maj_radius`` / ``min_radius`` (the paper names them
    ``x_radius`` / ``y_radius``); both spellings are read into ``x_radius`` / ``y_radius``.
    """

    focus1: np.ndarray | None = None
    focus2: np.ndarray | None = None
    x_axis: np.ndarray | None = None
    y_axis: np.ndarray | None = None
    z_axis: np.ndarray | None = None
    x_radius: float | None = None
    y_radius: float | None = None
    location: np.ndarray | None = None

    @property
    def center(self) -> np.ndarray | None:
        if self.location is not None:
            return self.location
        if self.focus1 is None or self.focus2 is None:
            return None
        return 0.5 * (self.focus1 + self.focus2)


@dataclass(frozen=True, eq=False, kw_only=True)
class AbcBSplineCurve(FeatureCurve):
    """B-spline curve: poles (n, 3), knots (n + degree + 1,) with multiplicities written
    out, weights (n,) or None."""

    rational: bool | None = None
    closed: bool | None = None
    continuity: int | None = None
    degree: int | None = None
    poles: np.ndarray | None = None
    knots: np.ndarray | None = None
    weights: np.ndarray | None = None


@dataclass(frozen=True, eq=False, kw_only=True)
class AbcOtherCurve(FeatureCurve):
    """A curve of type ``Other`` (or a type this module does not know): indices only."""


@dataclass(frozen=True, eq=False, kw_only=True)
class FeatureSurface:
    """One entry of the features file's ``surfaces`` list (common fields).

    Attributes:
        type: the ABC type name as written in the file.
        index: position in the file's ``surfaces`` list.
        vert_indices: (K,) int64 mesh vertex indices, 0-based, ``-1`` entries removed.
        vert_parameters: (K, 2) float64 (u, v) of those vertices.
        face_indices: (F,) int64 mesh face indices, 0-based.
        n_invalid: how many ``-1`` vertex indices were removed.
    """

    type: str
    index: int
    vert_indices: np.ndarray
    vert_parameters: np.ndarray
    face_indices: np.ndarray
    n_invalid: int


@dataclass(frozen=True, eq=False, kw_only=True)
class _PlacedSurface(FeatureSurface):
    """A surface with a local frame: ``location`` and three axes."""

    location: np.ndarray | None = None
    x_axis: np.ndarray | None = None
    y_axis: np.ndarray | None = None
    z_axis: np.ndarray | None = None


@dataclass(frozen=True, eq=False, kw_only=True)
class _QuadricSurface(_PlacedSurface):
    """A placed surface with its implicit ``coefficients`` (plane (4,), quadric (10,))."""

    coefficients: np.ndarray | None = None


@dataclass(frozen=True, eq=False, kw_only=True)
class AbcPlane(_QuadricSurface):
    """Plane ``p(u, v) = location + u x_axis + v y_axis``; coefficients (4,)."""


@dataclass(frozen=True, eq=False, kw_only=True)
class AbcCylinder(_QuadricSurface):
    """Cylinder of ``radius`` around ``z_axis`` through ``location``; quadric (10,)."""

    radius: float | None = None


@dataclass(frozen=True, eq=False, kw_only=True)
class AbcCone(_QuadricSurface):
    """Cone: base circle ``radius`` at ``location``, half-angle ``angle``, ``apex``."""

    radius: float | None = None
    angle: float | None = None
    apex: np.ndarray | None = None


@dataclass(frozen=True, eq=False, kw_only=True)
class AbcSphere(_QuadricSurface):
    """Sphere of ``radius`` at ``location``; the files omit ``z_axis`` (None then)."""

    radius: float | None = None


@dataclass(frozen=True, eq=False, kw_only=True)
class AbcTorus(_PlacedSurface):
    """Torus around ``z_axis`` at ``location`` with ``max_radius`` / ``min_radius``."""

    max_radius: float | None = None
    min_radius: float | None = None


@dataclass(frozen=True, eq=False, kw_only=True)
class AbcRevolution(FeatureSurface):
    """Surface of revolution: ``curve`` rotated around ``z_axis`` through ``location``."""

    location: np.ndarray | None = None
    z_axis: np.ndarray | None = None
    curve: FeatureCurve | None = None


@dataclass(frozen=True, eq=False, kw_only=True)
class AbcExtrusion(FeatureSurface):
    """Surface of linear extrusion: ``curve`` (u) swept along ``direction`` (v)."""

    direction: np.ndarray | None = None
    curve: FeatureCurve | None = None


@dataclass(frozen=True, eq=False, kw_only=True)
class AbcBSplineSurface(FeatureSurface):
    """B-spline patch: poles (nu, nv, 3), u_knots / v_knots with multiplicities, weights
    (nu, nv) or None."""

    u_rational: bool | None = None
    v_rational: bool | None = None
    u_closed: bool | None = None
    v_closed: bool | None = None
    continuity: int | None = None
    u_degree: int | None = None
    v_degree: int | None = None
    poles: np.ndarray | None = None
    u_knots: np.ndarray | None = None
    v_knots: np.ndarray | None = None
    weights: np.ndarray | None = None


@dataclass(frozen=True, eq=False, kw_only=True)
class AbcOtherSurface(FeatureSurface):
    """A surface of type ``Other`` (or unknown): indices only."""


@dataclass(frozen=True, eq=False)
class Features:
    """A loaded features file.

    Attributes:
        curves: the curve records, in file order.
        surfaces: the surface records, in file order.
        path: the file read.
        index_base: 0 or 1, the base of the file's ``vert_indices`` (the records are
            always 0-based).
        n_invalid: ``-1`` vertex indices removed over all records.
    """

    curves: tuple[FeatureCurve, ...]
    surfaces: tuple[FeatureSurface, ...]
    path: Path
    index_base: int
    n_invalid: int = 0

    def max_vertex_index(self, *, scope: str = "all") -> int:
        """Largest 0-based vertex index over curves (``scope="curves"``), surfaces
        (``"surfaces"``) or both (``"all"``); -1 when there is none."""
        return max((_max(r.vert_indices) for r in _scoped(self, scope)), default=-1)


# --------------------------------------------------------------------------- loading


#: A YAML anchor (``&name``) and alias (``*name``) token: a node property where a value may
#: start (after a line start, space, ``[``, ``{``, ``,``, ``:`` or ``-``).
_YAML_ANCHOR = re.compile(rb"(?:^|[\s\[{,:-])&[^\s\]},]", re.MULTILINE)
_YAML_ALIAS = re.compile(rb"(?:^|[\s\[{,:-])\*[^\s\]},]", re.MULTILINE)


def _c_loader():
    import yaml

    loader = getattr(yaml, "CSafeLoader", None)
    if loader is None:
        raise RuntimeError(
            "PyYAML was built without libyaml, so yaml.CSafeLoader is missing; the "
            "pure-Python loader is several times slower on ABC features files. Reinstall "
            "PyYAML with libyaml (pip install --force-reinstall pyyaml from a wheel)."
        )
    return loader


def _read_yaml(path: Path) -> Any:
    import yaml

    loader = _c_loader()
    if not path.exists():
        raise NerveInputError(path, "no such file; check the path to the features .yml")
    if path.is_dir():
        raise NerveInputError(path, "is a folder; give the features .yml file itself")
    try:
        data = path.read_bytes()
    except OSError as err:
        raise NerveInputError(path, f"cannot read ({err.strerror}); check permissions") from err
    if not data.strip():
        raise NerveInputError(path, "empty file; expected an ABC features YAML file")
    if _YAML_ANCHOR.search(data) and _YAML_ALIAS.search(data):
        # ABC features files use no anchors; aliases to them can expand a KB file into GBs
        # ("billion laughs") before any check could run
        raise NerveInputError(path, "uses YAML anchors and aliases, which ABC features files "
                              "never do (and which can expand without bound); refused")
    try:
        return yaml.load(data, Loader=loader)
    except yaml.YAMLError as err:
        first = first_line(err)
        raise NerveInputError(
            path, f"not a readable YAML file ({first}); give an ABC *_features_*.yml file"
        ) from err


def load_features(path: str | os.PathLike, *, index_base: int | None = None) -> Features:
    """Read an ABC features YAML file into typed records with 0-based indices.

    Args:
        path: the ``*_features_*.yml`` file.
        index_base: 0 or 1 to state the file's vertex index base; None (default)
            detects it (see :func:`detect_index_base`).

    Returns:
        Features with ``curves`` and ``surfaces`` in file order.

    Raises:
        NerveInputError: missing file, a folder, empty file, bytes that are not YAML,
            YAML that is not a features file (no ``curves`` / ``surfaces`` lists of
            mappings), a record with malformed fields.
        RuntimeError: PyYAML lacks its C loader.
    """
    p = Path(path)
    doc = _read_yaml(p)
    if not isinstance(doc, dict) or not ({"curves", "surfaces"} & set(doc)):
        got = (
            type(doc).__name__
            if not isinstance(doc, dict)
            else "keys " + ", ".join(sorted(map(str, doc))[:6])
        )
        raise NerveInputError(
            p,
            f"not an ABC features file: no 'curves' / 'surfaces' lists (found {got}); "
            "give the *_features_*.yml file of the model",
        )
    raw_curves = _record_list(p, doc, "curves")
    raw_surfaces = _record_list(p, doc, "surfaces")
    if index_base is None:
        index_base = detect_index_base(raw_curves, raw_surfaces)
    elif index_base not in (0, 1):
        raise ValueError(f"index_base must be 0 or 1, got {index_base!r}")
    curves = tuple(_curve(p, i, r, index_base) for i, r in enumerate(raw_curves))
    surfaces = tuple(_surface(p, i, r, index_base) for i, r in enumerate(raw_surfaces))
    n_invalid = sum(r.n_invalid for r in curves) + sum(r.n_invalid for r in surfaces)
    return Features(curves, surfaces, p, int(index_base), n_invalid)


def _record_list(path: Path, doc: dict, key: str) -> list[dict]:
    items = doc.get(key)
    if items is None:
        return []
    if not isinstance(items, list):
        raise NerveInputError(
            path,
            f"'{key}' is a {type(items).__name__}, not a list; give an ABC *_features_*.yml file",
        )
    for i, item in enumerate(items):
        if not isinstance(item, dict) or "type" not in item:
            raise NerveInputError(
                path,
                f"{key}[{i}] is not a mapping with a 'type' (got {str(item)[:40]!r}); "
                "this looks like a stats file, give the *_features_*.yml file",
            )
    return items


def detect_index_base(curves: list[dict], surfaces: list[dict]) -> int:
    """The index base of raw ``curves`` / ``surfaces`` records (lists of mappings).

    Rule: 1 when the smallest valid (>= 0) ``vert_indices`` entry over all records is 1
    (vertex 0 is never named), else 0. A 0-based file's surfaces cover every mesh vertex,
    vertex 0 included; the 1-based web copy of 00000050 names vertices 1..22335.
    """
    lo = None
    for r in (*curves, *surfaces):
        vi = r.get("vert_indices")
        if not vi:
            continue
        a = np.asarray(vi)
        if a.dtype.kind not in "iu":
            continue
        a = a[a >= 0]
        if a.size:
            m = int(a.min())
            lo = m if lo is None else min(lo, m)
            if lo == 0:
                return 0
    return 1 if lo == 1 else 0


def _fail(path: Path, what: str, i: int, rtype: str, problem: str) -> NerveInputError:
    return NerveInputError(
        path, f"{what}[{i}] ({rtype}): {problem}; the file may be damaged, re-download it"
    )


def _vec(path, what, i, rtype, r: dict, key: str, n: int = 3) -> np.ndarray | None:
    v = r.get(key)
    if v is None:
        return None
    try:
        a = np.asarray(v, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as err:
        raise _fail(path, what, i, rtype, f"'{key}' is not numbers") from err
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise _fail(path, what, i, rtype, f"'{key}' must be {n} finite numbers, got {v!r:.60}")
    return a


def _num(path, what, i, rtype, r: dict, key: str) -> float | None:
    v = r.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise _fail(path, what, i, rtype, f"'{key}' must be a finite number, got {v!r:.40}")
    return float(v)


def _int(path, what, i, rtype, r: dict, key: str) -> int | None:
    v = r.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int):
        raise _fail(path, what, i, rtype, f"'{key}' must be an integer, got {v!r:.40}")
    return int(v)


def _bool(path, what, i, rtype, r: dict, key: str) -> bool | None:
    v = r.get(key)
    if v is None:
        return None
    if not isinstance(v, bool):
        raise _fail(path, what, i, rtype, f"'{key}' must be true/false, got {v!r:.40}")
    return v


def _array(path, what, i, rtype, r: dict, key: str, ndim: int, last: int | None = None):
    v = r.get(key)
    if v is None:
        return None
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise _fail(path, what, i, rtype, f"'{key}' is not a regular array of numbers") from err
    if a.ndim != ndim or (last is not None and a.shape[-1] != last) or not np.all(np.isfinite(a)):
        raise _fail(
            path,
            what,
            i,
            rtype,
            f"'{key}' has shape {a.shape}, expected {ndim}-d"
            + (f" with last axis {last}" if last else ""),
        )
    return a


def _indices(path, what, i, rtype, r, base: int, key: str = "vert_indices"):
    """(valid 0-based indices int64, keep mask, n_invalid) of ``r[key]``."""
    v = r.get(key) or []
    a = np.asarray(v)
    if a.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, bool), 0
    if a.ndim != 1 or a.dtype.kind not in "iu":
        raise _fail(path, what, i, rtype, f"'{key}' must be a list of integers")
    a = a.astype(np.int64)
    if np.any(a < -1):
        raise _fail(path, what, i, rtype, f"'{key}' holds {int(a.min())} (only -1 may be < 0)")
    keep = a >= 0
    out = a[keep] - base
    if np.any(out < 0):
        raise _fail(path, what, i, rtype, f"'{key}' holds 0 in a file read as 1-based")
    return out, keep, int((~keep).sum())


def _common_curve(path: Path, i: int, r: dict, base: int) -> dict:
    rtype = str(r.get("type"))
    raw_vi = r.get("vert_indices") or []
    vi, keep, n_bad = _indices(path, "curves", i, rtype, r, base)
    vp = _array(path, "curves", i, rtype, r, "vert_parameters", 1)
    vp = np.zeros(0) if vp is None else vp
    if vp.shape[0] != keep.shape[0]:
        raise _fail(
            path,
            "curves",
            i,
            rtype,
            f"{keep.shape[0]} vert_indices but {vp.shape[0]} vert_parameters",
        )
    sharp = _bool(path, "curves", i, rtype, r, "sharp")
    params, scaled = _unscale_interior(vp, keep)
    return dict(
        type=rtype,
        index=i,
        sharp=bool(sharp),
        vert_indices=vi,
        vert_parameters=vp[keep],
        t_range=(float(vp[0]), float(vp[-1])) if vp.size else None,
        closed_loop=bool(len(raw_vi) > 2 and raw_vi[0] == raw_vi[-1] and raw_vi[0] >= 0),
        n_invalid=n_bad,
        parameters=params,
        interior_scaled=scaled,
    )


def _curve(path: Path, i: int, r: dict, base: int) -> FeatureCurve:
    c = _common_curve(path, i, r, base)
    t = c["type"]
    a = (path, "curves", i, t, r)
    if t == "Line":
        return AbcLine(**c, location=_vec(*a, "location"), direction=_vec(*a, "direction"))
    if t == "Circle":
        return AbcCircle(
            **c,
            location=_vec(*a, "location"),
            z_axis=_vec(*a, "z_axis"),
            radius=_num(*a, "radius"),
            x_axis=_vec(*a, "x_axis"),
            y_axis=_vec(*a, "y_axis"),
        )
    if t == "Ellipse":
        rx = _num(*a, "x_radius") if "x_radius" in r else _num(*a, "maj_radius")
        ry = _num(*a, "y_radius") if "y_radius" in r else _num(*a, "min_radius")
        return AbcEllipse(
            **c,
            focus1=_vec(*a, "focus1"),
            focus2=_vec(*a, "focus2"),
            x_axis=_vec(*a, "x_axis"),
            y_axis=_vec(*a, "y_axis"),
            z_axis=_vec(*a, "z_axis"),
            x_radius=rx,
            y_radius=ry,
            location=_vec(*a, "location"),
        )
    if t == "BSpline":
        return AbcBSplineCurve(
            **c,
            rational=_bool(*a, "rational"),
            closed=_bool(*a, "closed"),
            continuity=_int(*a, "continuity"),
            degree=_int(*a, "degree"),
            poles=_array(*a, "poles", 2, 3),
            knots=_array(*a, "knots", 1),
            weights=_array(*a, "weights", 1),
        )
    return AbcOtherCurve(**c)


def _surface(path: Path, i: int, r: dict, base: int) -> FeatureSurface:
    t = str(r.get("type"))
    a = (path, "surfaces", i, t, r)
    vi, keep, n_bad = _indices(*a[:-1], r, base)
    vp = _array(*a, "vert_parameters", 2, 2)
    vp = np.zeros((0, 2)) if vp is None else vp
    if vp.shape[0] != keep.shape[0]:
        raise _fail(
            path,
            "surfaces",
            i,
            t,
            f"{keep.shape[0]} vert_indices but {vp.shape[0]} vert_parameters",
        )
    fi, _, f_bad = _indices(*a[:-1], r, 0, "face_indices")
    if f_bad:
        raise _fail(path, "surfaces", i, t, "'face_indices' holds -1")
    c = dict(
        type=t, index=i, vert_indices=vi, vert_parameters=vp[keep], face_indices=fi, n_invalid=n_bad
    )
    axes = dict(
        location=_vec(*a, "location"),
        x_axis=_vec(*a, "x_axis"),
        y_axis=_vec(*a, "y_axis"),
        z_axis=_vec(*a, "z_axis"),
    )
    if t == "Plane":
        return AbcPlane(**c, **axes, coefficients=_array(*a, "coefficients", 1))
    if t in ("Cylinder", "Sphere"):
        cls = AbcCylinder if t == "Cylinder" else AbcSphere
        return cls(
            **c, **axes, coefficients=_array(*a, "coefficients", 1), radius=_num(*a, "radius")
        )
    if t == "Cone":
        return AbcCone(
            **c,
            **axes,
            coefficients=_array(*a, "coefficients", 1),
            radius=_num(*a, "radius"),
            angle=_num(*a, "angle"),
            apex=_vec(*a, "apex"),
        )
    if t == "Torus":
        return AbcTorus(
            **c, **axes, max_radius=_num(*a, "max_radius"), min_radius=_num(*a, "min_radius")
        )
    if t in ("Revolution", "Extrusion"):
        sub = r.get("curve")
        curve = None
        if isinstance(sub, dict) and "type" in sub:
            sub = dict(sub)
            sub.setdefault("vert_indices", [])
            sub.setdefault("vert_parameters", [])
            curve = _curve(path, i, sub, base)
        if t == "Revolution":
            return AbcRevolution(**c, location=axes["location"], z_axis=axes["z_axis"], curve=curve)
        return AbcExtrusion(**c, direction=_vec(*a, "direction"), curve=curve)
    if t == "BSpline":
        return AbcBSplineSurface(
            **c,
            u_rational=_bool(*a, "u_rational"),
            v_rational=_bool(*a, "v_rational"),
            u_closed=_bool(*a, "u_closed"),
            v_closed=_bool(*a, "v_closed"),
            continuity=_int(*a, "continuity"),
            u_degree=_int(*a, "u_degree"),
            v_degree=_int(*a, "v_degree"),
            poles=_array(*a, "poles", 3, 3),
            u_knots=_array(*a, "u_knots", 1),
            v_knots=_array(*a, "v_knots", 1),
            weights=_array(*a, "weights", 2),
        )
    return AbcOtherSurface(**c)


# --------------------------------------------------------------------------- curves


def _unscale_interior(vp: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, bool]:
    """(corrected kept parameters, whether interior values were scaled) for a curve's
    file parameters ``vp`` (K,) and its valid-index mask ``keep`` (K,)."""
    if vp.size < 3:
        return vp[keep], False
    lo, hi = min(vp[0], vp[-1]), max(vp[0], vp[-1])
    tol = ABC_PARAMETER_RANGE_TOLERANCE * max(hi - lo, 1.0)
    inner = vp[1:-1]
    raw_in = bool(np.all((inner >= lo - tol) & (inner <= hi + tol)))
    scaled = inner / ABC_INTERIOR_PARAMETER_SCALE
    if raw_in or not np.all((scaled >= lo - tol) & (scaled <= hi + tol)):
        return vp[keep], False
    out = vp.copy()
    out[1:-1] = scaled
    return out[keep], True


def _need(c: FeatureCurve, **fields) -> None:
    missing = [k for k, v in fields.items() if v is None]
    if missing:
        raise NerveInputError(
            None,
            f"curve {c.index} ({c.type}) lacks {', '.join(missing)}; cannot build its geometry",
        )


def _plane_normal(c: FeatureCurve, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    n = np.cross(x, y)
    ln = np.linalg.norm(n)
    if ln < 1e-12:
        raise NerveInputError(
            None,
            f"curve {c.index} ({c.type}): x_axis and y_axis are "
            "parallel; cannot build its geometry",
        )
    return n / ln


def _angle_range(c: FeatureCurve) -> tuple[float, float]:
    """[t0, t1] of a circle or ellipse: the file's end parameters; full when closed."""
    if c.t_range is None:
        return 0.0, TWO_PI
    t0, t1 = c.t_range
    if c.closed_loop or abs(abs(t1 - t0) - TWO_PI) <= ABC_FULL_CIRCLE_TOLERANCE:
        return t0, t0 + TWO_PI
    if t1 < t0:
        t1 += TWO_PI
    if not t1 > t0:
        raise NerveInputError(
            None, f"curve {c.index} ({c.type}): empty parameter range [{t0}, {t1}]"
        )
    return t0, t1


def feature_curve_to_value(c: FeatureCurve, *, trim: bool = True) -> Curve | None:
    """A feature curve as a :mod:`nerve_cad.values.curves` value (None for ``Other``).

    * Line: ``Line(l + t0 d, l + t1 d)`` with ``(t0, t1) = t_range`` (the file's end
      parameters), so the segment runs in the file's vertex order.
    * Circle / Ellipse: center, ``normal = x_axis x y_axis`` (so ``y_axis`` of the value
      equals the file's), range ``t_range``; a closed loop or a range of 2 pi is a full
      circle ``[t0, t0 + 2 pi]``; ``t1 < t0`` wraps by 2 pi.
    * BSpline: the file's knots (multiplicities written out), poles, weights when
      rational, ``periodic = closed``. With ``trim`` (default), when ``t_range`` lies
      inside the knots' range by more than ``ABC_PARAMETER_RANGE_TOLERANCE`` of its width
      (00000002 splits one closed spline into two curves over halves of its knots), the
      spline is cut to ``t_range`` by knot insertion (same parametrisation, same points);
      ``trim=False`` keeps the knots' whole range.

    Raises:
        NerveInputError: a needed field is missing or the geometry is degenerate.
    """
    if isinstance(c, AbcLine):
        _need(c, location=c.location, direction=c.direction, vert_parameters=c.t_range)
        t0, t1 = c.t_range
        return Line(c.location + t0 * c.direction, c.location + t1 * c.direction)
    if isinstance(c, AbcCircle):
        _need(c, location=c.location, radius=c.radius, x_axis=c.x_axis, y_axis=c.y_axis)
        t0, t1 = _angle_range(c)
        return _checked(
            c, Circle, c.location, _plane_normal(c, c.x_axis, c.y_axis), c.x_axis, c.radius, t0, t1
        )
    if isinstance(c, AbcEllipse):
        _need(
            c,
            center=c.center,
            x_radius=c.x_radius,
            y_radius=c.y_radius,
            x_axis=c.x_axis,
            y_axis=c.y_axis,
        )
        t0, t1 = _angle_range(c)
        return _checked(
            c,
            Ellipse,
            c.center,
            _plane_normal(c, c.x_axis, c.y_axis),
            c.x_axis,
            c.x_radius,
            c.y_radius,
            t0,
            t1,
        )
    if isinstance(c, AbcBSplineCurve):
        _need(c, poles=c.poles, knots=c.knots, degree=c.degree)
        w = c.weights if c.rational else None
        value = _checked(c, BSpline, c.knots, c.poles, c.degree, w, bool(c.closed))
        if trim and c.t_range is not None:
            lo, hi = max(min(c.t_range), value.t0), min(max(c.t_range), value.t1)
            tol = ABC_PARAMETER_RANGE_TOLERANCE * (value.t1 - value.t0)
            if hi > lo and (lo > value.t0 + tol or hi < value.t1 - tol):
                value = _checked(c, _trim_bspline, value, lo, hi)
        return value
    return None


def _insert_knot(knots: np.ndarray, ctrl: np.ndarray, p: int, u: float):
    """Boehm knot insertion of ``u`` (knots[p] < u < knots[-p-1]) into a spline with
    control points ``ctrl`` (n, d) (homogeneous for rational curves)."""
    k = int(np.searchsorted(knots, u, side="right")) - 1  # knots[k] <= u < knots[k+1]
    n = ctrl.shape[0]
    new = np.empty((n + 1, ctrl.shape[1]))
    new[: k - p + 1] = ctrl[: k - p + 1]
    new[k + 1 :] = ctrl[k:]
    for i in range(k - p + 1, k + 1):
        a = (u - knots[i]) / (knots[i + p] - knots[i])
        new[i] = (1.0 - a) * ctrl[i - 1] + a * ctrl[i]
    return np.insert(knots, k + 1, u), new


def _trim_bspline(b: BSpline, lo: float, hi: float) -> BSpline:
    """``b`` restricted to [lo, hi] (inside its range): knots lo and hi raised to
    multiplicity degree + 1, then the control points between them kept."""
    p = b.degree
    knots = b.knots.copy()
    if b.weights is None:
        ctrl = b.control_points.copy()
    else:
        ctrl = np.hstack([b.control_points * b.weights[:, None], b.weights[:, None]])
    cut = [b.t0 < u < b.t1 for u in (lo, hi)]
    for u, c in zip((lo, hi), cut, strict=True):
        if c:
            have = int(np.sum(knots == u))
            for _ in range(max(p + 1 - have, 0)):
                knots, ctrl = _insert_knot(knots, ctrl, p, u)
    # an uncut end keeps its knots as they are (periodic splines are not clamped there)
    a = int(np.searchsorted(knots, lo, side="left")) if cut[0] else 0
    z = int(np.searchsorted(knots, hi, side="right")) if cut[1] else knots.shape[0]
    sub = knots[a:z]
    m = sub.shape[0] - p - 1
    part = ctrl[a : a + m]
    if b.weights is None:
        return BSpline(sub, part, p)
    return BSpline(sub, part[:, :3] / part[:, 3:4], p, part[:, 3])


def curve_value_parameters(c: FeatureCurve, value: Curve | None = None) -> np.ndarray:
    """(K,) float64 parameters, in ``value``'s own parametrisation, of the vertices
    ``c.vert_indices`` (``value`` defaults to ``c.to_curve()``).

    Line values run over [0, 1], so the file's ``t`` maps to ``(t - t0) / (t1 - t0)``;
    circle and ellipse parameters below the value's ``t0`` are shifted by 2 pi; B-spline
    parameters are the file's (corrected) ones.

    Raises:
        NerveInputError: as :func:`feature_curve_to_value`; ``ValueError`` for ``Other``.
    """
    value = feature_curve_to_value(c) if value is None else value
    if value is None:
        raise ValueError(f"curve {c.index} ({c.type}) has no geometry")
    t = c.parameters
    if isinstance(value, Line):
        t0, t1 = c.t_range
        return (t - t0) / (t1 - t0) if t1 != t0 else np.zeros_like(t)
    if isinstance(value, (Circle, Ellipse)):
        tol = ABC_FULL_CIRCLE_TOLERANCE
        return np.where(t < value.t0 - tol, t + TWO_PI, t)
    return t.copy()


def _checked(c: FeatureCurve, cls, *args):
    try:
        return cls(*args)
    except ValueError as err:
        raise NerveInputError(None, f"curve {c.index} ({c.type}): {err}") from err


# --------------------------------------------------------------------------- naming

_NAME = re.compile(
    r"^(?P<id>\d{8})_(?P<hash>[0-9a-fA-F]{24})_(?P<kind>step|features|trimesh|stats|metadata|"
    r"featurescript)_(?P<index>\d{3})\.(?P<ext>step|yml|obj)$"
)


@dataclass(frozen=True)
class AbcName:
    """The parts of an ABC file name."""

    model_id: str
    onshape_hash: str
    kind: str
    index: str


@dataclass(frozen=True)
class AbcModel:
    """The files of one ABC model part found in a folder.

    Attributes:
        model_id: the 8-digit model id ("00000050").
        onshape_hash: the 24-hex Onshape id.
        index: the 3-digit part index of the file names ("000").
        files: kind ("step", "features", "trimesh", "stats", ...) -> Path.
        duplicates: further files of an already present kind (e.g. the same file in
            two sub-folders), sorted; ``files`` holds the shallowest one.
    """

    model_id: str
    onshape_hash: str
    index: str
    files: dict[str, Path] = field(default_factory=dict)
    duplicates: tuple[Path, ...] = ()


def parse_abc_name(path: str | os.PathLike) -> AbcName | None:
    """``(model_id, onshape_hash, kind, index)`` of an ABC file name, or None.

    The extension must be the kind's (step -> .step, trimesh -> .obj, others -> .yml).
    """
    m = _NAME.match(Path(path).name)
    if m is None or ABC_KINDS[m["kind"]] != m["ext"]:
        return None
    return AbcName(m["id"], m["hash"].lower(), m["kind"], m["index"])


def find_abc_models(folder: str | os.PathLike) -> list[AbcModel]:
    """All ABC models under ``folder`` (searched recursively), sorted by id and index.

    Files are grouped by (id, hash, index); any combination of kinds may be present.

    Raises:
        NerveInputError: ``folder`` is missing or not a folder.
    """
    root = Path(folder)
    if not root.is_dir():
        raise NerveInputError(root, "no such folder; give the folder holding ABC files")
    found: dict[tuple[str, str, str], dict] = {}
    paths = sorted(root.rglob("*"), key=lambda q: (len(q.relative_to(root).parts), str(q)))
    for q in paths:
        name = parse_abc_name(q)
        if name is None or not q.is_file():
            continue
        slot = found.setdefault(
            (name.model_id, name.onshape_hash, name.index), {"files": {}, "dups": []}
        )
        if name.kind in slot["files"]:
            slot["dups"].append(q)
        else:
            slot["files"][name.kind] = q
    return [
        AbcModel(k[0], k[1], k[2], v["files"], tuple(sorted(v["dups"])))
        for k, v in sorted(found.items())
    ]


# --------------------------------------------------------------------------- OBJ


def load_obj(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of an ABC trimesh OBJ, in the file's vertex order.

    Returns:
        vertices (V, 3) float64 and faces (F, 3) int64 (0-based); the YAML's vertex
        indices index ``vertices``.

    Raises:
        NerveInputError: missing file, a folder, or no triangles could be read.
    """
    import trimesh

    p = Path(path)
    if not p.exists():
        raise NerveInputError(p, "no such file; check the path to the trimesh .obj")
    if p.is_dir():
        raise NerveInputError(p, "is a folder; give the trimesh .obj file itself")
    try:
        mesh = trimesh.load(p, file_type="obj", process=False, maintain_order=True, force="mesh")
    except Exception as err:  # trimesh raises many types on bad input
        raise NerveInputError(
            p,
            f"not a readable OBJ mesh ({type(err).__name__}: {err}); "
            "give an ABC *_trimesh_*.obj file",
        ) from err
    v = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64)
    f = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64)
    if v.shape[0] == 0 or f.shape[0] == 0:
        raise NerveInputError(
            p,
            f"no triangles read ({v.shape[0]} vertices, {f.shape[0]} "
            "faces); give an ABC *_trimesh_*.obj file",
        )
    return v.reshape(-1, 3), f.reshape(-1, 3)


def _max(a: np.ndarray) -> int:
    return int(a.max()) if a.size else -1


def _scoped(features: Features, scope: str):
    if scope == "all":
        return (*features.curves, *features.surfaces)
    if scope == "curves":
        return features.curves
    if scope == "surfaces":
        return features.surfaces
    raise ValueError(f"scope must be 'all', 'curves' or 'surfaces', got {scope!r}")


def check_indices(
    features: Features,
    n_vertices: int,
    path: str | os.PathLike,
    *,
    n_faces: int | None = None,
    scope: str = "all",
) -> None:
    """Check that the features' indices fit the mesh read from ``path``.

    Args:
        features: loaded features (0-based indices).
        n_vertices: vertex count of the OBJ at ``path``.
        path: the OBJ file (named in the error).
        n_faces: face count of the OBJ; when given, surface ``face_indices`` are checked.
        scope: ``"all"``, ``"curves"`` (only curve vertex indices; enough for feature
            curves) or ``"surfaces"``.

    Raises:
        NerveInputError: an index is >= the count; names both files and the first record.
    """
    for r in _scoped(features, scope):
        kind = "curve" if isinstance(r, FeatureCurve) else "surface"
        if _max(r.vert_indices) >= n_vertices:
            raise NerveInputError(
                features.path,
                f"{kind} {r.index} ({r.type}) names vertex {_max(r.vert_indices)} (0-based) "
                f"but {Path(path)} has {n_vertices} vertices; use the trimesh .obj of the same "
                "model id and index",
            )
        if n_faces is not None and kind == "surface" and _max(r.face_indices) >= n_faces:
            raise NerveInputError(
                features.path,
                f"surface {r.index} ({r.type}) names face {_max(r.face_indices)} but "
                f"{Path(path)} has {n_faces} faces; use the trimesh .obj of the same model id "
                "and index",
            )


# --------------------------------------------------------------------------- summary


def summarize_features(features: Features) -> dict:
    """``{"kind": "abc-features", "curves": {TYPE: n}, "sharp": {TYPE: n},
    "surfaces": {TYPE: n}}`` with ABC type names; ``sharp`` has the same keys as
    ``curves`` (0 where no curve of the type is sharp)."""
    curves = Counter(c.type for c in features.curves)
    sharp = Counter(c.type for c in features.curves if c.sharp)
    surfaces = Counter(s.type for s in features.surfaces)
    return {
        "kind": "abc-features",
        "curves": dict(sorted(curves.items())),
        "sharp": {k: sharp.get(k, 0) for k in sorted(curves)},
        "surfaces": dict(sorted(surfaces.items())),
    }

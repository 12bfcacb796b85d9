"""Reading an ABC features YAML file into the typed records of ``converters.abc.records``.

:func:`load_features` uses libyaml's C loader (PyYAML's pure-Python loader is about 4x
slower, 7 s of CPU on 00000026's 3.4 MB file, see docs/benchmarks.md); the field parsers
check every field a record type needs and name the record in their error.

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
from pathlib import Path
from typing import Any

import numpy as np

from nerve_cad.constants import ABC_INTERIOR_PARAMETER_SCALE, ABC_PARAMETER_RANGE_TOLERANCE
from nerve_cad.errors import NerveInputError, first_line

from .records import (
    AbcBSplineCurve,
    AbcBSplineSurface,
    AbcCircle,
    AbcCone,
    AbcCylinder,
    AbcEllipse,
    AbcExtrusion,
    AbcLine,
    AbcOtherCurve,
    AbcOtherSurface,
    AbcPlane,
    AbcRevolution,
    AbcSphere,
    AbcTorus,
    FeatureCurve,
    Features,
    FeatureSurface,
)

__all__ = ["load_features", "detect_index_base"]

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

"""ABC dataset files: features YAML, trimesh OBJ and the ABC file naming.

The public face of the ABC reader: callers write ``from converters.abc import load as abc``
and ``abc.load_features(...)``; the code lives in one module per concern (docs/design.md,
"Public faces"):

* ``records``: typed, frozen records for every curve and surface type of the ABC features
  YAML (ABC supplementary, Sec. 2.3): curves ``Line``, ``Circle``, ``Ellipse``, ``BSpline``,
  ``Other``; surfaces ``Plane``, ``Cylinder``, ``Cone``, ``Sphere``, ``Torus``,
  ``Revolution``, ``Extrusion``, ``BSpline``, ``Other``; :func:`summarize_features`: counts
  by type for ``nerve-cad inspect --json``;
* ``yaml_read``: :func:`load_features` (libyaml's C loader; PyYAML's pure-Python loader is
  about 4x slower, 7 s of CPU on 00000026's 3.4 MB file, see docs/benchmarks.md) and the
  quirks of the real files it handles (index base, invalid indices, scaled interior
  parameters, closed circles);
* ``curves``: :func:`feature_curve_to_value`: a feature curve as a
  :mod:`nerve_cad.values.curves` value;
* ``files``: :func:`find_abc_models` / :func:`parse_abc_name`: ABC file names
  ``{8-digit id}_{24-hex}_{kind}_{3-digit index}.{ext}``; :func:`load_obj` and
  :func:`check_indices`: the trimesh OBJ, in the file's vertex order, and the check that the
  YAML's vertex indices fit it.
"""

from __future__ import annotations

from .curves import curve_value_parameters, feature_curve_to_value
from .files import (
    ABC_KINDS,
    AbcModel,
    AbcName,
    check_indices,
    find_abc_models,
    load_obj,
    parse_abc_name,
)
from .records import (
    CURVE_TYPES,
    SURFACE_TYPES,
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
    summarize_features,
)
from .yaml_read import detect_index_base, load_features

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

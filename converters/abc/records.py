"""The ABC features YAML as typed, frozen records (ABC supplementary, Sec. 2.3).

Curves ``Line``, ``Circle``, ``Ellipse``, ``BSpline``, ``Other``; surfaces ``Plane``,
``Cylinder``, ``Cone``, ``Sphere``, ``Torus``, ``Revolution``, ``Extrusion``, ``BSpline``,
``Other``; :class:`Features`, one loaded file; :func:`summarize_features`, counts by type for
``nerve-cad inspect --json``. The reader is ``converters.abc.yaml_read``; the public face of
the ABC reader is ``converters.abc.load``.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nerve_cad.values.curves import Curve

__all__ = [
    "CURVE_TYPES",
    "SURFACE_TYPES",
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
        from .curves import feature_curve_to_value  # curves imports this module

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

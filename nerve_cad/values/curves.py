"""Curve values: lines, circles (full or arc), ellipses (full or arc) and B-splines.

Plain numpy value types with vectorised evaluation, length and uniform arc-length
sampling. No CAD kernel types here: converters turn these into OCC edges and back.

Every curve has a parameter range ``[t0, t1]`` and ``evaluate(t)`` taking an array of
parameters of shape ``(K,)`` and returning points of shape ``(K, 3)`` (float64).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "Line",
    "Circle",
    "Ellipse",
    "BSpline",
    "Curve",
    "curve_type_name",
    "arc_length_parameters",
    "cross3",
    "transform_curve",
]

TWO_PI = 2.0 * np.pi
# Dense evaluation used to measure arc length of curves without a closed form.
_DENSE_SAMPLES = 2049


def _vec3(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not all(map(math.isfinite, a.tolist())):
        raise ValueError(f"{name} must be 3 finite numbers, got {x!r}")
    return a


def _unit(x, name: str) -> list[float]:
    """``x`` scaled to length 1, as three Python floats (a frame's vectors are checked and
    normalised once per curve, on the fitting path: float arithmetic, not numpy calls)."""
    a0, a1, a2 = _vec3(x, name).tolist()
    n = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    if n < 1e-12:
        raise ValueError(f"{name} must be non-zero, got {x!r}")
    return [a0 / n, a1 / n, a2 / n]


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The cross product of two 3-vectors, as ``np.cross`` computes it (same products and
    differences) without its axis handling, which costs ~20 us a call on the fitting path."""
    a0, a1, a2 = np.asarray(a, dtype=np.float64).tolist()
    b0, b1, b2 = np.asarray(b, dtype=np.float64).tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _orthonormal_x(normal, x_axis) -> list[float]:
    """``x_axis`` made orthogonal to the unit ``normal`` (Gram-Schmidt) and unit length
    (both three floats)."""
    n0, n1, n2 = normal
    x0, x1, x2 = x_axis
    d = x0 * n0 + x1 * n1 + x2 * n2
    x0, x1, x2 = x0 - d * n0, x1 - d * n1, x2 - d * n2
    n = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if n < 1e-9:
        raise ValueError("x_axis is parallel to the normal")
    return [x0 / n, x1 / n, x2 / n]


def _init_planar(curve) -> None:
    """Check and normalise the frame and parameter range shared by Circle and Ellipse."""
    normal = _unit(curve.normal, "normal")
    x = _orthonormal_x(normal, _unit(curve.x_axis, "x_axis"))
    object.__setattr__(curve, "center", _vec3(curve.center, "center"))
    object.__setattr__(curve, "normal", np.array(normal))
    object.__setattr__(curve, "x_axis", np.array(x))
    if not curve.t1 > curve.t0:
        raise ValueError(f"empty parameter range [{curve.t0}, {curve.t1}]")
    object.__setattr__(curve, "t0", float(curve.t0))
    object.__setattr__(curve, "t1", float(curve.t1))


class _CurveBase:
    t0: float
    t1: float

    def evaluate(self, t) -> np.ndarray:  # pragma: no cover - overridden
        raise NotImplementedError

    @property
    def start(self) -> np.ndarray:
        return self.evaluate(np.array([self.t0]))[0]

    @property
    def end(self) -> np.ndarray:
        return self.evaluate(np.array([self.t1]))[0]

    @property
    def is_closed(self) -> bool:
        scale = max(self.length(), 1e-12)
        return bool(np.linalg.norm(self.start - self.end) <= 1e-7 * max(scale, 1.0))

    def _dense(self, n: int = _DENSE_SAMPLES) -> tuple[np.ndarray, np.ndarray]:
        t = np.linspace(self.t0, self.t1, n)
        return t, self.evaluate(t)

    def length(self) -> float:
        _, p = self._dense()
        return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())

    def sample(self, step: float, *, min_points: int = 2) -> np.ndarray:
        """Points spaced uniformly by arc length, end points included.

        Args:
            step: the largest allowed arc length between consecutive points (> 0).
            min_points: at least this many points are returned.

        Returns:
            (K, 3) float64 array; consecutive points are ``length / (K - 1)`` apart
            along the curve, with ``length / (K - 1) <= step``.
        """
        return self.evaluate(self.sample_parameters(step, min_points=min_points))

    def sample_parameters(self, step: float, *, min_points: int = 2) -> np.ndarray:
        if not step > 0:
            raise ValueError(f"step must be > 0, got {step}")
        t, p = self._dense()
        return arc_length_parameters(t, p, step, min_points=min_points)


class _Planar(_CurveBase):
    """What Circle and Ellipse share: a frame (center, normal, x_axis) and an angle range."""

    center: np.ndarray
    normal: np.ndarray
    x_axis: np.ndarray

    @property
    def y_axis(self) -> np.ndarray:
        return cross3(self.normal, self.x_axis)

    @property
    def is_full(self) -> bool:
        return bool(self.t1 - self.t0 >= TWO_PI - 1e-9)

    @property
    def is_closed(self) -> bool:
        return self.is_full


def arc_length_parameters(
    t: np.ndarray, p: np.ndarray, step: float, *, min_points: int = 2
) -> np.ndarray:
    """Parameters uniformly spaced in arc length, from a dense evaluation (t (K,), p (K,3))."""
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = s[-1]
    n = max(int(np.ceil(total / step)) + 1, min_points)
    if total <= 0:
        return np.linspace(t[0], t[-1], n)
    targets = np.linspace(0.0, total, n)
    return np.interp(targets, s, t)


@dataclass(frozen=True, eq=False)
class Line(_CurveBase):
    """Line segment ``c(t) = start + t (end - start)``, ``t`` in [0, 1]."""

    start_point: np.ndarray
    end_point: np.ndarray
    t0: float = field(default=0.0, init=False)
    t1: float = field(default=1.0, init=False)

    def __post_init__(self):
        object.__setattr__(self, "start_point", _vec3(self.start_point, "start_point"))
        object.__setattr__(self, "end_point", _vec3(self.end_point, "end_point"))

    def evaluate(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64).reshape(-1, 1)
        return self.start_point + t * (self.end_point - self.start_point)

    def length(self) -> float:
        return float(np.linalg.norm(self.end_point - self.start_point))

    @property
    def is_closed(self) -> bool:
        return False

    def sample_parameters(self, step: float, *, min_points: int = 2) -> np.ndarray:
        if not step > 0:
            raise ValueError(f"step must be > 0, got {step}")
        n = max(int(np.ceil(self.length() / step)) + 1, min_points)
        return np.linspace(0.0, 1.0, n)


@dataclass(frozen=True, eq=False)
class Circle(_Planar):
    """Circle or arc ``c(t) = center + r cos(t) x + r sin(t) y``, ``y = normal x x``.

    A full circle has ``t1 - t0 == 2 pi``; anything shorter is an arc.
    """

    center: np.ndarray
    normal: np.ndarray
    x_axis: np.ndarray
    radius: float
    t0: float = 0.0
    t1: float = TWO_PI

    def __post_init__(self):
        _init_planar(self)
        radius = float(self.radius)
        if not (math.isfinite(radius) and radius > 0):
            raise ValueError(f"radius must be > 0, got {self.radius}")
        object.__setattr__(self, "radius", radius)

    def evaluate(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64).reshape(-1, 1)
        return self.center + self.radius * (
            np.cos(t) * self.x_axis + np.sin(t) * self.y_axis
        )

    def length(self) -> float:
        return float(self.radius * (self.t1 - self.t0))

    def sample_parameters(self, step: float, *, min_points: int = 2) -> np.ndarray:
        if not step > 0:
            raise ValueError(f"step must be > 0, got {step}")
        n = max(int(np.ceil(self.length() / step)) + 1, min_points)
        return np.linspace(self.t0, self.t1, n)


@dataclass(frozen=True, eq=False)
class Ellipse(_Planar):
    """Ellipse or elliptic arc ``c(t) = center + a cos(t) x + b sin(t) y``, ``a >= b``."""

    center: np.ndarray
    normal: np.ndarray
    x_axis: np.ndarray
    major_radius: float
    minor_radius: float
    t0: float = 0.0
    t1: float = TWO_PI

    def __post_init__(self):
        _init_planar(self)
        a, b = float(self.major_radius), float(self.minor_radius)
        if not (np.isfinite(a) and np.isfinite(b) and a > 0 and b > 0):
            raise ValueError(f"radii must be > 0, got {a}, {b}")
        object.__setattr__(self, "major_radius", a)
        object.__setattr__(self, "minor_radius", b)

    def evaluate(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64).reshape(-1, 1)
        return (
            self.center
            + self.major_radius * np.cos(t) * self.x_axis
            + self.minor_radius * np.sin(t) * self.y_axis
        )


@dataclass(frozen=True, eq=False)
class BSpline(_CurveBase):
    """B-spline (optionally rational) curve.

    Attributes:
        knots: (n + degree + 1,) full, non-decreasing knot vector (scipy convention:
            multiplicities written out).
        control_points: (n, 3) control points.
        degree: polynomial degree p >= 1.
        weights: (n,) positive weights for a rational curve, or None.
        periodic: True when the source described the curve as periodic; the knot
            vector given here is always the full (unwrapped) one, so evaluation does
            not depend on this flag.
    The parameter range is ``[knots[p], knots[n]]``.
    """

    knots: np.ndarray
    control_points: np.ndarray
    degree: int
    weights: np.ndarray | None = None
    periodic: bool = False
    t0: float = field(default=0.0, init=False)
    t1: float = field(default=1.0, init=False)

    def __post_init__(self):
        k = np.asarray(self.knots, dtype=np.float64).reshape(-1)
        c = np.asarray(self.control_points, dtype=np.float64)
        p = int(self.degree)
        if c.ndim != 2 or c.shape[1] != 3:
            raise ValueError(f"control_points must be (n, 3), got shape {c.shape}")
        n = c.shape[0]
        if p < 1:
            raise ValueError(f"degree must be >= 1, got {p}")
        if n < p + 1:
            raise ValueError(f"need at least degree + 1 = {p + 1} control points, got {n}")
        if k.shape[0] != n + p + 1:
            raise ValueError(
                f"knot vector must have n + degree + 1 = {n + p + 1} entries, got {k.shape[0]}"
            )
        if np.any(np.diff(k) < 0) or not np.all(np.isfinite(k)) or not np.all(np.isfinite(c)):
            raise ValueError("knots must be finite and non-decreasing; control points finite")
        if not k[n] > k[p]:
            raise ValueError("empty parameter range in knot vector")
        object.__setattr__(self, "knots", k)
        object.__setattr__(self, "control_points", c)
        object.__setattr__(self, "degree", p)
        if self.weights is not None:
            w = np.asarray(self.weights, dtype=np.float64).reshape(-1)
            if w.shape != (n,) or np.any(w <= 0):
                raise ValueError(f"weights must be {n} positive numbers")
            if np.allclose(w, w[0]):
                w = None
            object.__setattr__(self, "weights", w)
        object.__setattr__(self, "t0", float(k[p]))
        object.__setattr__(self, "t1", float(k[n]))
        object.__setattr__(self, "periodic", bool(self.periodic))

    @property
    def rational(self) -> bool:
        return self.weights is not None

    def _spline(self):
        from scipy.interpolate import BSpline as _SciBSpline

        if self.weights is None:
            coeffs = self.control_points
        else:
            coeffs = np.hstack([self.control_points * self.weights[:, None], self.weights[:, None]])
        return _SciBSpline(self.knots, coeffs, self.degree, extrapolate=False)

    def evaluate(self, t) -> np.ndarray:
        t = np.clip(np.asarray(t, dtype=np.float64).reshape(-1), self.t0, self.t1)
        v = self._spline()(t)
        if self.weights is not None:
            v = v[:, :3] / v[:, 3:4]
        return v

    def derivative(self, t, nu: int = 1) -> np.ndarray:
        """Derivative of order ``nu`` (non-rational curves only): (K, 3)."""
        if self.weights is not None:
            raise NotImplementedError("derivative of a rational B-spline")
        t = np.clip(np.asarray(t, dtype=np.float64).reshape(-1), self.t0, self.t1)
        return self._spline()(t, nu=nu)


Curve = Line | Circle | Ellipse | BSpline


def curve_type_name(curve: Curve) -> str:
    """The ABC type name of a curve value: Line, Circle, Ellipse or BSpline."""
    for cls in (Line, Circle, Ellipse, BSpline):
        if isinstance(curve, cls):
            return cls.__name__
    raise TypeError(f"not a curve value: {type(curve).__name__}")


def transform_curve(curve: Curve, scale: float, translation) -> Curve:
    """The curve under ``x -> scale * x + translation`` (uniform scale > 0)."""
    s = float(scale)
    tr = np.asarray(translation, dtype=np.float64).reshape(3)
    if isinstance(curve, Line):
        return Line(curve.start_point * s + tr, curve.end_point * s + tr)
    if isinstance(curve, Circle):
        return Circle(curve.center * s + tr, curve.normal, curve.x_axis, curve.radius * s,
                      curve.t0, curve.t1)
    if isinstance(curve, Ellipse):
        return Ellipse(curve.center * s + tr, curve.normal, curve.x_axis, curve.major_radius * s,
                       curve.minor_radius * s, curve.t0, curve.t1)
    if isinstance(curve, BSpline):
        return BSpline(curve.knots, curve.control_points * s + tr, curve.degree, curve.weights,
                       curve.periodic)
    raise TypeError(f"not a curve value: {type(curve).__name__}")

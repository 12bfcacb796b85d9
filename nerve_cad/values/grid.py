"""Values passed between stages: ``NerveGrid``, ``PWLGraph`` and ``CurveSet``.

Coordinates are in the normalised frame (``frame.Frame``) unless a name says otherwise.
The grid covers [-1, 1]^3 with ``r`` cubes per axis; cube ``(i, j, k)`` spans
``[-1 + i l, -1 + (i + 1) l]`` along x (and so on), with ``l = 2 / r``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..constants import MIN_RESOLUTION
from .curves import Curve, curve_type_name

__all__ = ["NerveGrid", "PWLGraph", "CurveSet", "cube_index", "cube_size", "curveset_from_frame"]


def cube_size(resolution: int) -> float:
    """Edge length ``l = 2 / r`` of a cube in the frame."""
    return 2.0 / int(resolution)


def cube_index(cubes, resolution: int):
    """Linear index ``(i r + j) r + k`` of (..., 3) integer cube indices (numpy or torch;
    pass int64 so that r^3 does not overflow); cubes sort by it as (i, j, k) do."""
    r = int(resolution)
    return (cubes[..., 0] * r + cubes[..., 1]) * r + cubes[..., 2]


@dataclass(frozen=True, eq=False)
class NerveGrid:
    """Sparse NerVE grid: occupied cubes with face flags and curve points.

    Attributes:
        resolution: r, cubes per axis (>= 8).
        cubes: (M, 3) int32 cube indices in [0, r).
        faces: (M, 3) bool; ``faces[m, a]`` says the curve passes from cube m into its
            neighbour at ``cubes[m] - e_a`` (the official NerVE convention).
        points: (M, 3) float32 curve point in cube-local coordinates, the cube centre at
            the origin and the cube spanning [-1, 1]^3.
    """

    resolution: int
    cubes: np.ndarray
    faces: np.ndarray
    points: np.ndarray

    def __post_init__(self):
        r = int(self.resolution)
        if r < MIN_RESOLUTION:
            raise ValueError(f"resolution must be >= {MIN_RESOLUTION}, got {r}")
        cubes = np.asarray(self.cubes, dtype=np.int32).reshape(-1, 3)
        faces = np.asarray(self.faces, dtype=bool).reshape(-1, 3)
        points = np.asarray(self.points, dtype=np.float32).reshape(-1, 3)
        if not (cubes.shape[0] == faces.shape[0] == points.shape[0]):
            raise ValueError(
                f"cubes, faces, points disagree in length: "
                f"{cubes.shape[0]}, {faces.shape[0]}, {points.shape[0]}"
            )
        if cubes.size and (cubes.min() < 0 or cubes.max() >= r):
            raise ValueError(f"cube indices outside [0, {r})")
        object.__setattr__(self, "resolution", r)
        object.__setattr__(self, "cubes", cubes)
        object.__setattr__(self, "faces", faces)
        object.__setattr__(self, "points", points)

    def __len__(self) -> int:
        return int(self.cubes.shape[0])

    @property
    def cube_size(self) -> float:
        return cube_size(self.resolution)

    def cube_centers(self) -> np.ndarray:
        """(M, 3) float64 cube centres in the frame."""
        return -1.0 + (self.cubes.astype(np.float64) + 0.5) * self.cube_size

    def global_points(self) -> np.ndarray:
        """(M, 3) float64 curve points in the frame."""
        return self.cube_centers() + self.points.astype(np.float64) * (self.cube_size / 2.0)

    def linear_index(self) -> np.ndarray:
        """(M,) int64 index ``(i r + j) r + k`` of each cube."""
        return cube_index(self.cubes.astype(np.int64), self.resolution)

    def to_arrays(self, prefix: str | None = None) -> dict[str, np.ndarray]:
        """Arrays for an .npz item: ``r{r}_cubes``, ``r{r}_faces``, ``r{r}_points``."""
        prefix = f"r{self.resolution}_" if prefix is None else prefix
        return {
            f"{prefix}cubes": self.cubes,
            f"{prefix}faces": self.faces,
            f"{prefix}points": self.points,
        }

    @classmethod
    def from_arrays(cls, arrays, resolution: int) -> NerveGrid:
        """Read the grid at ``resolution`` from a mapping with ``r{r}_*`` keys."""
        p = f"r{int(resolution)}_"
        missing = [k for k in ("cubes", "faces", "points") if p + k not in arrays]
        if missing:
            raise KeyError(f"no grid at resolution {resolution} (missing {p}{missing[0]})")
        return cls(int(resolution), arrays[p + "cubes"], arrays[p + "faces"], arrays[p + "points"])


@dataclass(frozen=True, eq=False)
class PWLGraph:
    """Piecewise-linear curves as an undirected graph.

    Attributes:
        vertices: (V, 3) float64 positions.
        edges: (E, 2) int64 vertex index pairs, each pair stored once with i < j.

    A graph is a value: its arrays are not changed in place (operations return new graphs),
    so what is derived from it (adjacency, traced paths) is computed once and kept in
    ``_memo`` (``refine``'s steps trace the same graph several times per round).
    """

    vertices: np.ndarray
    edges: np.ndarray
    _memo: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self):
        v = np.asarray(self.vertices, dtype=np.float64).reshape(-1, 3)
        e = np.asarray(self.edges, dtype=np.int64).reshape(-1, 2)
        if e.size:
            if e.min() < 0 or e.max() >= v.shape[0]:
                raise ValueError("edge indices outside the vertex range")
            e = np.sort(e, axis=1)
            e = e[e[:, 0] != e[:, 1]]
            n = max(v.shape[0], 1)
            key = e[:, 0] * n + e[:, 1]
            if not np.all(key[1:] > key[:-1]):  # else already sorted and unique (a subset)
                key = np.unique(key)  # np.unique(e, axis=0)'s rows, 10x faster
                e = np.stack([key // n, key % n], axis=1)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "edges", e)

    def degrees(self) -> np.ndarray:
        """(V,) int64 vertex degrees."""
        return np.bincount(self.edges.reshape(-1), minlength=self.vertices.shape[0])


@dataclass(frozen=True, eq=False)
class CurveSet:
    """Fitted curves and the junction points they share.

    Attributes:
        curves: the curve values (Line, Circle (full or arc), Ellipse, BSpline).
        junctions: (J, 3) float64 points where curves meet; a curve that ends at a
            junction has that exact point as its end point.
    """

    curves: tuple[Curve, ...] = ()
    junctions: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def __post_init__(self):
        object.__setattr__(self, "curves", tuple(self.curves))
        object.__setattr__(
            self, "junctions", np.asarray(self.junctions, dtype=np.float64).reshape(-1, 3)
        )

    def __len__(self) -> int:
        return len(self.curves)

    def counts(self) -> dict[str, int]:
        """Curves by kind: Line, Circle (full), Arc, Ellipse, BSpline."""
        out: dict[str, int] = {}
        for c in self.curves:
            name = curve_type_name(c)
            if name == "Circle" and not c.is_full:
                name = "Arc"
            out[name] = out.get(name, 0) + 1
        return out


def curveset_from_frame(curves: CurveSet, frame) -> CurveSet:
    """A frame-coordinate CurveSet mapped back to the input's own coordinates."""
    from .curves import transform_curve

    return CurveSet(
        tuple(transform_curve(c, frame.scale, frame.center) for c in curves.curves),
        frame.from_frame(curves.junctions) if len(curves.junctions) else curves.junctions,
    )

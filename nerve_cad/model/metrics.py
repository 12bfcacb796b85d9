"""Grid metrics of a predicted NerveGrid against the GT grid (the paper's R_o, P_o, C_e, D_p).

Definitions (both grids at the same resolution; a cube is matched by its index):

- ``recall`` R_o = |pred ∩ gt| / |gt| (occupancy recall);
- ``precision`` P_o = |pred ∩ gt| / |pred|;
- ``face_accuracy`` C_e = share of correctly predicted GT cubes (pred ∩ gt) whose three
  face flags all equal the GT's (cubes missed are already counted by R_o);
- ``point_distance`` D_p = mean Euclidean distance between predicted and GT curve points of
  the cubes in pred ∩ gt, in frame units (the frame maps the part's box into [-0.9, 0.9]^3;
  divide by ``l = 2 / r`` for cube edges).

An undefined ratio (empty denominator) is ``nan``. ``GridCounts`` adds up over a data set
(micro average: every cube counts once) and ``GridCounts.metrics()`` turns the sums into a
``GridMetrics``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..values.grid import NerveGrid

__all__ = ["GridMetrics", "GridCounts", "grid_counts", "grid_metrics"]


class GridMetrics(NamedTuple):
    """R_o, P_o, C_e, D_p and the counts they come from (see the module docstring)."""

    recall: float
    precision: float
    face_accuracy: float
    point_distance: float
    n_gt: int
    n_pred: int
    n_tp: int

    def to_json(self) -> dict:
        """The fields as a JSON-safe dict (nan -> None)."""
        return {
            k: (None if isinstance(v, float) and math.isnan(v) else v)
            for k, v in self._asdict().items()
        }


def _ratio(a: float, b: float) -> float:
    return float(a) / float(b) if b else float("nan")


class GridCounts(NamedTuple):
    """Sums behind GridMetrics; ``a + b`` adds two, ``GridCounts()`` is zero."""

    n_gt: int = 0
    n_pred: int = 0
    n_tp: int = 0
    n_faces_ok: int = 0
    distance_sum: float = 0.0

    def __add__(self, other):  # type: ignore[override]
        return GridCounts(*(a + b for a, b in zip(self, other, strict=True)))

    def metrics(self) -> GridMetrics:
        return GridMetrics(
            recall=_ratio(self.n_tp, self.n_gt),
            precision=_ratio(self.n_tp, self.n_pred),
            face_accuracy=_ratio(self.n_faces_ok, self.n_tp),
            point_distance=_ratio(self.distance_sum, self.n_tp),
            n_gt=int(self.n_gt),
            n_pred=int(self.n_pred),
            n_tp=int(self.n_tp),
        )


def grid_counts(pred: NerveGrid, gt: NerveGrid) -> GridCounts:
    """Counts of one prediction against its GT.

    Raises:
        ValueError: the grids' resolutions differ, or a grid repeats a cube.
    """
    if pred.resolution != gt.resolution:
        raise ValueError(f"resolutions differ: pred {pred.resolution}, gt {gt.resolution}")
    lp, lg = pred.linear_index(), gt.linear_index()
    if len(np.unique(lp)) != len(lp) or len(np.unique(lg)) != len(lg):
        raise ValueError("a grid lists the same cube twice")
    _, ip, ig = np.intersect1d(lp, lg, assume_unique=True, return_indices=True)
    faces_ok = int(np.all(pred.faces[ip] == gt.faces[ig], axis=1).sum())
    dist = np.linalg.norm(pred.global_points()[ip] - gt.global_points()[ig], axis=1)
    return GridCounts(len(lg), len(lp), len(ip), faces_ok, float(dist.sum()))


def grid_metrics(pred: NerveGrid, gt: NerveGrid) -> GridMetrics:
    """R_o, P_o, C_e, D_p of one prediction (see the module docstring)."""
    return grid_counts(pred, gt).metrics()

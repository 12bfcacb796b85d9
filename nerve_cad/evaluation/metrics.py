"""Distances between point samples of curves: Chamfer, Hausdorff, recall and precision.

Plain functions on ``(N, 3)`` float arrays (nearest neighbours by ``scipy.spatial.cKDTree``),
returning named tuples that keep both directions:

- :func:`chamfer_nerve`: the official NerVE evaluation's CD, the *sum* of the two mean
  *squared* nearest distances.
- :func:`chamfer_mean`: the mean of the two mean (unsquared) nearest distances.
- :func:`hausdorff_nerve`: the official NerVE evaluation's HD, the *mean* of the two directed
  maxima.
- :func:`hausdorff`: the true Hausdorff distance, the larger directed maximum.
- :func:`recall_precision`: the share of source samples within a tolerance of the output
  (recall), and of output samples within it of the source (precision).
- :func:`from_distances`: the four distances from one pair of neighbour searches.

``a_to_b`` is always the quantity over the points of ``a`` (each one's distance to the
nearest point of ``b``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = [
    "Directed",
    "RecallPrecision",
    "nearest_distances",
    "nearest",
    "nearest_both",
    "chamfer_nerve",
    "chamfer_mean",
    "hausdorff_nerve",
    "hausdorff",
    "recall_precision",
    "from_distances",
]


class Directed(NamedTuple):
    """A symmetric distance and its two directed parts."""

    value: float
    a_to_b: float
    b_to_a: float


class RecallPrecision(NamedTuple):
    """Shares in [0, 1] of samples within ``tolerance`` of the other set."""

    recall: float
    precision: float
    tolerance: float


def _points(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must be an (N, 3) array, got shape {a.shape}")
    if a.shape[0] == 0:
        raise ValueError(f"{name} has no points")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} has non-finite coordinates")
    return a


#: Up to this many point pairs the nearest distances are measured over all pairs (cheaper
#: than KD-trees for the short polylines the back end compares), else with KD-trees.
_BRUTE_FORCE_PAIRS = 20_000


def nearest_distances(a, b) -> np.ndarray:
    """Distance from each point of ``a`` (N, 3) to its nearest point of ``b`` (M, 3): (N,) float64.

    Raises:
        ValueError: an input is not a non-empty, finite (N, 3) array.
    """
    return nearest(a, b)[0]


def nearest(a, b) -> tuple[np.ndarray, np.ndarray]:
    """(:func:`nearest_distances` of ``a`` to ``b``, (N,) int64 index of each nearest point
    of ``b``)."""
    a, b = _points(a, "a"), _points(b, "b")
    if len(a) * len(b) <= _BRUTE_FORCE_PAIRS:
        sq = _pair_squares(a, b)
        j = sq.argmin(axis=1)
        return np.sqrt(sq[np.arange(len(a)), j]), j.astype(np.int64)
    from scipy.spatial import cKDTree

    d, j = cKDTree(b).query(a, k=1)
    return np.asarray(d, dtype=np.float64), np.asarray(j, dtype=np.int64)


def nearest_both(a, b) -> tuple[np.ndarray, np.ndarray]:
    """(:func:`nearest_distances` of a to b, of b to a), from one pass over the pairs where
    the sets are small."""
    a, b = _points(a, "a"), _points(b, "b")
    if len(a) * len(b) <= _BRUTE_FORCE_PAIRS:
        sq = _pair_squares(a, b)
        return np.sqrt(sq.min(axis=1)), np.sqrt(sq.min(axis=0))
    return nearest_distances(a, b), nearest_distances(b, a)


def _pair_squares(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Squared distances of all pairs, summed axis by axis as the KD-tree's (the same
    bits: a distance at a tolerance stays on its side of it)."""
    diff = a[:, None, :] - b[None, :, :]
    return (diff * diff).sum(axis=-1)


def from_distances(dab: np.ndarray, dba: np.ndarray) -> dict[str, Directed]:
    """The four distances (``cd_nerve``, ``cd_mean``, ``hd_nerve``, ``hd``) from the two
    directed nearest-distance arrays (:func:`nearest_distances` each way), so that a caller
    wanting several searches the trees once."""
    sq = float(np.mean(dab**2)), float(np.mean(dba**2))
    mean = float(np.mean(dab)), float(np.mean(dba))
    top = float(np.max(dab)), float(np.max(dba))
    return {"cd_nerve": Directed(sq[0] + sq[1], *sq),
            "cd_mean": Directed((mean[0] + mean[1]) / 2.0, *mean),
            "hd_nerve": Directed((top[0] + top[1]) / 2.0, *top),
            "hd": Directed(max(top), *top)}


def chamfer_nerve(a, b) -> Directed:
    """NerVE's Chamfer distance: ``mean(d_ab ** 2) + mean(d_ba ** 2)`` (squared units).

    Args:
        a: (N, 3) points; b: (M, 3) points.

    Raises:
        ValueError: an input is not a non-empty, finite (N, 3) array.
    """
    return from_distances(*nearest_both(a, b))["cd_nerve"]


def chamfer_mean(a, b) -> Directed:
    """Mean Chamfer distance: ``(mean(d_ab) + mean(d_ba)) / 2`` (length units).

    Raises:
        ValueError: an input is not a non-empty, finite (N, 3) array.
    """
    return from_distances(*nearest_both(a, b))["cd_mean"]


def hausdorff_nerve(a, b) -> Directed:
    """NerVE's Hausdorff distance: ``(max(d_ab) + max(d_ba)) / 2``.

    Raises:
        ValueError: an input is not a non-empty, finite (N, 3) array.
    """
    return from_distances(*nearest_both(a, b))["hd_nerve"]


def hausdorff(a, b) -> Directed:
    """The Hausdorff distance ``max(max(d_ab), max(d_ba))``.

    Raises:
        ValueError: an input is not a non-empty, finite (N, 3) array.
    """
    return from_distances(*nearest_both(a, b))["hd"]


def recall_precision(source, output, *, tolerance: float) -> RecallPrecision:
    """Recall: share of ``source`` samples within ``tolerance`` of ``output``; precision: reverse.

    Args:
        source: (N, 3) samples of the reference curves.
        output: (M, 3) samples of the produced curves.
        tolerance: distance (inclusive) under which a sample counts as found (> 0).

    Raises:
        ValueError: an input is not a non-empty, finite (N, 3) array, or tolerance <= 0.
    """
    if not (np.isfinite(tolerance) and tolerance > 0):
        raise ValueError(f"tolerance must be > 0, got {tolerance}")
    d_src, d_out = nearest_both(source, output)
    return RecallPrecision(
        float(np.mean(d_src <= tolerance)), float(np.mean(d_out <= tolerance)), float(tolerance)
    )

"""Scan preparation for extraction: validation, outlier removal, subsampling, the frame.

Works on plain (N, 3) float arrays in the scan's own units; the result carries the Frame
that maps the cleaned cloud's bounding box into [-0.9, 0.9]^3 and back.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..constants import DEFAULT_POINTS
from ..errors import NerveInputError
from ..values.frame import Frame

__all__ = ["CleanedCloud", "PreparedScan", "clean_scan", "frame_scan", "prepare_scan"]

#: A point is an outlier when its mean distance to its ``OUTLIER_K`` neighbours exceeds the
#: median of that distance by this many median absolute deviations (and by a factor of 3).
OUTLIER_MADS = 12.0
#: The neighbours of the outlier statistic, whatever k the network reads.
OUTLIER_K = 8
#: Clouds whose smallest PCA extent is below this fraction of the largest are flat.
FLAT_RATIO = 1e-4
#: Smallest largest extent of a scan, in its units: 1000 times OpenCascade's confusion
#: tolerance (1e-7), so that a 64^3 cube (1/32 of the half extent) is still far above it.
MIN_SCAN_EXTENT = 1e-4


@dataclass(frozen=True, eq=False)
class PreparedScan:
    """A cleaned cloud ready for the network.

    Attributes:
        points: (N, 3) float64 in the normalised frame.
        frame: maps the scan's own coordinates to the frame and back.
        n_input: points read from the file.
        n_outliers: points dropped as outliers.
        n_used: points given to the network (after subsampling).
        pass_points: points each test-time pass reads: ``points`` holds ``n_used //
            pass_points`` uniform subsamples of that many, one after the other
            (``model.predict.pass_subsamples``); ``n_used`` where it is one.
    """

    points: np.ndarray
    frame: Frame
    n_input: int
    n_outliers: int
    n_used: int
    pass_points: int


class CleanedCloud(NamedTuple):
    """A checked cloud in the scan's own units, outliers dropped: what ``frame_scan``
    subsamples and frames (once per model that reads it)."""

    points: np.ndarray
    n_input: int
    n_outliers: int


def clean_scan(points, *, source=None, k: int = 8,
               remove_outliers: bool = True) -> CleanedCloud:
    """Validate a scan and drop its isolated outliers.

    Args:
        points: (N, 3) coordinates in the scan's own units.
        source: the file name, for error messages.
        k: neighbours used by the network; fewer points than k + 1 is an error.
        remove_outliers: drop isolated points far from the rest.

    Raises:
        NerveInputError: empty cloud, too few points, NaN or infinite coordinates, all
            points on one line or one plane.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise NerveInputError(source, f"points must be an (N, 3) array, got shape {p.shape}")
    n = p.shape[0]
    if n == 0:
        raise NerveInputError(source, "the point cloud is empty; give a scan with points")
    bad = ~np.all(np.isfinite(p), axis=1)
    if bad.any():
        raise NerveInputError(
            source, f"{int(bad.sum())} of {n} points have NaN or infinite coordinates; "
            "remove them and try again")
    if n <= k:
        raise NerveInputError(source, f"only {n} points; the network needs more than k = {k}")

    n_outliers = 0
    if remove_outliers and n > 4 * OUTLIER_K:
        keep = _inliers(p, OUTLIER_K)
        n_outliers = int((~keep).sum())
        p = p[keep]

    _check_not_degenerate(p, source)
    return CleanedCloud(p, n, n_outliers)


def subsample(points: np.ndarray, per: int, *, seed: int = 0, count: int = 1) -> np.ndarray:
    """Up to ``count`` disjoint uniform subsamples of ``per`` points (seeded), one after
    the other, each in the cloud's order (as many as the cloud holds, at least one; the
    first is the one ``count`` = 1 gives); the cloud itself when it has at most ``per``."""
    n, per = points.shape[0], int(per)
    if n <= per:
        return points
    count = max(1, min(int(count), n // per))
    rng = np.random.default_rng(seed)
    first = rng.choice(n, per, replace=False)
    if count == 1:
        return points[np.sort(first)]
    rest = np.setdiff1d(np.arange(n), first)
    rest = rest[rng.choice(rest.size, per * (count - 1), replace=False)]
    return np.concatenate([points[np.sort(first)]] + [
        points[np.sort(rest[j * per : (j + 1) * per])] for j in range(count - 1)])


def frame_scan(cloud: CleanedCloud, *, max_points: int = DEFAULT_POINTS, seed: int = 0,
               subsamples: int = 1) -> PreparedScan:
    """A cleaned cloud subsampled to at most ``max_points`` (``subsamples`` > 1: up to
    that many disjoint subsamples of ``max_points``, see :func:`subsample`) and mapped into
    the frame of its bounding box."""
    p = subsample(cloud.points, max_points, seed=seed, count=subsamples)
    frame = Frame.from_points(p)
    return PreparedScan(frame.to_frame(p), frame, cloud.n_input, cloud.n_outliers,
                        int(p.shape[0]), min(int(max_points), int(p.shape[0])))


def prepare_scan(points, *, source=None, k: int = 8, max_points: int = DEFAULT_POINTS,
                 seed: int = 0, remove_outliers: bool = True) -> PreparedScan:
    """Validate and normalise a scan: ``clean_scan`` then ``frame_scan``.

    Args:
        points: (N, 3) coordinates in the scan's own units.
        source: the file name, for error messages.
        k: neighbours used by the network; fewer points than k + 1 is an error.
        max_points: a larger cloud is subsampled (seeded, uniformly at random) to this many.
        seed: subsampling seed.
        remove_outliers: drop isolated points far from the rest before framing.

    Raises:
        NerveInputError: see ``clean_scan``.
    """
    cloud = clean_scan(points, source=source, k=k, remove_outliers=remove_outliers)
    return frame_scan(cloud, max_points=max_points, seed=seed)


def _inliers(p: np.ndarray, k: int) -> np.ndarray:
    from scipy.spatial import cKDTree

    sub = p
    if p.shape[0] > 200_000:  # the statistics need not see every point of a huge scan
        sub = p[np.random.default_rng(0).choice(p.shape[0], 200_000, replace=False)]
    tree = cKDTree(sub)
    d, _ = tree.query(p, k=k + 1, workers=-1)
    d = d[:, 1:].mean(axis=1)
    med = np.median(d)
    mad = np.median(np.abs(d - med)) + 1e-12
    return (d <= med + OUTLIER_MADS * mad) | (d <= 3.0 * med)


def _check_not_degenerate(p: np.ndarray, source) -> None:
    extent = float(np.ptp(p, axis=0).max()) if p.size else 0.0
    if 0 < extent < MIN_SCAN_EXTENT:
        raise NerveInputError(source, f"the scan spans only {extent:.3g} units; CAD kernels "
                              f"cannot hold curves that small (at least {MIN_SCAN_EXTENT:g}); "
                              "scale the scan up (to millimetres, say)")
    c = p - p.mean(axis=0)
    sv = np.linalg.svd(c[:: max(1, c.shape[0] // 50_000)], compute_uv=False)
    if sv[0] <= 0:
        raise NerveInputError(source, "all points coincide; give a scan of a 3D part")
    if sv[1] / sv[0] < FLAT_RATIO:
        raise NerveInputError(source, "all points lie on one line; give a scan of a 3D part")
    if sv[2] / sv[0] < FLAT_RATIO:
        raise NerveInputError(source, "all points lie on one plane; give a scan of a 3D part")

"""What a scanner sees of a point cloud from a few viewpoints (hidden point removal).

A scan of a real part holds only the surface that some view saw: the underside on the
turntable, the inside of pockets and the backs of ribs are missing. Training on such clouds
(``NerveDataset(view_probability=...)``) needs that partiality without a mesh: the hidden
point removal operator of Katz, Tal and Basri (SIGGRAPH 2007) keeps the points of a dense
cloud visible from a viewpoint as those whose spherical flip lies on the convex hull.
"""

from __future__ import annotations

import numpy as np

from ..constants import VISIBLE_REACH_CUBES
from ..values.grid import NerveGrid, cube_index

__all__ = ["visible_points", "random_views", "cubes_of", "seen_cubes", "visible_grid"]

#: Distance of random viewpoints from the frame's centre (frame units; the part spans
#: [-0.9, 0.9]^3): a scanner a few part sizes away.
VIEW_DISTANCE = 3.0
#: HPR flip radius exponent: R = max distance * 10^gamma. Larger keeps more points, hidden
#: ones too: on a box seen from random directions 0.7 % of the points kept at gamma 1 lie
#: on faces turned away (16384 points; 2.3 % at 3000), 2.7 % at 2.5, 8.7 % at 3.
HPR_GAMMA = 1.0


def visible_points(points: np.ndarray, viewpoint, *, gamma: float = HPR_GAMMA) -> np.ndarray:
    """Indices of the points visible from ``viewpoint`` (hidden point removal).

    Args:
        points: (N, 3) cloud, N >= 4.
        viewpoint: (3,) outside the cloud.
        gamma: flip radius exponent (``HPR_GAMMA``).

    Returns:
        sorted int64 indices into ``points``.
    """
    from scipy.spatial import ConvexHull

    p = np.asarray(points, dtype=np.float64) - np.asarray(viewpoint, dtype=np.float64)
    norm = np.linalg.norm(p, axis=1, keepdims=True)
    norm = np.maximum(norm, 1e-12)
    radius = float(norm.max()) * 10.0**gamma
    flipped = p + 2.0 * (radius - norm) * (p / norm)
    hull = ConvexHull(np.vstack([flipped, np.zeros((1, 3))]))
    idx = hull.vertices[hull.vertices < len(p)]
    return np.sort(idx).astype(np.int64)


def random_views(points: np.ndarray, rng, views: int) -> np.ndarray:
    """Indices of the points seen from ``views`` viewpoints at random directions on a sphere
    of radius ``VIEW_DISTANCE`` around the frame's centre (their union, sorted)."""
    seen = np.zeros(len(points), dtype=bool)
    for _ in range(int(views)):
        d = rng.normal(size=3)
        d /= max(float(np.linalg.norm(d)), 1e-12)
        seen[visible_points(points, VIEW_DISTANCE * d)] = True
    return np.flatnonzero(seen)


def cubes_of(points: np.ndarray, resolution: int) -> np.ndarray:
    """(N, 3) int64 indices of the cubes of the grid over [-1, 1]^3 holding ``points``
    (outside ones clipped to it, in float32 as the network's ``point_cubes``)."""
    r = int(resolution)
    p = np.asarray(points, dtype=np.float32)
    held = np.floor((p + np.float32(1.0)) / np.float32(2.0 / r)).astype(np.int64)
    return np.clip(held, 0, r - 1)


def seen_cubes(points: np.ndarray, resolution: int, reach: int = VISIBLE_REACH_CUBES):
    """Sorted linear indices (``grid.cube_index``) of the cubes within Chebyshev distance
    ``reach`` of a cube holding a point: where a partial cloud saw the part."""
    r, n = int(resolution), int(reach)
    held = np.unique(cubes_of(points, r), axis=0)
    steps = np.arange(-n, n + 1)
    offsets = np.stack(np.meshgrid(steps, steps, steps, indexing="ij"), -1).reshape(-1, 3)
    near = (held[:, None, :] + offsets[None, :, :]).reshape(-1, 3)
    near = near[((near >= 0) & (near < r)).all(axis=1)]
    return np.unique(cube_index(near, r))


def visible_grid(grid: NerveGrid, points: np.ndarray,
                 reach: int = VISIBLE_REACH_CUBES, *, seen: np.ndarray | None = None) -> NerveGrid:
    """The cubes of the GT ``grid`` within ``reach`` cubes of a cube holding one of
    ``points`` (:func:`seen_cubes`, or ``seen`` where the caller has it): the GT a partial
    cloud (a scan) is asked for."""
    if seen is None:
        seen = seen_cubes(points, grid.resolution, reach)
    near = np.isin(grid.linear_index(), seen)
    return NerveGrid(grid.resolution, grid.cubes[near], grid.faces[near], grid.points[near])

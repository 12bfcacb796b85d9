"""Area-uniform point sampling on triangle meshes (the input point clouds of CAD models).

A triangle is drawn with probability proportional to its area, then a point uniformly
inside it (barycentric coordinates by the square-root rule). Seeded with a numpy
``Generator`` so the same seed gives the same points; optional isotropic Gaussian noise.
"""

from __future__ import annotations

import numpy as np

__all__ = ["sample_surface", "triangle_areas"]


def triangle_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) float64 areas of the triangles ``faces`` (F, 3) int over ``vertices`` (V, 3)."""
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def sample_surface(
    vertices: np.ndarray,
    faces: np.ndarray,
    n: int,
    *,
    seed: int | np.random.Generator = 0,
    noise: float = 0.0,
) -> np.ndarray:
    """Sample ``n`` points uniformly by area on a triangle mesh.

    Args:
        vertices: (V, 3) float vertex positions.
        faces: (F, 3) int vertex indices of triangles.
        n: number of points (>= 0).
        seed: integer seed or a numpy Generator (used as is).
        noise: standard deviation of isotropic Gaussian noise added to each point, in
            the units of ``vertices`` (0 for none).

    Returns:
        (n, 3) float64 points.

    Raises:
        ValueError: no faces, face indices out of range, zero total area, n < 0 or
            noise < 0.
    """
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    n = int(n)
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    if not noise >= 0:
        raise ValueError(f"noise must be >= 0, got {noise}")
    if f.shape[0] == 0:
        raise ValueError("mesh has no faces")
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise ValueError(f"face indices outside [0, {v.shape[0]})")
    areas = triangle_areas(v, f)
    total = float(areas.sum())
    if not (np.isfinite(total) and total > 0):
        raise ValueError(f"mesh has zero or invalid total area ({total})")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    cdf = np.cumsum(areas)
    tri = np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right")
    tri = np.minimum(tri, f.shape[0] - 1)
    u = rng.random((n, 2))
    su = np.sqrt(u[:, 0:1])
    w0, w1, w2 = 1.0 - su, su * (1.0 - u[:, 1:2]), su * u[:, 1:2]
    ft = f[tri]
    pts = w0 * v[ft[:, 0]] + w1 * v[ft[:, 1]] + w2 * v[ft[:, 2]]
    if noise > 0:
        pts = pts + rng.normal(0.0, noise, size=pts.shape)
    return pts

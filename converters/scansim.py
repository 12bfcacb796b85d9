"""Simulated scans of a triangle mesh: what a structured-light scanner sees from a few views.

Each view is a pinhole camera at ``distance`` part radii from the part's centre, looking at
it, casting one ray per pixel of a ``pixels`` x ``pixels`` image that just covers the part's
bounding sphere (trimesh ray casting; Embree where installed). What the rays hit, first hit
only, is the view's cloud. On it:

- occlusion and self-shadowing come from the ray casting itself: a side the camera does not
  see has no points, a hole's inside is lit only where the ray reaches;
- density falls with range and with the incidence angle (the pixel footprint grows as
  ``range^2 / cos(incidence)``), as on a real scan;
- depth noise along the ray, Gaussian with sigma ``noise * diag * (range / distance)^2 /
  max(cos(incidence), 0.2)`` (structured light: triangulation error grows with the square
  of the range and at grazing angles);
- dropouts: no return beyond ``max_angle`` degrees of incidence, a return probability that
  falls linearly from 1 at ``max_angle - 30`` degrees to 0 at ``max_angle``, and a share
  ``dropout`` of the rest lost at random;
- outliers: a share ``outliers`` of the returns placed at a random depth along their ray
  (0.8 to 1.2 times the true range: mixed pixels, multipath).

Not simulated: reflectance and colour, specular highlights, the projector's own occlusion
(a second viewpoint), registration error between views, and lens distortion.

Views are placed on a Fibonacci sphere turned by a random rotation (``seed``): one view sees
one side, three views most of the part, as a turntable of a few stops would.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ScanOptions", "SimulatedScan", "simulate_scan", "view_directions"]


@dataclass(frozen=True)
class ScanOptions:
    """Settings of :func:`simulate_scan` (defaults: a desktop structured-light scanner).

    Attributes:
        views: number of viewpoints (>= 1).
        pixels: rays per image side (the image covers the part's bounding sphere).
        distance: camera distance from the part's centre, in bounding-sphere radii (> 1).
        noise: depth noise sigma at the working distance, as a share of the part's
            bounding-box diagonal.
        max_angle: largest incidence angle (degrees) that returns light.
        dropout: share of the remaining returns lost at random.
        outliers: share of the returns placed at a wrong depth along their ray.
    """

    views: int = 3
    pixels: int = 256
    distance: float = 3.0
    noise: float = 5e-4
    max_angle: float = 80.0
    dropout: float = 0.02
    outliers: float = 0.002

    def __post_init__(self):
        checks = [
            (isinstance(self.views, int) and self.views >= 1, "views must be an integer >= 1"),
            (isinstance(self.pixels, int) and 8 <= self.pixels <= 4096,
             "pixels must be an integer in [8, 4096]"),
            (np.isfinite(self.distance) and self.distance > 1.0, "distance must be > 1"),
            (np.isfinite(self.noise) and self.noise >= 0, "noise must be >= 0"),
            (np.isfinite(self.max_angle) and 30.0 < self.max_angle <= 90.0,
             "max_angle must be in (30, 90] degrees"),
            (np.isfinite(self.dropout) and 0 <= self.dropout < 1, "dropout must be in [0, 1)"),
            (np.isfinite(self.outliers) and 0 <= self.outliers < 1,
             "outliers must be in [0, 1)"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"{message}, got {self}")


@dataclass(frozen=True, eq=False)
class SimulatedScan:
    """A simulated scan: ``points`` (N, 3) in the mesh's units, the ``view`` (N,) each point
    came from, ``outlier`` (N,) bool, and the camera ``origins`` (V, 3)."""

    points: np.ndarray
    view: np.ndarray
    outlier: np.ndarray
    origins: np.ndarray


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def view_directions(views: int, rng: np.random.Generator) -> np.ndarray:
    """(views, 3) unit directions from the part's centre to the cameras: a Fibonacci
    sphere of ``views`` points (spread evenly) under a random rotation."""
    i = np.arange(views) + 0.5
    z = 1.0 - 2.0 * i / views
    phi = np.pi * (1.0 + 5.0**0.5) * i
    s = np.sqrt(1.0 - z * z)
    dirs = np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=1)
    return dirs @ _random_rotation(rng).T


def _camera_rays(origin, centre, radius, pixels):
    """Unit ray directions (pixels^2, 3) of a camera at ``origin`` looking at ``centre``,
    whose image just covers the sphere of ``radius`` there."""
    forward = centre - origin
    dist = np.linalg.norm(forward)
    forward = forward / dist
    helper = np.array([0.0, 0.0, 1.0]) if abs(forward[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    right = np.cross(forward, helper)
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    half = radius / np.sqrt(dist * dist - radius * radius)  # tan of the half angle
    t = np.linspace(-half, half, pixels)
    a, b = np.meshgrid(t, t, indexing="ij")
    d = forward[None] + a.reshape(-1, 1) * right[None] + b.reshape(-1, 1) * up[None]
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def simulate_scan(vertices, faces, options: ScanOptions | None = None, *,
                  seed: int | np.random.Generator = 0) -> SimulatedScan:
    """Scan a triangle mesh from ``options.views`` viewpoints (see the module docstring).

    Raises:
        ValueError: bad options, or a mesh without faces or extent.
    """
    import trimesh

    opts = options or ScanOptions()
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:
        raise ValueError("the mesh has no faces")
    lo, hi = v.min(axis=0), v.max(axis=0)
    diag = float(np.linalg.norm(hi - lo))
    if not diag > 0:
        raise ValueError("the mesh has no extent")
    centre, radius = (lo + hi) / 2.0, diag / 2.0
    mesh = trimesh.Trimesh(v, f, process=False)
    normals = mesh.face_normals
    cams = centre + view_directions(opts.views, rng) * opts.distance * radius
    cos_max = np.cos(np.radians(opts.max_angle))
    cos_fade = np.cos(np.radians(opts.max_angle - 30.0))
    out_p, out_v, out_o = [], [], []
    for k, origin in enumerate(cams):
        dirs = _camera_rays(origin, centre, radius, opts.pixels)
        origins = np.broadcast_to(origin, dirs.shape)
        loc, ray, tri = mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
        if len(loc) == 0:
            continue
        d = dirs[ray]
        cos = np.abs(np.einsum("ij,ij->i", normals[tri], d))
        # return probability: 1 up to max_angle - 30 deg, falling to 0 at max_angle
        p_return = np.clip((cos - cos_max) / max(cos_fade - cos_max, 1e-9), 0.0, 1.0)
        keep = rng.random(len(loc)) < p_return * (1.0 - opts.dropout)
        loc, d, cos = loc[keep], d[keep], cos[keep]
        rng_ = np.linalg.norm(loc - origin, axis=1)
        sigma = (opts.noise * diag * (rng_ / (opts.distance * radius)) ** 2
                 / np.maximum(cos, 0.2))
        depth = rng_ + rng.normal(size=len(loc)) * sigma
        bad = rng.random(len(loc)) < opts.outliers
        depth[bad] = rng_[bad] * rng.uniform(0.8, 1.2, int(bad.sum()))
        out_p.append(origin + d * depth[:, None])
        out_v.append(np.full(len(loc), k, dtype=np.int32))
        out_o.append(bad)
    if not out_p:
        empty = np.zeros((0, 3))
        return SimulatedScan(empty, np.zeros(0, np.int32), np.zeros(0, bool), cams)
    return SimulatedScan(np.concatenate(out_p), np.concatenate(out_v), np.concatenate(out_o),
                         cams)

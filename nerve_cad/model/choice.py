"""``--resolution auto``: which of the shipped models reads a cloud best.

On the 64 real ABC val parts (docs/benchmarks.md, "Which model for which cloud"), the 64^3
model's fitted curves are closer to the GT than the 32^3 model's on clean clouds (16384 and
8192 points) and on simulated scans of one to three views, and farther on clouds with
Gaussian noise (sigma l/4 and l/2 of a 32^3 cube: there its curve precision collapses) and
on sparse ones (4096 points): its cubes are half as wide, so the same noise is twice as many
of its cubes, and a cube holds a quarter of the points. A cloud is given to the 64^3 model
when it reads clean (``predict.noise_level`` at most ``NOISE_LEVELS[0]``, where a scan's
depth noise reads too) and its points lie densely enough: at least ``AUTO_MIN_DENSITY``
points per 32^3 cube that holds any (a measure of how densely the surface that was seen is
sampled: a one-view scan of a few thousand points on the side it saw counts as dense, where
a count of points would not); otherwise to a 32^3 one: a noisy cloud to the noisy model
where one ships (``files.NOISY_WEIGHTS``: more neighbours per point than the others' 8,
whose wider neighbourhoods read through the noise but spread too far on a sparse cloud),
a sparse clean one to the 32^3 model of 8 neighbours.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..values.grid import cube_index
from .config import NOISE_LEVELS
from .files import AUTO_RESOLUTIONS, NOISY_WEIGHTS, shipped_weights
from .infer import point_cubes
from .predict import cloud_noise_level

__all__ = ["AUTO_MIN_DENSITY", "ModelChoice", "Picked", "points_per_cube"]

#: The fewest points per occupied coarse (32^3) cube for the fine model, chosen on the real val
#: parts' clouds of 8192 and 4096 points and one-view scans (per part, the model with the
#: lower fitted HD: 3 gave 0.120 / 0.154 / 0.288 where a count of 8192 points gave 0.123 /
#: 0.155 / 0.298, and 2.5 or 4 were worse; docs/benchmarks.md). There, clouds of 16384
#: points read 2.5-64 (median 8.6), of 4096 points 1.3-16 (2.5), one-view scans 2.3-44 (15).
AUTO_MIN_DENSITY = 3.0


class Picked(NamedTuple):
    """The model a cloud is given to, the cloud's noise level, and why, in a few words."""

    model: object
    noise: float
    reason: str


def points_per_cube(points, resolution: int) -> float:
    """Mean number of the (N, 3) frame points in an r^3 cube that holds any."""
    pts = np.asarray(points, np.float32)
    if len(pts) == 0:
        return 0.0
    held = np.unique(cube_index(point_cubes(pts, int(resolution)), int(resolution)))
    return len(pts) / held.size


class ModelChoice:
    """The coarse (32^3) and the fine (64^3) model, optionally a model for noisy clouds at
    the coarse resolution, and the rule between them.

    Each may be a ``NerveNet`` or an ``InferenceNet`` (anything with ``config`` and
    ``decode``), each reading its own neighbours (``config.k``). ``paths``: the files they
    were loaded from, in the order of ``models`` (``shipped`` sets them).

    Raises:
        ValueError: the fine model's resolution is not above the coarse one's, or the noisy
            model's is not the coarse one's.
    """

    def __init__(self, coarse, fine, min_density: float = AUTO_MIN_DENSITY, *, noisy=None,
                 paths: tuple = ()):
        if int(fine.config.resolution) <= int(coarse.config.resolution):
            raise ValueError(f"the fine model ({fine.config.resolution}^3) must be finer than "
                             f"the coarse one ({coarse.config.resolution}^3)")
        if noisy is not None and int(noisy.config.resolution) != int(coarse.config.resolution):
            raise ValueError(f"the noisy model ({noisy.config.resolution}^3) must be at the "
                             f"coarse one's resolution ({coarse.config.resolution}^3)")
        self.coarse, self.fine, self.noisy = coarse, fine, noisy
        self.min_density, self.paths = float(min_density), tuple(paths)

    @classmethod
    def shipped(cls, load) -> ModelChoice:
        """The choice between the shipped models (``files.AUTO_RESOLUTIONS``, and
        ``files.NOISY_WEIGHTS`` where it ships), each file loaded by ``load(path)`` (e.g.
        ``load_inference_model``)."""
        paths = [shipped_weights(r) for r in AUTO_RESOLUTIONS]
        noisy = NOISY_WEIGHTS if NOISY_WEIGHTS.is_file() else None
        coarse, fine = (load(p) for p in paths)
        return cls(coarse, fine, noisy=load(noisy) if noisy else None,
                   paths=(*paths, noisy) if noisy else tuple(paths))

    @property
    def models(self) -> tuple:
        """(coarse, fine), and the noisy model where there is one."""
        return (self.coarse, self.fine) + ((self.noisy,) if self.noisy is not None else ())

    @property
    def k(self) -> int:
        """The most neighbours per point any of the models reads (``clean_scan``'s k: a
        cloud must hold more points)."""
        return max(int(m.config.k) for m in self.models)

    def pick(self, points) -> Picked:
        """The model for these (N, 3) frame points (a prepared cloud, the network's input)."""
        pts = np.asarray(points, np.float32)
        r = int(self.coarse.config.resolution)
        noise = cloud_noise_level(pts, r)
        clean = NOISE_LEVELS[0]
        fine = f"{self.fine.config.resolution}^3"
        if noise > clean:
            reason = f"noisy cloud (level {noise:.2f} > {clean}), too noisy for {fine}"
            if self.noisy is None:
                return Picked(self.coarse, noise, reason)
            return Picked(self.noisy, noise, f"{reason}: the {r}^3 model for noisy clouds")
        density = points_per_cube(pts, r)
        if density < self.min_density:
            return Picked(self.coarse, noise, f"sparse cloud ({density:.1f} points per {r}^3 "
                          f"cube, fewer than the {self.min_density:g} that {fine} needs)")
        return Picked(self.fine, noise, f"clean cloud, {density:.1f} points per {r}^3 cube")

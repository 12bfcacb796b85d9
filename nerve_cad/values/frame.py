"""The normalised frame: a model's bounding box mapped into [-0.9, 0.9]^3 and back."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..constants import FRAME_HALF_EXTENT

__all__ = ["Frame"]


@dataclass(frozen=True, eq=False)
class Frame:
    """``x_frame = (x - center) / scale``; ``x = x_frame * scale + center``.

    Attributes:
        center: (3,) float64, the bounding-box centre in input units.
        scale: input units per frame unit (> 0).
    """

    center: np.ndarray
    scale: float

    def __post_init__(self):
        c = np.asarray(self.center, dtype=np.float64).reshape(3)
        object.__setattr__(self, "center", c)
        s = float(self.scale)
        if not (np.isfinite(s) and s > 0) or not np.all(np.isfinite(c)):
            raise ValueError(f"invalid frame: center {c}, scale {s}")
        object.__setattr__(self, "scale", s)

    @classmethod
    def from_bounds(cls, lo, hi, *, half_extent: float = FRAME_HALF_EXTENT) -> Frame:
        """Frame mapping the box [lo, hi] into [-half_extent, half_extent]^3 (aspect kept)."""
        lo = np.asarray(lo, dtype=np.float64).reshape(3)
        hi = np.asarray(hi, dtype=np.float64).reshape(3)
        extent = float(np.max(hi - lo)) / 2.0
        if not extent > 0:
            raise ValueError("bounding box has zero size")
        return cls(center=(lo + hi) / 2.0, scale=extent / half_extent)

    @classmethod
    def from_points(cls, points, *, half_extent: float = FRAME_HALF_EXTENT) -> Frame:
        """Frame of the bounding box of (N, 3) points."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return cls.from_bounds(p.min(axis=0), p.max(axis=0), half_extent=half_extent)

    def to_frame(self, x) -> np.ndarray:
        """(..., 3) input coordinates -> frame coordinates."""
        return (np.asarray(x, dtype=np.float64) - self.center) / self.scale

    def from_frame(self, x) -> np.ndarray:
        """(..., 3) frame coordinates -> input coordinates."""
        return np.asarray(x, dtype=np.float64) * self.scale + self.center

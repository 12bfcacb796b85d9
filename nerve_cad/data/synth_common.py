"""What both synth mixes share (nerve_cad/data/synth.py draws the parts).

The default mix's base and feature kinds with their relative weights (the "real-misses" mix,
nerve_cad/data/synth_miss.py, draws them too, at lower weight) and the small draw helpers
both mixes' generators use. Imports nothing of the synth modules, so each can import it.
"""

from __future__ import annotations

__all__ = ["BASE_KINDS", "FEATURE_KINDS"]

#: Base body generators, drawn uniformly.
BASE_KINDS = (
    "plate",
    "block",
    "disc",
    "shaft",
    "bracket",
    "housing",
    "revolve_spline",
    "loft",
    "polygon_prism",
    "spline_prism",
)
#: Feature operations on a base body.
FEATURE_KINDS = (
    "through_hole",
    "blind_hole",
    "csk_hole",
    "cbore_hole",
    "pocket",
    "slot",
    "boss",
    "rib",
    "step",
    "ellipse_cut",
    "polygon_cut",
    "spline_cut",
    "fillet",
    "chamfer",
    "cross_hole",
    "angled_hole",
    "bevel_cut",
    "spline_boss",
)
# Relative frequency of each feature kind; tuned so that the
# corpus' sharp-curve types come near the ABC samples' (docs/benchmarks.md).
_FEATURE_WEIGHTS = {
    "through_hole": 0.9, "blind_hole": 0.9, "csk_hole": 0.5, "cbore_hole": 0.5, "pocket": 0.6,
    "slot": 1.0, "boss": 0.7, "rib": 0.4, "step": 0.4, "ellipse_cut": 1.6, "polygon_cut": 0.4,
    "spline_cut": 2.4, "fillet": 1.0, "chamfer": 1.0, "cross_hole": 1.8, "angled_hole": 1.8,
    "bevel_cut": 0.8, "spline_boss": 1.4,
}  # fmt: skip
# Relative frequency of each base kind.
_BASE_WEIGHTS = {
    "plate": 0.7, "block": 0.7, "disc": 1.2, "shaft": 1.1, "bracket": 0.6, "housing": 0.6,
    "revolve_spline": 1.2, "loft": 1.3, "polygon_prism": 0.5, "spline_prism": 1.8,
}  # fmt: skip


def _u(rng, lo, hi) -> float:
    return float(rng.uniform(lo, hi))


def _points(rng, hx, hy, margin, k):
    """k points within the (hx - margin, hy - margin) rectangle around the origin."""
    ax, ay = max(hx - margin, 0.0), max(hy - margin, 0.0)
    return [(_u(rng, -ax, ax), _u(rng, -ay, ay)) for _ in range(k)]

"""STEP reading (moved to converters/step/edges.py, to be split; this path re-exports)."""

from __future__ import annotations

from .edges import (
    StepEdge,
    read_step,
    read_step_edges,
    seam_edges,
    shape_edges,
    sharp_curves,
    step_edges,
    summarize_step,
)

__all__ = [
    "read_step",
    "StepEdge",
    "shape_edges",
    "read_step_edges",
    "step_edges",
    "seam_edges",
    "sharp_curves",
    "summarize_step",
]

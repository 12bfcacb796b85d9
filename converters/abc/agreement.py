"""Agreement of STEP edges (converters/step/edges.py) with the ABC features YAML of the same model.

The STEP file's edges and the YAML's curves are different lists (the YAML lists seams and
may split an edge), so they are matched by geometry, never by position: each YAML curve's
vertices (its ``vert_parameters`` evaluated on its own curve value) are tested against every
STEP edge, and the curve is matched to the edge they all lie on (smallest largest distance,
under a tolerance relative to the model's size). A YAML curve on no STEP curve edge (a seam,
which :func:`converters.step.read.shape_edges` leaves out) is unmatched and counts as not sharp.

See ``docs/sharpness.md`` for the figures measured on the shared models.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from converters.abc.load import curve_value_parameters, feature_curve_to_value, load_features
from converters.step.read import StepEdge, read_step, seam_edges, shape_edges
from nerve_cad import constants

__all__ = [
    "EdgeMatch",
    "Agreement",
    "default_tolerance",
    "match_edges_to_features",
    "edge_agreement",
    "feature_agreement",
]


@dataclass(frozen=True)
class EdgeMatch:
    """One YAML curve and the STEP edge it lies on.

    Attributes:
        feature_index: position of the curve in the YAML's ``curves`` list.
        feature_type: its ABC type (Line, Circle, Ellipse, BSpline, Other).
        feature_sharp: its ``sharp`` flag.
        edge_index: the :class:`StepEdge` index, or None when the curve lies on no edge.
        edge_kind: that edge's kind, or None.
        edge_sharp: that edge's sharp flag (False when unmatched).
        distance: largest distance of the curve's vertices from the edge (model units;
            inf when unmatched).
    """

    feature_index: int
    feature_type: str
    feature_sharp: bool
    edge_index: int | None
    edge_kind: str | None
    edge_sharp: bool
    distance: float


@dataclass(frozen=True)
class Agreement:
    """Per-model agreement figures of STEP edges with the YAML's labels.

    Attributes:
        matches: one EdgeMatch per YAML curve, in YAML order.
        n_curves: YAML curves.
        n_yaml_sharp: YAML curves flagged sharp.
        n_step_sharp: YAML curves whose matched STEP edge is sharp.
        sharp_agree: YAML curves whose sharp flag equals the STEP edge's (unmatched = False).
        n_matched: YAML curves matched to a STEP edge.
        type_agree: matched curves whose YAML type equals the STEP edge's kind.
        n_edges: STEP curve edges; n_edges_matched: those matched by at least one curve.
        n_on_seams: unmatched curves that lie on a seam edge of the STEP shape.
    """

    matches: tuple[EdgeMatch, ...]
    n_curves: int
    n_yaml_sharp: int
    n_step_sharp: int
    sharp_agree: int
    n_matched: int
    type_agree: int
    n_edges: int
    n_edges_matched: int
    n_on_seams: int

    def disagreements(self) -> list[EdgeMatch]:
        """Matches whose sharp flags differ."""
        return [m for m in self.matches if m.feature_sharp != m.edge_sharp]


def _edge_samples(edge: StepEdge, step: float) -> np.ndarray:
    return edge.curve.evaluate(edge.curve.sample_parameters(step, min_points=16))


def default_tolerance(edges: list[StepEdge]) -> float:
    """``constants.AGREEMENT_TOLERANCE_REL`` times the bounding-box diagonal of the edges."""
    if not edges:
        return constants.AGREEMENT_TOLERANCE_REL
    pts = np.concatenate([e.curve.evaluate(np.linspace(e.curve.t0, e.curve.t1, 33))
                          for e in edges])
    return constants.AGREEMENT_TOLERANCE_REL * float(np.linalg.norm(np.ptp(pts, axis=0)))


def match_edges_to_features(
    edges: list[StepEdge], curves, *, tolerance: float | None = None
) -> list[EdgeMatch]:
    """Match YAML feature curves to STEP edges by geometry.

    Args:
        edges: from :func:`converters.step.read.shape_edges` (model units).
        curves: ``Features.curves`` from :func:`converters.abc.load.load_features`.
        tolerance: largest allowed distance of a curve's vertices from its edge; default
            ``constants.AGREEMENT_TOLERANCE_REL`` times the edges' bounding-box diagonal.

    Returns:
        one EdgeMatch per curve, in the order of ``curves``.
    """
    from scipy.spatial import cKDTree

    tol = default_tolerance(edges) if tolerance is None else float(tolerance)
    if not tol > 0:
        raise ValueError(f"tolerance must be > 0, got {tol}")
    # dense samples: nearest-sample error <= step / 2, well under the tolerance
    step = tol / 2.0
    trees = [cKDTree(_edge_samples(e, step)) for e in edges]
    lo = np.array([t.mins for t in trees]).reshape(-1, 3) - tol
    hi = np.array([t.maxes for t in trees]).reshape(-1, 3) + tol
    out = []
    for c in curves:
        value = feature_curve_to_value(c)
        best, best_d = None, np.inf
        if value is not None and len(c.parameters):
            t = curve_value_parameters(c, value)
            pts = value.evaluate(t)
            inside = np.all((pts.min(0) >= lo) & (pts.max(0) <= hi), axis=1)
            for i in np.flatnonzero(inside):
                d = float(trees[i].query(pts, distance_upper_bound=2 * tol)[0].max())
                if d < best_d:
                    best, best_d = int(i), d
        if best_d > tol:
            best, best_d = None, np.inf
        e = edges[best] if best is not None else None
        out.append(EdgeMatch(c.index, c.type, bool(c.sharp), best,
                             None if e is None else e.kind,
                             bool(e is not None and e.sharp), best_d))
    return out


def edge_agreement(
    edges: list[StepEdge], seams: list[StepEdge], curves, *, tolerance: float | None = None
) -> Agreement:
    """Agreement of STEP curve edges (and seams) with YAML feature curves.

    Args:
        edges: :func:`converters.step.read.shape_edges` of the shape.
        seams: :func:`converters.step.read.seam_edges` of the same shape.
        curves: ``Features.curves``.
        tolerance: as in :func:`match_edges_to_features` (default from ``edges``).
    """
    if tolerance is None:
        tolerance = default_tolerance(edges)
    matches = match_edges_to_features(edges, curves, tolerance=tolerance)
    matched = [m for m in matches if m.edge_index is not None]
    unmatched = [curves[i] for i, m in enumerate(matches) if m.edge_index is None]
    on_seams = (match_edges_to_features(seams, unmatched, tolerance=tolerance)
                if seams and unmatched else [])
    return Agreement(
        matches=tuple(matches),
        n_curves=len(matches),
        n_yaml_sharp=sum(m.feature_sharp for m in matches),
        n_step_sharp=sum(m.edge_sharp for m in matches),
        sharp_agree=sum(m.feature_sharp == m.edge_sharp for m in matches),
        n_matched=len(matched),
        type_agree=sum(m.feature_type == m.edge_kind for m in matched),
        n_edges=len(edges),
        n_edges_matched=len({m.edge_index for m in matched}),
        n_on_seams=sum(m.edge_index is not None for m in on_seams),
    )


def feature_agreement(
    step_path: str | os.PathLike, features_path: str | os.PathLike, *,
    tolerance: float | None = None,
) -> Agreement:
    """Agreement of a STEP file's edges with its features YAML (see :class:`Agreement`).

    ``tolerance`` as in :func:`match_edges_to_features` (default from the STEP edges).

    Raises:
        NerveInputError: either file cannot be read, or the STEP geometry not converted.
    """
    from nerve_cad.errors import NerveInputError

    shape = read_step(step_path)
    try:
        edges = shape_edges(shape)
        seams = seam_edges(shape)
    except ValueError as err:
        raise NerveInputError(step_path, f"{err}; the STEP geometry is not supported") from err
    curves = load_features(features_path).curves
    return edge_agreement(edges, seams, curves, tolerance=tolerance)

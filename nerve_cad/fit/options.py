"""The options of ``fit_curves``: tolerances and the steps beyond the paper, one value."""

from __future__ import annotations

from dataclasses import dataclass

from ..constants import (
    ARC_FIT_TOLERANCE_CUBES,
    CIRCLE_FIT_TOLERANCE,
    CIRCLE_MAX_DEVIATION_CUBES,
    CORNER_ANGLE_DEGREES,
    JUNCTION_MAX_SHIFT_CUBES,
    JUNCTION_MAX_SHIFT_PREDICTED,
    JUNCTION_ON_LINE_CUBES,
    LINE_FIT_TOLERANCE_CUBES,
    PREDICTED_FIT_TOLERANCE_CUBES,
    STRAIGHT_RUN_MIN_VERTICES,
)

__all__ = ["FitOptions"]


@dataclass(frozen=True)
class FitOptions:
    """Options of ``fit_curves`` (the defaults are the back end's); change one field with
    ``dataclasses.replace(options, field=value)``.

    Attributes:
        circle_tolerance: closed loops with a circle error (mean squared distance, squared
            frame units) under this are circles (the paper's 0.001, i.e. an RMS distance
            under ~0.032 frame units).
        circle_max_deviation_cubes: ... and no vertex farther than this (cube edges) from
            the circle.
        line_tolerance_cubes: open paths within this (cube edges) of their chord are lines.
        arc_tolerance_cubes: open paths within this (cube edges) of an arc through their
            ends are arcs.
        fit_arcs: False to fit only lines and splines to open paths (the paper).
        knot_ratio: interior knots (or periodic control points) per path vertex (the
            paper: 0.5).
        move_junctions: False keeps junctions at their cube points.
        split_corners: split paths and loops that are not one line, arc or circle at
            their sharp turns (``find_corners``; beyond the paper).
        corner_angle_degrees: the turn that makes a corner.
        split_smooth: an open piece that is no single line or arc but a chain of at most
            ``SMOOTH_SPLIT_MAX_PIECES`` lines and arcs (``split_lines_arcs``: G1 or
            turning by less than a corner, such as line-fillet-line, and no two arcs in a
            row turning the same way) is fitted as those pieces, not as one B-spline
            (beyond the paper; only with ``fit_arcs``); likewise a closed loop that is no
            circle but runs through straight stretches and bends (a pocket's rounded
            outline, a slot: ``chains.split_loop``).
        split_straight: a piece that is still no line, arc or chain is cut around its
            straight stretches of at least ``straight_run_vertices`` vertices
            (``chains.straight_runs``), each then fitted on its own (beyond the paper).
        predicted_tolerance_cubes: on a network's grid (``fit_curves(exact=False)``) the
            line and arc tolerances and the circles' largest deviation are at least this
            (cube edges).
        junction_on_line_cubes: a corner (a sharp turn inside a path) stays at its cube
            point when that is farther than this (cube edges, or 3x the tangent line fits'
            RMS residual, at most 3x ``pwl_noise`` with ``adapt_to_noise``) from every
            incident tangent line: a rounded corner (``place_junctions``; ``np.inf``:
            always move).
        junction_shift_cubes: a junction or corner moves to where its tangent lines meet
            only when that is at most this far (cube edges) from its cube point ...
        predicted_junction_shift: ... or, on a network's grid (``fit_curves(exact=False)``),
            this far in frame units (1.5 cubes at 64^3, 0.75 at 32^3).
        adapt_to_noise: scale the arc and circle tolerances by the graph's point scatter
            (``pwl_noise`` over ``FIT_NOISE_REFERENCE_CUBES * l``, at least 1), capped at
            ``ARC_FIT_TOLERANCE_NOISY_CUBES`` / ``CIRCLE_MAX_DEVIATION_NOISY_CUBES``:
            exact GT points get the tight defaults, noisy predictions looser ones.
        tiny_circles: an isolated pair of joined vertices (both of degree 1) is the
            ``tiny_circle`` with them as a diameter, on exact points (``fit_curves(exact=True)``;
            ``refine`` keeps such pairs then; beyond the paper); else a Line.
        smooth_conics: an open path that is no line or arc but whose points lie within
            ``ELLIPSE_PATH_TOLERANCE_CUBES * l`` of one elliptic arc (``fit_elliptic_arc``)
            is one smooth curve: it is not split at its sharp turns (``find_corners``
            reads an ellipse's tight end as a corner) but fitted whole; on exact points
            only (``fit_curves(exact=True)``; beyond the paper).
    """

    circle_tolerance: float = CIRCLE_FIT_TOLERANCE
    circle_max_deviation_cubes: float = CIRCLE_MAX_DEVIATION_CUBES
    line_tolerance_cubes: float = LINE_FIT_TOLERANCE_CUBES
    predicted_tolerance_cubes: float = PREDICTED_FIT_TOLERANCE_CUBES
    arc_tolerance_cubes: float = ARC_FIT_TOLERANCE_CUBES
    fit_arcs: bool = True
    knot_ratio: float = 0.5
    move_junctions: bool = True
    split_corners: bool = True
    corner_angle_degrees: float = CORNER_ANGLE_DEGREES
    split_smooth: bool = True
    split_straight: bool = True
    straight_run_vertices: int = STRAIGHT_RUN_MIN_VERTICES
    junction_on_line_cubes: float = JUNCTION_ON_LINE_CUBES
    junction_shift_cubes: float = JUNCTION_MAX_SHIFT_CUBES
    predicted_junction_shift: float = JUNCTION_MAX_SHIFT_PREDICTED
    adapt_to_noise: bool = True
    tiny_circles: bool = True
    smooth_conics: bool = True

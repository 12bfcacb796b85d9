"""The back end as one call: NerveGrid -> PWL graph -> refinement -> fitted CurveSet.

The same function serves the oracle path (ground-truth grids), ``nerve-cad curves`` and
``nerve-cad extract`` (predicted grids). Seed 000, Sec. A.2.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import NamedTuple

from ..fit import FitOptions, fit_curves
from ..graph.pwl import grid_to_graph
from ..graph.refine import RefineOptions, refine
from ..values.grid import CurveSet, NerveGrid, PWLGraph

__all__ = ["BackendResult", "grid_to_curves"]


class BackendResult(NamedTuple):
    """curves: fitted CurveSet in the frame; graph / refined: the PWL before and after
    refinement; seconds: {"pwl", "refine", "fit"} wall times."""

    curves: CurveSet
    graph: PWLGraph
    refined: PWLGraph
    seconds: dict

    def stats(self) -> dict:
        return {
            "pwl_vertices": int(self.graph.vertices.shape[0]),
            "pwl_edges": int(self.graph.edges.shape[0]),
            "refined_vertices": int(self.refined.vertices.shape[0]),
            "refined_edges": int(self.refined.edges.shape[0]),
        }


def grid_to_curves(grid: NerveGrid, *, exact: bool = False, keep_protruding: bool = False,
                   refine_options: RefineOptions | None = None,
                   fit_options: FitOptions | None = None) -> BackendResult:
    """Run the back end on a grid (frame coordinates in, frame coordinates out).

    Args:
        grid: ground-truth or predicted NerveGrid.
        exact: ``grid`` is a ground-truth grid (its cube points exact); the steps meant for
            exact points only run then (``refine.refine``'s and ``fit.fit_curves``').
        keep_protruding: keep long dangling branches (no B-rep constraint); True sets
            ``refine_options.keep_protruding`` (False leaves it as it is).
        refine_options: ``refine.refine``'s options (delta_r, N_p, delta_p...); None: the
            defaults.
        fit_options: ``fit.fit_curves``'s options; None: the defaults.
    """
    t0 = time.perf_counter()
    graph = grid_to_graph(grid)
    t1 = time.perf_counter()
    refine_options = RefineOptions() if refine_options is None else refine_options
    if keep_protruding:
        refine_options = replace(refine_options, keep_protruding=True)
    refined = refine(graph, resolution=grid.resolution, options=refine_options, exact=exact)
    t2 = time.perf_counter()
    curves = fit_curves(refined, resolution=grid.resolution, options=fit_options, exact=exact)
    t3 = time.perf_counter()
    seconds = {"pwl": t1 - t0, "refine": t2 - t1, "fit": t3 - t2}
    return BackendResult(curves, graph, refined, seconds)

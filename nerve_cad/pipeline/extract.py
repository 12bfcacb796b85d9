"""Extraction: a scan's points -> predicted NerveGrid -> CurveSet in the scan's own frame.

Pure pipeline on arrays (reading the scan and writing STEP are the converters' job):
prepare (validate, drop outliers, subsample, frame) -> network -> back end -> input frame.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from ..constants import DEFAULT_POINTS, MODEL_POINTS
from ..values.grid import CurveSet, NerveGrid, curveset_from_frame
from .backend import BackendResult, grid_to_curves
from .scan import PreparedScan, clean_scan, frame_scan

__all__ = ["ExtractResult", "extract_curves", "model_points"]


class ExtractResult(NamedTuple):
    """curves: CurveSet in the scan's own coordinates; grid: the predicted grid (frame);
    scan: the prepared cloud and its frame; backend: the back end's intermediate results;
    seconds: wall time per stage ("prepare", "knn", "network", "pwl", "refine", "fit");
    noise: the cloud's noise level (``model.predict.noise_level``), which sets the face
    flags' threshold (``face_logit``); model: the model that ran (the one given, or the one
    a ``ModelChoice`` picked); choice: why it was picked ("" when one model was given)."""

    curves: CurveSet
    grid: NerveGrid
    scan: PreparedScan
    backend: BackendResult
    seconds: dict
    noise: float = 0.0
    model: object = None
    choice: str = ""


def model_points(model) -> int:
    """The most points ``model`` reads (``constants.MODEL_POINTS`` of its resolution)."""
    return MODEL_POINTS.get(int(model.config.resolution), DEFAULT_POINTS)


def extract_curves(points, model, *, source=None, max_points: int | None = None,
                   seed: int = 0, threshold: float | None = None, keep_protruding: bool = False,
                   passes: int | None = None,
                   low_threshold: float | None = None) -> ExtractResult:
    """Sharp feature curves of a scanned part.

    Args:
        points: (N, 3) scan coordinates in the scan's own units.
        model: a trained ``InferenceNet`` (numpy; ``nerve_cad.model.load_inference_model``)
            or ``NerveNet`` (torch; ``nerve_cad.model.load_model``), or a
            ``nerve_cad.model.ModelChoice`` of two, which picks one for the prepared cloud.
        source: the scan's file name, for error messages.
        max_points: the points one test-time pass reads: a larger cloud is subsampled
            (seeded), and one of at least twice as many gives the passes disjoint
            subsamples in turn (as many as the passes, where it holds them); default:
            the model's own (``model_points``). A ``ModelChoice`` picks on a subsample
            of ``DEFAULT_POINTS`` (what its rule was chosen on).
        seed: subsampling seed.
        threshold: occupancy probability above which a cube is occupied (default:
            the model's own, see ``predict_grid``).
        keep_protruding: keep long dangling branches (no B-rep constraint).
        passes: test-time augmentation passes (default: the model's own, see
            ``predict_grid``).
        low_threshold: hysteresis threshold (default: the model's own, see
            ``predict_grid``).

    Raises:
        NerveInputError: an unusable cloud (see ``scan.prepare_scan``).
    """
    from ..model.choice import ModelChoice
    from ..model.predict import occupancy_thresholds, predict_occupancy

    t0 = time.perf_counter()
    choice = model if isinstance(model, ModelChoice) else None
    cloud = clean_scan(points, source=source, k=choice.k if choice else model.config.k)
    reason = ""
    if choice is not None:  # picked on a subsample of the size its rule was chosen on
        model, _, reason = choice.pick(
            frame_scan(cloud, max_points=max_points or DEFAULT_POINTS, seed=seed).points)
    n_passes = model.passes if passes is None else passes
    # each pass reads its own subsample where the cloud holds several
    scan = frame_scan(cloud, max_points=max_points or model_points(model), seed=seed,
                      subsamples=n_passes)
    seconds = {"prepare": time.perf_counter() - t0}
    thresholds = occupancy_thresholds(model, threshold, low_threshold)  # as predict_grid
    occupancy = predict_occupancy(model, scan.points.astype(np.float32), seconds=seconds,
                                  passes=n_passes, pass_points=scan.pass_points)
    grid = occupancy.grid(*thresholds)
    backend = grid_to_curves(grid, keep_protruding=keep_protruding)  # predicted: not exact
    curves = curveset_from_frame(backend.curves, scan.frame)
    seconds.update(backend.seconds)
    return ExtractResult(curves, grid, scan, backend, seconds, occupancy.noise, model, reason)

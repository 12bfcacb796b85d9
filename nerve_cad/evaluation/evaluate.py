"""Evaluation of the NerVE pipeline on dataset items: grid metrics and curve distances.

For each item (``{id}.npz``, docs/dataset-format.md) at resolution r:

- the network's grid (its cubes above the threshold, as the paper scores it) against the GT
  grid: R_o, P_o, C_e, D_p (``nerve_cad.model.metrics``);
- the back end on the grid that ``extract`` uses (``model.predict_grid``: the threshold with
  hysteresis, which adds weak cubes joined to the grid; ``low_threshold = threshold`` makes
  the two grids one) (``backend.grid_to_curves``): the refined PWL graph (its edges
  sampled) and the fitted parametric curves (sampled), each against the GT curves (the
  item's ``gt_points`` / ``gt_edges`` polyline, sampled densely), in two forms
  (``nerve_cad.evaluation.metrics``):

  - official NerVE: ``cd_nerve`` = mean(d_pg^2) + mean(d_gp^2) (squared frame units),
    ``hd_nerve`` = (max d_pg + max d_gp) / 2;
  - plain: ``cd_mean`` = (mean d_pg + mean d_gp) / 2, ``hd`` = max(max d_pg, max d_gp);

- the oracle: the same with the GT grid in place of the prediction (what discretisation,
  refinement and fitting alone cost).

Distances are in the item's frame (the model's box in [-0.9, 0.9]^3, grid over [-1, 1]^3,
``l = 2 / r``); every set is sampled with step ``EVAL_STEP_CUBES * l``. An item that fails
(unreadable, no grid at r...) is reported with its reason and left out of the summary; an
item whose prediction leaves no curve (nothing predicted, nothing left after refinement) is
"partial": its grid metrics count, its curve figures are missing (see :func:`summarize`).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from ..constants import ROUNDTRIP_STEP_CUBES, ROUNDTRIP_TOLERANCE_CUBES
from ..errors import NerveInputError
from ..io import check_output_folder
from ..values.grid import CurveSet, NerveGrid, PWLGraph, cube_index
from . import metrics

__all__ = [
    "EVAL_STEP_CUBES",
    "EVAL_TOLERANCE_CUBES",
    "CurveFigures",
    "ItemEvaluation",
    "Evaluation",
    "polyline_samples",
    "curveset_samples",
    "curve_figures",
    "gt_curveset",
    "visible_truth",
    "scored_truth",
    "evaluate_item",
    "evaluate_dataset",
    "summarize",
    "FIGURES",
]

#: Sampling step of every curve set, in cube edges l = 2 / r.
EVAL_STEP_CUBES = ROUNDTRIP_STEP_CUBES
#: Curve recall / precision distance, in cube edges (l / 2, as the round trip's).
EVAL_TOLERANCE_CUBES = ROUNDTRIP_TOLERANCE_CUBES

#: The per-item figures summarised, as (group, name).
FIGURES = (
    ("grid", "recall"), ("grid", "precision"), ("grid", "face_accuracy"),
    ("grid", "point_distance"),
    ("pwl", "cd_nerve"), ("pwl", "hd_nerve"), ("pwl", "cd_mean"), ("pwl", "hd"),
    ("fitted", "cd_nerve"), ("fitted", "hd_nerve"), ("fitted", "cd_mean"), ("fitted", "hd"),
    ("fitted", "recall"), ("fitted", "precision"),
    ("oracle_pwl", "cd_nerve"), ("oracle_pwl", "hd_nerve"), ("oracle_pwl", "cd_mean"),
    ("oracle_pwl", "hd"),
    ("oracle_fitted", "cd_nerve"), ("oracle_fitted", "hd_nerve"), ("oracle_fitted", "cd_mean"),
    ("oracle_fitted", "hd"), ("oracle_fitted", "recall"), ("oracle_fitted", "precision"),
)  # fmt: skip


class CurveFigures(NamedTuple):
    """Distances of produced curves to the GT curves (frame units; cd_nerve squared), and
    the shares of GT samples (recall) and produced samples (precision) within
    ``EVAL_TOLERANCE_CUBES * l`` of the other set."""

    cd_nerve: float
    hd_nerve: float
    cd_mean: float
    hd: float
    recall: float
    precision: float


class ItemEvaluation(NamedTuple):
    """One item's figures.

    Attributes:
        id: item id.
        status: ``"ok"``; ``"partial"`` (evaluated, but the prediction or the oracle left
            no curves to measure: e.g. nothing predicted; its grid metrics count, its
            missing curve figures are None); ``"failed"`` (not evaluated).
        reason: why it is partial or failed ("" when ok).
        grid: the network grid's ``GridMetrics`` (cubes above the threshold; None: failed or
            oracle only).
        pwl / fitted: ``CurveFigures`` of the refined PWL graph / fitted curves of the
            prediction (None: failed or oracle only).
        oracle_pwl / oracle_fitted: the same on the GT grid (None: oracle off or failed).
        counts: small figures (GT / predicted cubes, fitted curve types...).
        seconds: wall times ("network", "backend", "oracle_backend").
        png: the preview written, if any.
    """

    id: str
    status: str
    reason: str = ""
    grid: object = None
    pwl: CurveFigures | None = None
    fitted: CurveFigures | None = None
    oracle_pwl: CurveFigures | None = None
    oracle_fitted: CurveFigures | None = None
    counts: dict = {}
    seconds: dict = {}
    png: str | None = None

    def to_json(self) -> dict:
        """JSON-safe dict (nan -> None)."""

        def js(v):
            if v is None:
                return None
            if hasattr(v, "to_json"):
                return v.to_json()
            return {k: _num(x) for k, x in v._asdict().items()}

        return {
            "id": self.id, "status": self.status, "reason": self.reason,
            "grid": js(self.grid), "pwl": js(self.pwl), "fitted": js(self.fitted),
            "oracle_pwl": js(self.oracle_pwl), "oracle_fitted": js(self.oracle_fitted),
            "counts": self.counts, "seconds": {k: round(v, 4) for k, v in self.seconds.items()},
            "png": self.png,
        }  # fmt: skip


class Evaluation(NamedTuple):
    """A data set's evaluation: per-item results and the summary (see :func:`summarize`)."""

    items: tuple[ItemEvaluation, ...]
    summary: dict
    resolution: int | None  # None: each item's picked model's (``counts["resolution"]``)

    def failed(self) -> list[ItemEvaluation]:
        """The items not evaluated."""
        return [i for i in self.items if i.status == "failed"]

    def partial(self) -> list[ItemEvaluation]:
        """The items evaluated with some figure missing (e.g. nothing predicted)."""
        return [i for i in self.items if i.status == "partial"]


def _num(x):
    if isinstance(x, float | np.floating):
        return None if math.isnan(float(x)) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    return x


def polyline_samples(vertices, edges, step: float) -> np.ndarray:
    """Samples of a polyline graph's segments, at most ``step`` apart, ends included.

    Args:
        vertices: (V, 3) float; edges: (E, 2) int.
        step: largest gap (> 0).

    Returns:
        (K, 3) float64; the vertices themselves when there is no edge.

    Raises:
        ValueError: step <= 0.
    """
    if not step > 0:
        raise ValueError(f"step must be > 0, got {step}")
    v = np.asarray(vertices, np.float64).reshape(-1, 3)
    e = np.asarray(edges, np.int64).reshape(-1, 2)
    if e.shape[0] == 0:
        return v
    a, b = v[e[:, 0]], v[e[:, 1]]
    n = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / step).astype(np.int64), 1)
    seg = np.repeat(np.arange(len(n)), n + 1)
    start = np.repeat(np.cumsum(n + 1) - (n + 1), n + 1)
    t = (np.arange(seg.shape[0]) - start) / n[seg]
    return a[seg] + t[:, None] * (b - a)[seg]


def curveset_samples(curves: CurveSet, step: float) -> np.ndarray:
    """(K, 3) float64 samples of every curve (``curve.sample(step)``); (0, 3) when empty."""
    pts = [np.asarray(c.sample(step), np.float64) for c in curves.curves]
    return np.vstack(pts) if pts else np.zeros((0, 3))


def curve_figures(produced: np.ndarray, gt: np.ndarray, tolerance: float) -> CurveFigures:
    """Both forms of CD and HD between two sample sets (see the module docstring), and
    recall / precision at ``tolerance`` (frame units).

    Raises:
        ValueError: an empty or non-finite set.
    """
    d_pg = metrics.nearest_distances(produced, gt)
    d_gp = metrics.nearest_distances(gt, produced)
    f = metrics.from_distances(d_pg, d_gp)
    return CurveFigures(f["cd_nerve"].value, f["hd_nerve"].value, f["cd_mean"].value,
                        f["hd"].value, float(np.mean(d_gp <= tolerance)),
                        float(np.mean(d_pg <= tolerance)))


def gt_curveset(gt_points, gt_edges) -> CurveSet:
    """The GT polyline as curves (one degree-1 B-spline per chain between junctions/ends;
    closed chains close up), for drawing."""
    from ..graph.pwl import trace_paths
    from ..values.curves import BSpline

    v = np.asarray(gt_points, np.float64)
    g = PWLGraph(v, np.asarray(gt_edges, np.int64).reshape(-1, 2))
    curves = []
    for p in trace_paths(g):
        idx = list(p.vertices) + ([p.vertices[0]] if p.closed else [])
        pts = v[idx]
        if len(pts) < 2:
            continue
        d = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        keep = np.concatenate([[True], d > 0])  # repeated points: one knot each
        pts, d = pts[keep], d[d > 0]
        if len(pts) < 2:
            continue
        u = np.concatenate([[0.0], np.cumsum(d)]) / d.sum()
        u[-1] = 1.0  # the sum's rounding can leave it a hair above 1: knots must not fall
        knots = np.concatenate([[0.0], np.minimum(u, 1.0), [1.0]])
        curves.append(BSpline(knots, pts, 1))
    return CurveSet(tuple(curves))


def _backend_figures(grid: NerveGrid, gt: np.ndarray, step: float, keep_protruding: bool,
                     *, exact: bool = False):
    """(BackendResult, PWL figures, fitted figures, seconds, problem); figures are None and
    problem says why when the back end leaves nothing to measure."""
    from ..pipeline.backend import grid_to_curves

    if len(grid) == 0:
        return None, None, None, 0.0, "no occupied cube"
    t = time.perf_counter()
    be = grid_to_curves(grid, exact=exact, keep_protruding=keep_protruding)
    seconds = time.perf_counter() - t
    if be.refined.edges.shape[0] == 0 or len(be.curves) == 0:
        return be, None, None, seconds, (f"no curves left after refinement ({len(grid)} "
                                         f"occupied cubes)")
    tol = EVAL_TOLERANCE_CUBES * grid.cube_size
    pwl = curve_figures(polyline_samples(be.refined.vertices, be.refined.edges, step), gt, tol)
    fitted = curve_figures(curveset_samples(be.curves, step), gt, tol)
    return be, pwl, fitted, seconds, ""


def visible_truth(gt_grid: NerveGrid, gt: np.ndarray, points, counts: dict | None = None):
    """(GT grid, GT curve samples ``gt``) within reach of the cloud's cubes: what a scan is
    scored against; ``counts["hidden_gt_cubes"]`` gets the number of GT cubes left out."""
    from ..data.views import cubes_of, seen_cubes, visible_grid

    r = gt_grid.resolution
    seen = seen_cubes(points, r)
    grid = visible_grid(gt_grid, points, seen=seen)
    if counts is not None:
        counts["hidden_gt_cubes"] = len(gt_grid) - len(grid)
    return grid, gt[np.isin(cube_index(cubes_of(gt, r), r), seen)]


def scored_truth(arrays: dict, resolution: int, *, visible: bool | None = None,
                 counts: dict | None = None) -> tuple[NerveGrid, np.ndarray]:
    """(GT grid at ``resolution``, GT curve samples every ``EVAL_STEP_CUBES * l``) that an
    item's output is scored against: the whole GT, or what the cloud saw
    (``visible_truth``, which fills ``counts``) when ``visible``; None: so for a scan item.

    Raises:
        KeyError: the item has no grid at ``resolution``.
    """
    from ..data.item import is_scan_item

    r = int(resolution)
    gt_grid = NerveGrid.from_arrays(arrays, r)
    gt = polyline_samples(arrays["gt_points"], arrays["gt_edges"], EVAL_STEP_CUBES * 2.0 / r)
    if is_scan_item(arrays) if visible is None else visible:
        gt_grid, gt = visible_truth(gt_grid, gt, arrays["points"], counts)
    return gt_grid, gt


def evaluate_item(
    arrays: dict,
    *,
    resolution: int,
    model=None,
    oracle: bool = True,
    threshold: float | None = None,
    keep_protruding: bool = False,
    png: str | os.PathLike | None = None,
    visible_gt: bool | None = None,
    low_threshold: float | None = None,
    pass_points: int | None = None,
) -> ItemEvaluation:
    """Evaluate one item (its arrays, e.g. ``dataset.load_item``); never raises for bad data.

    Args:
        arrays: the item's arrays (``points``, ``gt_points``, ``gt_edges``, ``r{r}_*``).
        resolution: r (must match the model's; with a ModelChoice, that of the model it
            picks for the item's cloud, and this is ignored).
        model: a ``NerveNet``, a ``ModelChoice`` of two (``--resolution auto``); None
            evaluates the oracle only.
        oracle: also run the back end on the GT grid.
        threshold, low_threshold: occupancy thresholds of the prediction (``predict_grid``).
        keep_protruding: passed to the back end.
        png: write a preview here (predicted curves when there is a model, else the oracle's,
            with the GT in a second row).
        visible_gt: score against the GT that the cloud saw only (GT cubes and curve
            samples within ``VISIBLE_REACH_CUBES`` of a point's cube), as a partial scan
            must be; None: so when the item's cloud is a scan (its ``cloud`` array says
            ``scan:N``). The cubes left out are counted (``counts["hidden_gt_cubes"]``).
        pass_points: each test-time pass reads at most this many points of the cloud,
            its own subsample where the cloud holds several (``pipeline.scan.subsample``,
            seed 0, as ``extract`` reads a dense scan); None: the whole cloud every pass.

    Returns:
        ItemEvaluation (status "failed" with the reason on any error).
    """
    from ..data.item import is_scan_item
    from ..model.choice import ModelChoice
    from ..model.metrics import grid_metrics

    iid = str(arrays.get("id", "?"))
    seconds: dict = {}
    counts: dict = {}
    try:
        for k in ("points", "gt_points", "gt_edges"):
            if k not in arrays:
                raise ValueError(f"the item has no {k!r} array")
        if isinstance(model, ModelChoice):
            model = model.pick(np.asarray(arrays["points"])).model
            resolution = counts["resolution"] = int(model.config.resolution)
        r = int(resolution)
        step = EVAL_STEP_CUBES * 2.0 / r
        if visible_gt is None:
            visible_gt = is_scan_item(arrays)
        try:
            gt_grid, gt = scored_truth(arrays, r, visible=visible_gt, counts=counts)
        except KeyError as err:
            raise ValueError(f"no grid at resolution {r} in the item ({err.args[0]})") from None
        if gt.shape[0] == 0:
            raise ValueError("the item has no GT curves" + (" where its cloud has points"
                                                            if visible_gt else ""))
        counts["gt_cubes"] = len(gt_grid)
        problems: list[str] = []
        grid = pwl = fitted = opwl = ofit = None
        shown = None
        if model is not None:
            from ..model.predict import occupancy_thresholds, predict_occupancy

            if int(model.config.resolution) != r:
                raise ValueError(f"the model is at resolution {model.config.resolution}, "
                                 f"not {r}")
            t = time.perf_counter()
            thr, low = occupancy_thresholds(model, threshold, low_threshold)
            pts = np.asarray(arrays["points"])
            if pass_points:
                from ..pipeline.scan import subsample

                pts = subsample(pts, pass_points, count=model.passes)
            occupancy = predict_occupancy(model, pts, pass_points=pass_points)
            seconds["network"] = time.perf_counter() - t
            network = occupancy.grid(thr, thr)
            pred = occupancy.grid(thr, low) if low < thr else network
            counts["network_cubes"], counts["pred_cubes"] = len(network), len(pred)
            grid = grid_metrics(network, gt_grid)
            be, pwl, fitted, seconds["backend"], why = _backend_figures(pred, gt, step,
                                                                        keep_protruding)
            if why:
                problems.append(f"prediction: {why}")
            shown = be.curves if fitted is not None else CurveSet(())
            if fitted is not None:
                counts["fitted"] = be.curves.counts()
        if oracle:
            obe, opwl, ofit, seconds["oracle_backend"], why = _backend_figures(
                gt_grid, gt, step, keep_protruding, exact=True)
            if why:
                problems.append(f"oracle: {why}")
            if ofit is not None:
                counts["oracle_fitted"] = obe.curves.counts()
                shown = obe.curves if shown is None else shown
        png_path = None
        if png is not None and shown is not None:
            from .preview import render_preview

            png_path = str(render_preview(
                arrays["points"], shown, png,
                gt_curves=gt_curveset(arrays["gt_points"], arrays["gt_edges"]),
                gt_label="GT polyline",
                title=f"{iid} r={r}" + ("" if model is not None else " (oracle)"),
            ))
        status = "partial" if problems else "ok"
        return ItemEvaluation(iid, status, "; ".join(problems), grid, pwl, fitted, opwl, ofit,
                              counts, seconds, png_path)
    except NerveInputError as err:
        return ItemEvaluation(iid, "failed", str(err), counts=counts, seconds=seconds)
    except Exception as err:  # a bad item must not stop the evaluation: record it
        return ItemEvaluation(iid, "failed", f"{type(err).__name__}: {err}", counts=counts,
                              seconds=seconds)


def summarize(items: Sequence[ItemEvaluation]) -> dict:
    """Mean and median of every figure over the items evaluated ("ok" and "partial").

    A figure's statistics are over the items that have it: an item with nothing predicted
    counts in R_o (as 0) but has no CD/HD ("n" gives how many items each figure covers).

    Returns:
        {"items": n, "ok": k, "partial": p, "failed": f, "mean": {group: {name: x}},
        "median": {...}, "n": {...}} (a group without values is left out).
    """
    ok = [i for i in items if i.status in ("ok", "partial")]
    out: dict = {"items": len(items), "ok": sum(i.status == "ok" for i in items),
                 "partial": sum(i.status == "partial" for i in items),
                 "failed": len(items) - len(ok), "mean": {}, "median": {}, "n": {}}
    for group, name in FIGURES:
        vals = []
        for it in ok:
            g = getattr(it, group)
            if g is not None:
                vals.append(float(getattr(g, name)))
        vals = [v for v in vals if not math.isnan(v)]
        if not vals:
            continue
        out["mean"].setdefault(group, {})[name] = float(np.mean(vals))
        out["median"].setdefault(group, {})[name] = float(np.median(vals))
        out["n"].setdefault(group, {})[name] = len(vals)
    return out


_WORKER_MODELS: dict = {}


def _worker_model(spec):
    """The model of ``spec`` = (weights path or None, passes or None), loaded once per
    process (on a cluster worker)."""
    if spec not in _WORKER_MODELS:
        import torch

        from ..model.checkpoint import load_model

        torch.set_num_threads(1)  # one thread per worker process: the cluster's layout
        model = load_model(spec[0], device="cpu")
        if spec[1] is not None:
            model.passes = int(spec[1])
        _WORKER_MODELS[spec] = model
    return _WORKER_MODELS[spec]


def evaluate_path(iid: str, path: str, png: str | None, model, options: dict) -> ItemEvaluation:
    """Evaluate one item file; ``model`` is a ``NerveNet``, None (oracle only) or, on a
    cluster worker, a (weights path, passes) tuple loaded there once."""
    from ..data.item import item_grid, load_item

    try:
        arrays = load_item(path)
        if options["resolution"] is not None:  # checked here, used in evaluate_item
            item_grid(arrays, options["resolution"], path)
    except NerveInputError as err:  # a damaged item: recorded, the others go on
        return ItemEvaluation(iid, "failed", str(err))
    arrays.setdefault("id", iid)
    if isinstance(model, tuple):
        model = _worker_model(model)
    return evaluate_item(arrays, model=model, png=png, **options)


def evaluate_dataset(
    root: str | os.PathLike,
    *,
    resolution: int | None,
    model=None,
    split: str | None = "test",
    limit: int | None = None,
    oracle: bool = True,
    threshold: float | None = None,
    low_threshold: float | None = None,
    keep_protruding: bool = False,
    visible_gt: bool | None = None,
    png_dir: str | os.PathLike | None = None,
    progress: bool | None = None,
    scheduler: str | None = None,
    workers: int = 2,
    model_spec: tuple[str | None, int | None] | None = None,
    pass_points: int | None = None,
) -> Evaluation:
    """Evaluate the items of a dataset folder (one split, at most ``limit`` items).

    Args:
        root: dataset folder (manifest.json + items).
        resolution: r (None with a ModelChoice: each item's picked model's).
        model: a ``NerveNet``, a ``ModelChoice`` or None (oracle only).
        split: "train", "val", "test" or None (every item).
        limit: evaluate the first ``limit`` items (manifest order).
        oracle, threshold, low_threshold, keep_protruding, visible_gt, pass_points: see
            :func:`evaluate_item`.
        png_dir: write ``{id}.png`` previews there (created).
        progress: tqdm bar on stderr (None: only on a terminal).
        scheduler: evaluate on a Dask cluster (``nerve_cad.cluster``: an address or
            "local" with ``workers`` processes); the workers load the model themselves from
            ``model_spec`` = (weights path or None for the shipped model, passes or None),
            so ``model`` is then only the local check that it loads.

    Raises:
        NerveInputError: not a dataset folder, no items in the split, or png_dir not a folder.
    """
    from tqdm import tqdm

    from ..model.data import list_items

    entries = list_items(root, split)
    if not entries:
        raise NerveInputError(root, f"no items in the {split!r} split; pick another with "
                              f"--split (train, val, test, all)")
    if limit is not None:
        entries = entries[: max(int(limit), 0)]
    png = None if png_dir is None else check_output_folder(png_dir)
    options = {"resolution": None if resolution is None else int(resolution),
               "oracle": oracle, "threshold": threshold,
               "low_threshold": low_threshold,
               "keep_protruding": keep_protruding, "visible_gt": visible_gt,
               "pass_points": pass_points}
    tasks = [(iid, str(path), None if png is None else str(png / f"{iid}.png"))
             for iid, path in entries]
    bar = tqdm(total=len(tasks), desc="evaluate", unit="item",
               disable=None if progress is None else not progress)
    results: dict[int, ItemEvaluation] = {}
    if scheduler is None:
        for i, task in enumerate(tasks):
            results[i] = evaluate_path(*task, model, options)
            bar.update(1)
    else:
        from ..cluster import cluster_outcomes
        from ..pool import cap_workers

        spec = model_spec if model is not None else None
        for o in cluster_outcomes(evaluate_path, [(*t, spec, options) for t in tasks],
                                  scheduler=scheduler, workers=cap_workers(workers, len(tasks))):
            results[o.key] = (o.value if o.status == "done" else ItemEvaluation(
                tasks[o.key][0], "failed", f"{tasks[o.key][1]}: evaluation {o.status}: "
                f"{o.value}"))
            bar.update(1)
    bar.close()
    items = tuple(results[i] for i in range(len(tasks)))
    return Evaluation(items, summarize(items), options["resolution"])

"""Validation of a NerVE network on a dataset, and the choice of its threshold.

Validation (each epoch, ``val`` split): one forward per cloud over the same cubes gives the
loss and, restricted to the cubes a deployed prediction decodes, the grid metrics of
``metrics.py`` (R_o, P_o, C_e, D_p) at threshold 0.5. The network's output at a cube does not
depend on which other cubes are decoded (the sparse path is exact), so this equals
``predict_grid``.
"""

from __future__ import annotations

import torch

from ..values.grid import NerveGrid
from .data import NerveDataset, dataset_folders, list_items
from .loss import LossWeights, forward_loss
from .metrics import GridCounts, GridMetrics, grid_counts
from .network import NerveConfig, NerveNet, knn_offsets, point_cubes
from .predict import averaged_occupancy
from .sparse import dilate, linear_index

__all__ = ["choose_threshold", "evaluate", "val_dataset"]


def _item_grid(item: dict, resolution: int) -> NerveGrid:
    """The ground-truth NerveGrid of a dataset item (``NerveDataset.__getitem__``)."""
    return NerveGrid(int(resolution), item["cubes"].numpy(), item["faces"].numpy(),
                     item["local"].numpy())


def _deployed_mask(out_cubes, points, config: NerveConfig):
    r = config.resolution
    p = torch.unique(linear_index(point_cubes(points, r), r))
    return torch.isin(linear_index(out_cubes, r), dilate(p, r, config.candidate_dilation))


def evaluate(
    model: NerveNet,
    dataset,
    *,
    threshold: float = 0.5,
    weights: LossWeights | None = None,
    max_items: int | None = None,
) -> tuple[GridMetrics, dict]:
    """Grid metrics and mean losses of a model over a dataset (no augmentation).

    Returns:
        (GridMetrics micro-averaged over all cubes, {"loss", "occupancy", ...} means).
    """
    model.eval()
    dev = next(model.parameters()).device
    cfg = model.config
    counts = GridCounts()
    sums: dict[str, float] = {}
    n = len(dataset) if max_items is None else min(len(dataset), int(max_items))
    with torch.no_grad():
        for i in range(n):
            item = dataset[i]
            out, _, parts = forward_loss(model, item, weights or LossWeights(), dev)
            for k, v in parts.items():
                sums[k] = sums.get(k, 0.0) + v
            keep = _deployed_mask(out.cubes, item["points"].to(dev), cfg) & (
                torch.sigmoid(out.occupancy_logits) > threshold
            )
            counts = counts + grid_counts(out.grid(keep, cfg.resolution),
                                          _item_grid(item, cfg.resolution))
    return counts.metrics(), {k: v / max(n, 1) for k, v in sums.items()}


def choose_threshold(
    model: NerveNet,
    dataset,
    *,
    thresholds=(0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9),
    max_items: int | None = None,
    passes: int = 1,
) -> tuple[float, list[dict]]:
    """The occupancy threshold with the best F1 of R_o and P_o over a dataset (e.g. val).

    The network runs once per item (``passes`` times with test-time augmentation, see
    ``averaged_occupancy``); every threshold is scored on the same outputs.

    Returns:
        (best threshold, [{"threshold", "recall", "precision", "face_accuracy",
        "point_distance", "f1"} per threshold]).
    """
    model.eval()
    dev = next(model.parameters()).device
    cfg = model.config
    counts = {t: GridCounts() for t in thresholds}
    n = len(dataset) if max_items is None else min(len(dataset), int(max_items))
    with torch.no_grad():
        for i in range(n):
            item = dataset[i]
            pts = item["points"].to(dev)
            out, prob = averaged_occupancy(
                model, pts, knn_offsets(pts, cfg.k, cfg.resolution), passes
            )
            gt = _item_grid(item, cfg.resolution)
            for t in thresholds:
                counts[t] = counts[t] + grid_counts(out.grid(prob > t, cfg.resolution), gt)
    table = []
    for t in thresholds:
        m = counts[t].metrics()
        r, p = m.recall, m.precision
        f1 = 0.0 if not (r > 0 and p > 0) else 2 * r * p / (r + p)
        table.append({"threshold": t, **m.to_json(), "f1": f1})
    best = max(table, key=lambda row: row["f1"])["threshold"]
    return float(best), table


def val_dataset(dataset, resolution: int, max_points: int):
    """The val items of one folder or of several (a folder without val items adds none)."""
    folders = dataset_folders(dataset)
    with_val = [f for f in folders if list_items(f, "val")]
    return NerveDataset(with_val or folders[:1], split="val", resolution=resolution,
                        max_points=max_points)

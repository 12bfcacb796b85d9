"""The NerVE training loss of one cloud.

Losses (per cloud; ``LossWeights`` sets the weights):

- occupancy: BCE with logits over the decoded cubes (the cubes holding points dilated by
  ``config.candidate_dilation``, plus every GT cube so that none is out of reach); the class
  imbalance (a few hundred curve cubes among ~10^4 surface cubes) is handled by
  ``pos_weight``, by default ``sqrt(#negative / #positive)`` of the cloud (a compromise
  between recall and precision at threshold 0.5);
- faces: BCE over the decoded cubes that are GT cubes or 26-neighbours of one (target: the
  GT flags, all False off the GT) — teaches both the flags and to say no next to a curve;
- position: L1 of the cube-local point over the GT cubes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch.nn import functional as F

from .network import NerveConfig, NerveNet, NerveOutput, point_cubes
from .sparse import dilate, linear_index, unravel_index

__all__ = ["LossWeights", "forward_loss", "nerve_loss", "training_candidates"]


@dataclass(frozen=True)
class LossWeights:
    """Loss weights; ``pos_weight=None`` means ``sqrt(#neg / #pos)`` per cloud."""

    occupancy: float = 1.0
    faces: float = 1.0
    position: float = 1.0
    pos_weight: float | None = None


def training_candidates(
    points: torch.Tensor, gt_cubes: torch.Tensor, config: NerveConfig
) -> torch.Tensor:
    """(M, 3) int64 cubes to decode in training: point cubes dilated, plus the GT cubes."""
    r = config.resolution
    p = torch.unique(linear_index(point_cubes(points, r), r))
    d = dilate(p, r, config.candidate_dilation)
    return unravel_index(torch.unique(torch.cat((d, linear_index(gt_cubes, r)))), r)


def _match(out_cubes: torch.Tensor, gt_cubes: torch.Tensor, r: int):
    lo = linear_index(out_cubes, r)
    lg = linear_index(gt_cubes, r)
    if lo.numel() == 0:
        return lo, lg, torch.zeros(lg.shape, dtype=torch.bool), torch.zeros_like(lg)
    pos = torch.searchsorted(lo, lg).clamp(max=lo.numel() - 1)
    found = lo[pos] == lg
    return lo, lg, found, pos


def nerve_loss(
    out: NerveOutput,
    gt_cubes: torch.Tensor,
    gt_faces: torch.Tensor,
    gt_local: torch.Tensor,
    *,
    resolution: int,
    weights: LossWeights = LossWeights(),
    near: torch.Tensor | None = None,
) -> tuple[torch.Tensor, dict]:
    """Weighted NerVE loss of one cloud (see the module docstring).

    Args:
        out: the network's output (cubes sorted by linear index, as ``forward`` returns).
        gt_cubes: (G, 3) int64 GT cubes; gt_faces (G, 3) bool; gt_local (G, 3) float.
        resolution: r.
        weights: LossWeights.
        near: ``dilate(linear_index(gt_cubes), r, 1)`` if the caller has it (the cubes whose
            faces are scored, and where ``forward(detail=...)`` decoded them); else computed.

    Returns:
        (total loss tensor, {"loss", "occupancy", "faces", "position": float,
        "gt_missing": GT cubes not decoded}).
    """
    r = int(resolution)
    lo, lg, found, pos = _match(out.cubes, gt_cubes, r)
    rows = pos[found]
    target = torch.zeros_like(out.occupancy_logits)
    target[rows] = 1.0
    n_pos = float(rows.numel())
    n_neg = float(target.numel()) - n_pos
    pw = weights.pos_weight
    if pw is None:
        pw = math.sqrt(n_neg / n_pos) if n_pos > 0 and n_neg > 0 else 1.0
    occ = F.binary_cross_entropy_with_logits(
        out.occupancy_logits, target, pos_weight=target.new_tensor(pw)
    )
    zero = out.occupancy_logits.sum() * 0.0
    # faces: decoded cubes within one cube of a GT cube
    if lg.numel():
        near = torch.isin(lo, dilate(lg, r, 1) if near is None else near)
        face_target = torch.zeros_like(out.orientation_logits)
        face_target[rows] = gt_faces[found].to(face_target.dtype)
        faces = F.binary_cross_entropy_with_logits(out.orientation_logits[near], face_target[near])
        position = F.l1_loss(out.position[rows], gt_local[found].to(out.position.dtype))
        if rows.numel() == 0:
            faces = position = zero
    else:
        faces = position = zero
    total = weights.occupancy * occ + weights.faces * faces + weights.position * position
    parts = {
        "loss": float(total.detach()),
        "occupancy": float(occ.detach()),
        "faces": float(faces.detach()),
        "position": float(position.detach()),
        "gt_missing": int((~found).sum()),
    }
    return total, parts


def forward_loss(model: NerveNet, item: dict, weights: LossWeights, dev, *, low: bool = False):
    """The network's output on one item's training candidates and its loss: (output, loss
    tensor, loss parts). ``low``: the forward under bfloat16 autocast."""
    cfg = model.config
    pts = item["points"].to(dev)
    cubes = item["cubes"].to(dev)
    # position and orientation only where nerve_loss reads them: within a cube of the GT
    near = dilate(linear_index(cubes, cfg.resolution), cfg.resolution, 1)
    with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=low):
        out = model(pts, training_candidates(pts, cubes, cfg), detail=near)
    loss, parts = nerve_loss(out, cubes, item["faces"].to(dev), item["local"].to(dev),
                             resolution=cfg.resolution, weights=weights, near=near)
    return out, loss, parts

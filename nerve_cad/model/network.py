"""The NerVE network (seed 000, Sec. A.1), computed densely or on surface cubes only.

Encoder: for each point its k nearest neighbours (cKDTree, outside autograd), offsets
``(neighbour - point) * r``, a k-shared MLP with LeakyReLU, max over the neighbours -> point
features (N, W) (with ``config.position_input``, plus a linear map of the point's place in
its cube before the last activation); point features averaged into their cubes;
``conv_layers`` Conv3d (kernel 3, stride 1, padding 1) each followed by LeakyReLU.
Decoders (MLPs, ``decoder_layers`` linear layers): occupancy (one logit), position
(``tanh`` -> cube-local [-1, 1]^3, the paper's "clipped"; tanh keeps a gradient where a
clamp would not), orientation (a cube's feature concatenated with the feature of its
neighbour at ``-e_a`` and a one-hot of the axis ``a`` -> one logit per axis; the one-hot is
our addition, so that one shared MLP knows which face it decides; an out-of-grid neighbour
has zero features).

Points are in the normalised frame (``frame.Frame``: the model's box in [-0.9, 0.9]^3); the
grid covers [-1, 1]^3 of that frame with ``r`` cubes per axis (cube ``(i, j, k)`` spans
``[-1 + i l, -1 + (i + 1) l]``, ``l = 2 / r``), as in ``grid.NerveGrid``.

Modes. ``mode="dense"`` runs the convs on the whole ``r^3`` grid (GPU path). ``mode="sparse"``
(CPU default) runs them on shrinking sets of cubes around the decoded cubes ``D`` and gives the
dense result on ``D`` exactly: the last conv is evaluated on ``S_L = D`` plus the ``-e_a``
neighbours the orientation decoder reads; conv ``l < L`` on ``S_l = dilate(S_{l+1}, 1)``; the
first conv only where its input is not all zero, ``S_1 ∩ dilate(P, 1)`` (``P`` = cubes holding
points). Elsewhere in the grid the first conv's output is exactly ``leaky_relu(bias_1)``,
which the second conv reads as its background row; beyond the grid both modes read zero.
By default ``D = dilate(P, candidate_dilation)`` (the cubes that hold points and their
26-neighbours), or the ``candidates`` passed to ``forward``.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn
from torch.nn import functional as F

from ..values.grid import NerveGrid
from .config import DEFAULT_LOW_THRESHOLD, DEFAULT_THRESHOLD, NerveConfig
from .infer import Decoded, probability
from .infer import knn_offsets as _knn_offsets
from .point_mlp import point_mlp_max
from .sparse import OFFSETS, dilate, linear_index, neighbour_table, sparse_conv3d, unravel_index

__all__ = [
    "NerveConfig",
    "NerveOutput",
    "NerveNet",
    "point_cubes",
    "cube_local",
    "knn_offsets",
    "DEFAULT_THRESHOLD",
    "DEFAULT_LOW_THRESHOLD",
]

MODES = ("sparse", "dense")


class NerveOutput(NamedTuple):
    """Per-cube network outputs for one cloud.

    Attributes:
        cubes: (M, 3) int64 decoded cube indices, sorted by linear index.
        occupancy_logits: (M,) float.
        position: (M, 3) float, cube-local curve point in (-1, 1)^3.
        orientation_logits: (M, 3) float; ``sigmoid > 0.5`` is ``NerveGrid.faces``.

    With ``forward(..., detail=D)``, position and orientation are computed on the cubes of
    ``D`` only and are 0 on the others (occupancy is computed on every cube).
    """

    cubes: torch.Tensor
    occupancy_logits: torch.Tensor
    position: torch.Tensor
    orientation_logits: torch.Tensor

    def grid(self, keep: torch.Tensor, resolution: int) -> NerveGrid:
        """The NerveGrid of the cubes where ``keep`` ((M,) bool) holds: faces where the
        orientation logit is positive, points the predicted cube-local positions."""
        arrays = Decoded(*(t.detach().cpu().numpy() for t in self))
        return arrays.grid(torch.as_tensor(keep).cpu().numpy(), resolution)


def _mlp(n_in: int, width: int, n_out: int, layers: int, slope: float, *, last_act: bool):
    dims = [n_in] + [width] * (layers - 1) + [n_out]
    mods: list[nn.Module] = []
    for i in range(layers):
        mods.append(nn.Linear(dims[i], dims[i + 1]))
        if i < layers - 1 or last_act:
            # in place: the Linear before it does not keep its output for the backward
            mods.append(nn.LeakyReLU(slope, inplace=True))
    return nn.Sequential(*mods)


def _autocast(t: torch.Tensor) -> torch.Tensor:
    """``t`` in the autocast dtype where autocast is on for its device (as ``nn.Conv3d`` would
    be cast; the sparse convolution is a custom function that autocast does not see)."""
    dev = t.device.type
    if torch.is_autocast_enabled(dev):
        return t.to(torch.get_autocast_dtype(dev))
    return t


def _full(t: torch.Tensor) -> torch.Tensor:
    """``t`` in float32 if it is in a half-precision dtype, else unchanged."""
    return t.float() if t.dtype in (torch.bfloat16, torch.float16) else t


def point_cubes(points: torch.Tensor, resolution: int) -> torch.Tensor:
    """(N, 3) frame points -> (N, 3) int64 cube indices (points outside clipped to the grid)."""
    l = 2.0 / resolution
    return torch.floor((points.detach() + 1.0) / l).long().clamp_(0, resolution - 1)


def cube_local(points: torch.Tensor, cubes: torch.Tensor, resolution: int) -> torch.Tensor:
    """(N, 3) place of each point in its cube (``point_cubes``): the cube's centre 0, its
    faces -1 and 1 (the position decoder's units); points outside the grid read -1 or 1."""
    l = 2.0 / resolution
    return ((points + 1.0) / l - cubes.to(points.dtype) - 0.5).mul_(2.0).clamp_(-1.0, 1.0)


def knn_offsets(points: torch.Tensor, k: int, resolution: int) -> torch.Tensor:
    """(N, k, 3) offsets ``(neighbour - point) * r`` to each point's k nearest points
    (``infer.knn_offsets``: scipy cKDTree, outside autograd; the point itself is its own
    first neighbour; with fewer than k points, the nearest ``N``)."""
    pts = points.detach().cpu().numpy()
    return torch.from_numpy(_knn_offsets(pts, k, resolution)).to(points.device)


class NerveNet(nn.Module):
    """NerVE: point cloud -> per-cube occupancy, face flags and curve point.

    Args:
        config: NerveConfig.
        mode: "sparse" (surface cubes only; CPU) or "dense" (whole grid; GPU). Both give
            the same outputs; ``model.mode`` may be changed at any time.

    Attributes:
        threshold: occupancy threshold ``predict_grid`` applies by default (a loaded model
            file sets the one chosen on its val split).
        low_threshold: the hysteresis threshold ``predict_grid`` applies by default
            (``DEFAULT_LOW_THRESHOLD``; at most ``threshold`` in use).
        passes: test-time augmentation passes ``predict_grid`` runs by default (1-4).
    """

    def __init__(self, config: NerveConfig | None = None, *, mode: str = "sparse"):
        super().__init__()
        self.config = config if config is not None else NerveConfig()
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.mode = mode
        self.threshold = DEFAULT_THRESHOLD
        self.low_threshold = DEFAULT_LOW_THRESHOLD
        self.passes = 1
        c = self.config
        w, s = c.width, c.negative_slope
        self.encoder = _mlp(3, w, w, c.encoder_layers, s, last_act=True)
        if c.position_input:  # added before the encoder's last bias and activation
            self.encoder_position = nn.Linear(3, w, bias=False)
        self.convs = nn.ModuleList(nn.Conv3d(w, w, 3, padding=1) for _ in range(c.conv_layers))
        self.occupancy = _mlp(w, w, 1, c.decoder_layers, s, last_act=False)
        self.position = _mlp(w, w, 3, c.decoder_layers, s, last_act=False)
        self.orientation = _mlp(2 * w + 3, w, 1, c.decoder_layers, s, last_act=False)

    # -- stages -------------------------------------------------------------------------
    def encode_points(self, points: torch.Tensor, offsets: torch.Tensor | None = None):
        """Cube features of the cubes holding points.

        Args:
            points: (N, 3) frame coordinates.
            offsets: ``knn_offsets(points, config.k, config.resolution)`` if already
                computed, else computed here.

        Returns:
            (index (P,) int64 sorted linear indices, features (P, W)).
        """
        r = self.config.resolution
        if offsets is None:
            offsets = knn_offsets(points, self.config.k, r)
        n, kk, _ = offsets.shape
        # Every point's nearest neighbour is at offset exactly 0 (itself or a duplicate), so
        # that row of the MLP is one constant vector for all points: computed once. The max
        # over the neighbours is taken before the last layer's bias and LeakyReLU (both
        # monotonic per channel), which then run on N rows instead of N (k - 1).
        # The other rows go through ``point_mlp_max`` (one autograd function, point blocks).
        body, last, act = self.encoder[:-2], self.encoder[-2], self.encoder[-1]
        feats = F.linear(body(offsets.new_zeros(1, 3)), last.weight)
        if kk > 1:
            linears = [m for m in self.encoder if isinstance(m, nn.Linear)]
            rest = point_mlp_max(offsets[:, 1:], linears, act.negative_slope)
            feats = torch.maximum(rest, feats)
        else:
            feats = feats.expand(n, -1)
        feats = _full(feats)  # pooled in float32: a mean over many points would round
        cubes = point_cubes(points, r)
        if self.config.position_input:
            local = cube_local(points.detach(), cubes, r).to(feats.dtype)
            feats = feats + F.linear(local, self.encoder_position.weight.to(feats.dtype))
        feats = F.leaky_relu(feats + last.bias, act.negative_slope)
        lin = linear_index(cubes, r)
        index, inverse = torch.unique(lin, return_inverse=True)
        sums = feats.new_zeros(index.numel(), feats.shape[1]).index_add_(0, inverse, feats)
        counts = torch.bincount(inverse, minlength=index.numel()).to(feats.dtype)
        return index, sums / counts[:, None]

    def _conv_dense(self, p_index, p_feats, top_index):
        r, w = self.config.resolution, self.config.width
        grid = p_feats.new_zeros(w, r**3)
        grid = grid.index_copy(1, p_index, p_feats.T).reshape(1, w, r, r, r)
        for conv in self.convs:
            grid = F.leaky_relu(conv(grid), self.config.negative_slope)
        return grid.reshape(w, r**3)[:, top_index].T

    def _conv_sparse(self, p_index, p_feats, top_index):
        r, slope = self.config.resolution, self.config.negative_slope
        n = len(self.convs)
        if n == 0:
            zero = torch.zeros(1, 3, dtype=torch.long)
            table = neighbour_table(top_index, p_index, r, offsets=zero)
            padded = torch.cat((p_feats, p_feats.new_zeros(2, p_feats.shape[1])))
            return padded[table[:, 0]]
        sets = [top_index]
        for _ in range(n - 1):
            sets.insert(0, dilate(sets[0], r, 1))
        if n >= 2:
            near = dilate(p_index, r, 1)
            sets[0] = sets[0][torch.isin(sets[0], near)]
        feats, index = _autocast(p_feats), p_index
        background = None
        for layer, (conv, out_index) in enumerate(zip(self.convs, sets, strict=True)):
            weight, bias = _autocast(conv.weight), _autocast(conv.bias)
            table = neighbour_table(out_index, index, r)
            # the reverse table serves only the input gradient
            needs_grad = torch.is_grad_enabled() and feats.requires_grad
            reverse = neighbour_table(index, out_index, r, offsets=-OFFSETS) if needs_grad else None
            feats = F.leaky_relu(
                sparse_conv3d(
                    feats, table, weight, bias, background=background, reverse=reverse
                ),
                slope,
                inplace=True,  # the conv's output is not kept for its backward
            )
            index = out_index
            # First conv's output off dilate(P, 1) is exactly leaky_relu(bias): the second
            # conv's background; later convs see all their in-grid inputs.
            background = F.leaky_relu(bias, slope) if layer == 0 else None
        return feats

    # -- forward ------------------------------------------------------------------------
    def forward(
        self,
        points: torch.Tensor,
        candidates: torch.Tensor | None = None,
        *,
        offsets: torch.Tensor | None = None,
        detail: torch.Tensor | None = None,
    ) -> NerveOutput:
        """Decode one cloud.

        Args:
            points: (N, 3) float frame coordinates (N >= 1).
            candidates: optional (M, 3) integer cube indices to decode (duplicates
                removed, output sorted); default: cubes holding points dilated by
                ``config.candidate_dilation``.
            offsets: the points' neighbour offsets (:func:`knn_offsets`) if computed
                already (to time the search apart); default: computed here.
            detail: linear cube indices (any order, may be empty): position and orientation
                only on the decoded cubes among them, 0 elsewhere (the orientation head runs
                3 times per cube and dominates the decoders: training needs it near the GT
                only, extra test-time passes not at all); default: on every cube.

        Returns:
            NerveOutput for the decoded cubes.

        Raises:
            ValueError: on a points tensor that is not (N, 3) with N >= 1.
        """
        if points.dim() != 2 or points.shape[1] != 3 or points.shape[0] < 1:
            raise ValueError(f"points must be (N, 3) with N >= 1, got {tuple(points.shape)}")
        r = self.config.resolution
        p_index, p_feats = self.encode_points(points, offsets)
        if candidates is None:
            dec = dilate(p_index, r, self.config.candidate_dilation)
        else:
            cand = torch.as_tensor(candidates, device=points.device).long().reshape(-1, 3)
            if cand.numel() and (cand.min() < 0 or cand.max() >= r):
                raise ValueError(f"candidate cubes outside [0, {r})")
            dec = torch.unique(linear_index(cand, r))
        cubes = unravel_index(dec, r)
        # position and orientation on these rows of dec only; orientation also reads each
        # one's -e_a neighbours, which the convs must then reach (none on occupancy passes)
        keep = None
        if detail is not None:
            keep = torch.isin(dec, torch.as_tensor(detail, device=dec.device).long().reshape(-1))
            keep = torch.nonzero(keep).reshape(-1)
        moved = (cubes if keep is None else cubes[keep])[:, None, :] - torch.eye(
            3, dtype=torch.long, device=points.device)[None]
        inside = (moved >= 0).all(dim=-1)
        nb = linear_index(moved.reshape(-1, 3).clamp(min=0), r).reshape(-1, 3)
        top = torch.unique(torch.cat((dec, nb[inside])))
        if self.mode == "dense":
            top_feats = self._conv_dense(p_index, p_feats, top)
        else:
            top_feats = self._conv_sparse(p_index, p_feats, top)
        f = top_feats[torch.searchsorted(top, dec)]
        nb_rows = torch.searchsorted(top, nb.clamp(max=r**3 - 1)).clamp(max=top.numel() - 1)
        # never in the autocast dtype: the losses want full precision
        occupancy = _full(self.occupancy(f)[:, 0])
        if keep is None:
            position = torch.tanh(_full(self.position(f)))
            orientation = _full(self._orientation(f, top_feats, nb_rows, inside))
        else:
            position = occupancy.new_zeros(dec.numel(), 3)
            orientation = occupancy.new_zeros(dec.numel(), 3)
            if keep.numel():
                fk = f[keep]
                position[keep] = torch.tanh(_full(self.position(fk)))
                orientation[keep] = _full(self._orientation(fk, top_feats, nb_rows, inside))
        return NerveOutput(cubes, occupancy, position, orientation)

    def decode(self, points, candidates=None, *, offsets=None, detail=None,
               likely: float | None = None) -> Decoded:
        """``forward`` in eval mode without gradients, numpy in and out (the interface
        ``predict`` shares with ``infer.InferenceNet``); the model stays in eval mode.
        ``likely`` (a probability, in place of ``detail``): position and orientation 0 on
        the cubes whose occupancy probability is below it, as ``InferenceNet.decode``
        gives them (which computes them only where used; here all are computed)."""
        if likely is not None and detail is not None:
            raise ValueError("give detail or likely, not both")
        self.eval()
        dev = next(self.parameters()).device

        def put(a, dtype):
            return None if a is None else torch.as_tensor(a, dtype=dtype, device=dev)

        with torch.no_grad():
            out = self(put(points, torch.float32), candidates,
                       offsets=put(offsets, torch.float32), detail=put(detail, torch.long))
        cubes, occupancy, position, orientation = (
            out.cubes.cpu().numpy(), *(_full(t).cpu().numpy() for t in out[1:]))
        if likely is not None:
            below = probability(occupancy) < float(likely)
            position[below] = 0.0
            orientation[below] = 0.0
        return Decoded(cubes, occupancy, position, orientation)

    def _orientation(self, f, top_feats, nb_rows, inside):
        """(M, 3) logits of ``orientation([f, feature at -e_a (0 off the grid), onehot(a)])``.

        The first linear layer is split by its input blocks, ``W_f f + W_n f_nb + W_a[a] +
        b``, so each cube's and each neighbour's product is computed once, not 3 times.
        """
        w = f.shape[1]
        first = self.orientation[0]
        w_self, w_nb, w_axis = first.weight.split((w, w, 3), dim=1)
        h_self = F.linear(f, w_self, first.bias)  # (M, H)
        if nb_rows.numel() < top_feats.shape[0]:  # few cubes: the neighbours' rows only
            h_nb = F.linear(top_feats[nb_rows], w_nb)
        else:
            h_nb = F.linear(top_feats, w_nb)[nb_rows]
        h_nb = h_nb * inside[..., None].to(f.dtype)  # (M, 3, H)
        h = (h_self[:, None, :] + h_nb + w_axis.T[None]).reshape(-1, h_self.shape[1])
        rest = self.orientation[1:]
        if len(rest) and isinstance(rest[0], nn.LeakyReLU):
            # out of place: h is a view, an in-place activation would copy it back
            h = F.leaky_relu(h, rest[0].negative_slope)
            rest = rest[1:]
        return rest(h).reshape(-1, 3)

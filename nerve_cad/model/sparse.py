"""Sparse 3x3x3 convolution on a set of active cubes, in pure torch.

Cubes are addressed by their linear index ``(i r + j) r + k`` in an ``r^3`` grid. A sparse
feature field is a sorted ``(M,)`` int64 index tensor plus ``(M, C)`` features; neighbours are
found through a dense lookup array over the (padded) grid, or by ``torch.searchsorted`` on the
sorted indices for grids too large for one (a hash without a compiled extension).

``sparse_conv3d`` takes the weight and bias of an ``nn.Conv3d(C, C', 3, padding=1)``
unchanged (weight ``(C', C, 3, 3, 3)``), so the same module runs densely on a GPU and sparsely
here. It is an im2col in row blocks: each block of output rows gathers its ``(B, 27 C)``
neighbour rows into a cache-sized buffer and runs one GEMM against the weight reshaped to
``(27 C, C')``; the backward does the same for the weight gradient and (with the reverse
table) for the input gradient, recomputing the gathers instead of storing an ``(M, 27, C)``
tensor, so memory stays ``O(M C)``.

A neighbour that is outside the grid reads zero (the dense conv's zero padding); one that is
inside the grid but not active reads a caller-given *background* row (zero for inputs that
are zero off the active set, ``leaky_relu(bias)`` for the output of a conv on such inputs).
"""

from __future__ import annotations

import torch
from torch.nn import functional as F

from ..values.grid import cube_index

__all__ = [
    "OFFSETS",
    "linear_index",
    "unravel_index",
    "dilate",
    "neighbour_table",
    "sparse_conv3d",
]

#: (27, 3) int64 offsets in the order of a Conv3d kernel's flattened (kd, kh, kw) taps:
#: tap t = kd * 9 + kh * 3 + kw reads the input at offset (kd - 1, kh - 1, kw - 1).
OFFSETS = torch.stack(torch.meshgrid(*(torch.arange(-1, 2),) * 3, indexing="ij"), dim=-1).reshape(
    27, 3
)


def linear_index(cubes: torch.Tensor, resolution: int) -> torch.Tensor:
    """(M, 3) integer cube indices -> (M,) int64 ``(i r + j) r + k``."""
    return cube_index(cubes.long(), resolution)


def unravel_index(index: torch.Tensor, resolution: int) -> torch.Tensor:
    """(M,) int64 linear indices -> (M, 3) int64 cube indices."""
    r = int(resolution)
    return torch.stack((index // (r * r), (index // r) % r, index % r), dim=1)


def _shifted(index: torch.Tensor, resolution: int, offsets: torch.Tensor):
    """Linear indices of ``cube + offset`` (M, K) and whether each is inside the grid."""
    cubes = unravel_index(index, resolution)
    moved = cubes[:, None, :] + offsets.to(cubes.device)[None, :, :]
    inside = ((moved >= 0) & (moved < resolution)).all(dim=-1)
    return cube_index(moved, resolution), inside


#: Largest grid (cells, padding included) for which ``dilate`` and ``neighbour_table`` use a
#: dense array over the grid (faster than sorting / searchsorted); beyond it they search.
_LUT_CELLS = 1 << 24


def _padded_linear(index: torch.Tensor, resolution: int, pad: int) -> torch.Tensor:
    """Linear indices in the grid padded by ``pad`` cubes on every side."""
    c = unravel_index(index.long(), resolution) + pad
    size = int(resolution) + 2 * pad
    return (c[:, 0] * size + c[:, 1]) * size + c[:, 2]


def dilate(index: torch.Tensor, resolution: int, steps: int = 1) -> torch.Tensor:
    """Sorted unique linear indices of the cubes within Chebyshev distance ``steps``.

    Args:
        index: (M,) int64 linear indices (any order, duplicates allowed).
        resolution: r.
        steps: dilation radius in cubes (0 returns the sorted unique input).
    """
    r, n = int(resolution), int(steps)
    if n > 0 and r**3 <= _LUT_CELLS:
        # a box max-filter of a dense occupancy grid (one pass for all the steps)
        grid = torch.zeros(r**3, dtype=torch.float32, device=index.device)
        grid[index.long()] = 1.0
        grid = F.max_pool3d(grid.reshape(1, 1, r, r, r), 2 * n + 1, stride=1, padding=n)
        return torch.nonzero(grid.reshape(-1)).reshape(-1)
    out = torch.unique(index.long())
    for _ in range(n):
        lin, inside = _shifted(out, resolution, OFFSETS)
        out = torch.unique(lin[inside])
    return out


def neighbour_table(
    out_index: torch.Tensor,
    in_index: torch.Tensor,
    resolution: int,
    *,
    offsets: torch.Tensor = OFFSETS,
) -> torch.Tensor:
    """Rows of ``in_index`` holding each output cube's neighbours.

    Args:
        out_index: (M,) int64 linear indices of the output cubes.
        in_index: (K,) int64 *sorted* unique linear indices of the input rows.
        resolution: r.
        offsets: (T, 3) neighbour offsets (default: the 27 conv taps).

    Returns:
        (M, T) int64: the input row, or ``K`` where the neighbour is outside the grid
        (the zero row), or ``K + 1`` where it is inside the grid but not an input row
        (the background row).
    """
    r = int(resolution)
    k = in_index.numel()
    offsets = offsets.to(out_index.device).long()
    pad = int(offsets.abs().max()) if offsets.numel() else 0
    size = r + 2 * pad
    if size**3 <= _LUT_CELLS:
        # a lookup array over the grid padded by the largest offset: one gather per entry
        lut = torch.full((size, size, size), k, dtype=torch.long, device=out_index.device)
        lut[pad : pad + r, pad : pad + r, pad : pad + r] = k + 1
        lut = lut.reshape(-1)
        lut[_padded_linear(in_index, r, pad)] = torch.arange(k, device=lut.device)
        shift = (offsets[:, 0] * size + offsets[:, 1]) * size + offsets[:, 2]
        return lut[_padded_linear(out_index, r, pad)[:, None] + shift[None, :]]
    lin, inside = _shifted(out_index.long(), resolution, offsets)
    if k == 0:
        return torch.where(inside, k + 1, k)
    pos = torch.searchsorted(in_index, lin.clamp(min=0))
    pos_c = pos.clamp(max=k - 1)
    found = in_index[pos_c] == lin
    return torch.where(inside & found, pos_c, torch.where(inside, k + 1, k))


def _conv_weight(weight: torch.Tensor) -> torch.Tensor:
    """(C', C, 3, 3, 3) -> (27 C, C'): row ``t C + i`` holds ``weight[:, i, tap t]``."""
    c_out, c_in = weight.shape[:2]
    return weight.reshape(c_out, c_in, 27).permute(2, 1, 0).reshape(27 * c_in, c_out)


#: Bytes of one im2col block: (B, 27 C) gathered rows small enough to stay in cache
#: between the gather and its GEMM (one full (M, 27 C) gather is 2-3x slower here).
_BLOCK_BYTES = 1 << 20


def _block_rows(width: int, element_size: int) -> int:
    return max(16, _BLOCK_BYTES // (27 * width * element_size))


def _gather_mm(src, table, weight, out, *, bias=None):
    """``out = bias + src[table].reshape(M, 27 C) @ weight`` in row blocks.

    src (K', C); table (M, 27) int64 rows of src; weight (27 C, C''); out (M, C'').
    """
    m, c = table.shape[0], src.shape[1]
    flat = table.reshape(-1)
    step = _block_rows(c, src.element_size())
    buf = src.new_empty(min(m, step) * 27, c)
    for s in range(0, m, step):
        e = min(m, s + step)
        cols = torch.index_select(src, 0, flat[s * 27 : e * 27], out=buf[: (e - s) * 27])
        cols = cols.view(e - s, 27 * c)
        if bias is None:
            torch.mm(cols, weight, out=out[s:e])
        else:
            torch.addmm(bias, cols, weight, out=out[s:e])
    return out


def _gather_t_mm(src, table, grad):
    """``src[table].reshape(M, 27 C).T @ grad`` (27 C, C') in row blocks."""
    m, c = table.shape[0], src.shape[1]
    flat = table.reshape(-1)
    step = _block_rows(c, src.element_size())
    buf = src.new_empty(min(m, step) * 27, c)
    acc = src.new_zeros(27 * c, grad.shape[1])
    for s in range(0, m, step):
        e = min(m, s + step)
        cols = torch.index_select(src, 0, flat[s * 27 : e * 27], out=buf[: (e - s) * 27])
        acc.addmm_(cols.view(e - s, 27 * c).T, grad[s:e])
    return acc


class _SparseConv(torch.autograd.Function):
    """im2col in cache-sized row blocks: a gather of (B, 27 C) neighbour rows, one GEMM."""

    @staticmethod
    def forward(ctx, features, background, weight, bias, table, reverse):
        # features (K, C); background (C,); weight (C', C, 3, 3, 3); table (M, 27);
        # reverse (K, 27) or None: the output row reading input row j through tap t
        # (M = zero row, M + 1 = no such output row)
        c_out, c_in = weight.shape[:2]
        m = table.shape[0]
        padded = torch.cat((features, features.new_zeros(1, c_in), background[None, :]), dim=0)
        out = features.new_empty(m, c_out)
        _gather_mm(padded, table, _conv_weight(weight), out, bias=bias)
        ctx.save_for_backward(padded, weight, table, reverse)
        ctx.k = features.shape[0]
        return out

    @staticmethod
    def backward(ctx, grad_out):
        padded, weight, table, reverse = ctx.saved_tensors
        k = ctx.k
        c_out, c_in = weight.shape[:2]
        m = table.shape[0]
        grad_out = grad_out.contiguous()
        need_f, need_bg, need_w, need_b = ctx.needs_input_grad[:4]
        grad_features = grad_background = grad_weight = grad_bias = None
        if need_w:
            grad_w = _gather_t_mm(padded, table, grad_out).reshape(27, c_in, c_out)
            grad_weight = grad_w.permute(2, 1, 0).reshape(c_out, c_in, 3, 3, 3)
        if need_f and reverse is not None:
            # transposed conv as im2col over the output rows: (K, 27 C') @ (27 C', C)
            go = torch.cat((grad_out, grad_out.new_zeros(2, c_out)), dim=0)
            w_t = weight.reshape(c_out, c_in, 27).permute(2, 0, 1).reshape(27 * c_out, c_in)
            grad_features = _gather_mm(go, reverse, w_t, grad_out.new_empty(k, c_in))
        elif need_f:
            g = (grad_out @ _conv_weight(weight).T).reshape(m * 27, c_in)
            grad_padded = torch.zeros_like(padded).index_add_(0, table.reshape(-1), g)
            grad_features = grad_padded[:k]
        if need_bg:
            # per tap, the sum of grad_out over the rows reading the background there
            sums = (table == k + 1).to(grad_out.dtype).T @ grad_out  # (27, C')
            grad_background = torch.einsum("to,oit->i", sums, weight.reshape(c_out, c_in, 27))
        if need_b:
            grad_bias = grad_out.sum(dim=0)
        return grad_features, grad_background, grad_weight, grad_bias, None, None


def sparse_conv3d(
    features: torch.Tensor,
    table: torch.Tensor,
    weight: torch.Tensor,
    bias: torch.Tensor | None = None,
    *,
    background: torch.Tensor | None = None,
    reverse: torch.Tensor | None = None,
) -> torch.Tensor:
    """3x3x3 convolution (stride 1, zero padding 1) evaluated at chosen output cubes.

    Args:
        features: (K, C) float input features, one row per input cube (sorted index order).
        table: (M, 27) int64 from ``neighbour_table(out_index, in_index, r)``.
        weight: (C', C, 3, 3, 3) as in ``nn.Conv3d``.
        bias: (C',) or None.
        background: (C,) value of the input at in-grid cubes that are not input rows
            (default zero).

    Returns:
        (M, C') float: exactly the dense ``F.conv3d(grid, weight, bias, padding=1)`` at the
        output cubes, where ``grid`` holds ``features`` at the input cubes, ``background``
        elsewhere inside the grid.

    Raises:
        ValueError: on mismatched shapes.
    """
    if weight.dim() != 5 or tuple(weight.shape[2:]) != (3, 3, 3):
        raise ValueError(f"weight must be (C', C, 3, 3, 3), got {tuple(weight.shape)}")
    if features.dim() != 2 or features.shape[1] != weight.shape[1]:
        raise ValueError(
            f"features (K, C) must match weight C={weight.shape[1]}, got {tuple(features.shape)}"
        )
    if table.dim() != 2 or table.shape[1] != 27:
        raise ValueError(f"table must be (M, 27), got {tuple(table.shape)}")
    if bias is None:
        bias = features.new_zeros(weight.shape[0])
    if background is None:
        background = features.new_zeros(weight.shape[1])
    return _SparseConv.apply(features, background, weight, bias, table, reverse)

"""The encoder's point MLP and its max over each point's neighbours, in point blocks.

``point_mlp_max(offsets, linears, slope)`` is ``mlp(offsets).amax(dim=1)`` where ``mlp`` is the
encoder's Linear / LeakyReLU stack without its last bias and activation (``network.py`` adds
them after the max: both are monotonic per channel). Autograd over the plain stack runs every
layer and its elementwise backward over all ``N (k - 1)`` rows at once, out of cache, plus a
zero-filled ``(N, k - 1, W)`` max backward; here each block of points runs through all the
layers while its rows are in cache, its activations kept for a backward that runs block by
block too, and the max's backward is a boolean mask of where each point's maximum is. At
16384 points and one thread on this project's 2-core CPU, forward and backward take 0.21 s
against 0.37-0.40 s (docs/training.md). The values and gradients equal autograd's (float
rounding aside; ties in the max share the gradient, as ``amax``'s do;
tests/test_point_mlp.py).

The offsets get no gradient (they come from the neighbour search, outside autograd). Under
autocast the weights are cast to the autocast dtype before the function, as ``nn.Linear``
casts them, and autograd's cast brings the gradients back in the weights' dtype.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

__all__ = ["point_mlp_max"]

#: Points per block: (points x (k - 1)) rows of width W per activation, a few MB at the
#: defaults (k = 8, W = 64), which each layer and its backward read from cache.
BLOCK_POINTS = 1024


def _dtype(device_type: str) -> torch.dtype | None:
    """The autocast dtype where autocast is on for the device type, else None."""
    if torch.is_autocast_enabled(device_type):
        return torch.get_autocast_dtype(device_type)
    return None


def _hidden(x: torch.Tensor, params, slope: float, kept, rows: slice) -> list[torch.Tensor]:
    """The hidden layers' activations of rows ``x``, written to ``kept[i][rows]``:
    [x, h_1, ..., h_{L-1}]."""
    acts = [x]
    for w, b, buf in zip(params[0:-1:2], params[1:-1:2], kept, strict=True):
        acts.append(F.leaky_relu_(torch.addmm(b, acts[-1], w.T, out=buf[rows]), slope))
    return acts


def _weight_grad(g: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    """``g.T @ a``; for a narrow ``a`` (the 3 offset columns) as ``(a.T @ g).T``, which BLAS
    runs several times faster than a product with 3 output columns."""
    return (a.T @ g).T if a.shape[1] < 8 else g.T @ a


class _PointMLPMax(torch.autograd.Function):
    @staticmethod
    def forward(ctx, offsets, slope, *work):
        n, j, _ = offsets.shape
        x_all = offsets.to(work[0].dtype).contiguous()
        w_last = work[-1]
        out = x_all.new_empty(n, w_last.shape[0])
        # for the backward, the activations and where each point's max is (ties share the
        # gradient, as amax's do); without one, a block's buffers only
        keep = any(ctx.needs_input_grad[2:])
        rows = n * j if keep else min(n, BLOCK_POINTS) * j
        kept = [x_all.new_empty(rows, w.shape[0]) for w in work[0:-1:2]]
        top = torch.empty(n if keep else 0, j, w_last.shape[0], dtype=torch.bool,
                          device=offsets.device)
        with torch.autocast(offsets.device.type, enabled=False):
            for s in range(0, n, BLOCK_POINTS):
                e = min(n, s + BLOCK_POINTS)
                at = slice(s * j, e * j) if keep else slice(0, (e - s) * j)
                h = _hidden(x_all[s:e].reshape(-1, 3), work, slope, kept, at)
                z = (h[-1] @ w_last.T).view(e - s, j, -1)
                torch.amax(z, dim=1, out=out[s:e])
                if keep:
                    torch.eq(z, out[s:e, None, :], out=top[s:e])
        ctx.save_for_backward(x_all, top, *work, *(kept if keep else ()))
        ctx.slope, ctx.n_params = slope, len(work)
        return out

    @staticmethod
    def backward(ctx, grad):
        x_all, top, *rest = ctx.saved_tensors
        work, kept = rest[: ctx.n_params], rest[ctx.n_params :]
        slope = ctx.slope
        n, j, _ = x_all.shape
        grads = [torch.zeros_like(p) for p in work]
        grad = grad.to(x_all.dtype).contiguous()
        with torch.autocast(x_all.device.type, enabled=False):
            for s in range(0, n, BLOCK_POINTS):
                e = min(n, s + BLOCK_POINTS)
                acts = [x_all[s:e].reshape(-1, 3)] + [a[s * j : e * j] for a in kept]
                # the max's gradient, shared among a point's tied neighbours
                mask = top[s:e]
                share = grad[s:e] / mask.sum(dim=1)
                g = (mask * share[:, None, :]).view(-1, grad.shape[1])
                grads[-1] += _weight_grad(g, acts[-1])
                for layer in range(len(acts) - 1, 0, -1):  # acts[layer] = h_layer
                    g = g @ work[2 * layer]
                    g = torch.ops.aten.leaky_relu_backward(g, acts[layer], slope, True)
                    grads[2 * layer - 2] += _weight_grad(g, acts[layer - 1])
                    grads[2 * layer - 1] += g.sum(dim=0)
        return (None, None, *grads)


def point_mlp_max(offsets: torch.Tensor, linears: list[nn.Linear], slope: float) -> torch.Tensor:
    """``max_j mlp(offsets[:, j])`` per point and channel.

    Args:
        offsets: (N, J, 3) neighbour offsets (J >= 1; no gradient flows to them).
        linears: the MLP's Linear layers; a LeakyReLU of ``slope`` follows every one but the
            last, whose bias is not applied.
        slope: the LeakyReLU's negative slope (>= 0: a hidden unit is active where its output
            is positive).

    Returns:
        (N, W_out): in the autocast dtype where autocast is on, else the weights' dtype.
    """
    params = []
    for lin in linears[:-1]:
        params += [lin.weight, lin.bias]
    params.append(linears[-1].weight)
    dtype = _dtype(offsets.device.type)
    if dtype is not None:  # a differentiable cast: autograd brings the gradients back
        params = [p.to(dtype) for p in params]
    return _PointMLPMax.apply(offsets.detach(), float(slope), *params)

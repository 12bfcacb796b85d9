"""The encoder's point MLP and its max over each point's neighbours, in point blocks.

``point_mlp_max(offsets, linears, slope)`` is ``mlp(offsets).amax(dim=1)`` where ``mlp`` is the
encoder's Linear / LeakyReLU stack without its last bias and activation (``network.py`` adds
them after the max: both are monotonic per channel). Autograd over the plain stack keeps
every ``(N (k - 1), W)`` activation of an item, runs its elementwise backward over them in
memory and a zero-filled max backward; here the forward runs in blocks of points and keeps
only where each point's maximum is (a boolean mask), and the backward recomputes one block's
activations and runs its backward while they are in cache. At 16384 points on this project's
2-core CPU, forward and backward take 0.20-0.32 s against 0.37-0.56 s with one thread and
0.16-0.22 s against 0.21-0.28 s with two (docs/training.md). The values and gradients equal
autograd's (float rounding of the blocked sums aside; ties in the max share the gradient, as
``amax``'s do; tests/test_point_mlp.py).

The offsets get no gradient (they come from the neighbour search, outside autograd). Under
autocast the products run in the autocast dtype, as ``nn.Linear`` would, and the gradients
come back in the weights' dtype.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

__all__ = ["point_mlp_max"]

#: Points per block: (points x (k - 1)) rows of width W per activation, a few MB at the
#: defaults (k = 8, W = 64): the recomputed activations are reused from cache.
BLOCK_POINTS = 1024


def _dtype() -> torch.dtype | None:
    for dev in ("cpu", "cuda"):
        if torch.is_autocast_enabled(dev):
            return torch.get_autocast_dtype(dev)
    return None


def _hidden(x: torch.Tensor, params, slope: float) -> list[torch.Tensor]:
    """The hidden layers' activations of rows ``x``: [x, h_1, ..., h_{L-1}]."""
    acts = [x]
    for w, b in zip(params[0:-1:2], params[1:-1:2], strict=True):
        acts.append(F.leaky_relu_(torch.addmm(b, acts[-1], w.T), slope))
    return acts


def _weight_grad(g: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    """``g.T @ a``; for a narrow ``a`` (the 3 offset columns) as ``(a.T @ g).T``, which BLAS
    runs several times faster than a product with 3 output columns."""
    return (a.T @ g).T if a.shape[1] < 8 else g.T @ a


class _PointMLPMax(torch.autograd.Function):
    @staticmethod
    def forward(ctx, offsets, slope, dtype, *params):
        n, j, _ = offsets.shape
        work = tuple(p.to(dtype) for p in params) if dtype is not None else params
        x_all = offsets.to(work[0].dtype).contiguous()
        w_last = work[-1]
        out = x_all.new_empty(n, w_last.shape[0])
        # where each point's max is, as a mask (ties share the gradient, as amax's do)
        top = torch.empty(n, j, w_last.shape[0], dtype=torch.bool, device=offsets.device)
        with torch.autocast(offsets.device.type, enabled=False):
            for s in range(0, n, BLOCK_POINTS):
                e = min(n, s + BLOCK_POINTS)
                h = _hidden(x_all[s:e].reshape(-1, 3), work, slope)[-1]
                z = (h @ w_last.T).view(e - s, j, -1)
                torch.amax(z, dim=1, out=out[s:e])
                torch.eq(z, out[s:e, None, :], out=top[s:e])
        ctx.save_for_backward(x_all, top, *work)
        ctx.slope = slope
        ctx.dtypes = [p.dtype for p in params]
        return out

    @staticmethod
    def backward(ctx, grad):
        x_all, top, *work = ctx.saved_tensors
        slope = ctx.slope
        n, j, _ = x_all.shape
        grads = [torch.zeros_like(p) for p in work]
        grad = grad.to(x_all.dtype).contiguous()
        with torch.autocast(x_all.device.type, enabled=False):
            for s in range(0, n, BLOCK_POINTS):
                e = min(n, s + BLOCK_POINTS)
                acts = _hidden(x_all[s:e].reshape(-1, 3), work, slope)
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
        return (None, None, None, *(g.to(dt) for g, dt in zip(grads, ctx.dtypes, strict=True)))


def point_mlp_max(offsets: torch.Tensor, linears: list[nn.Linear], slope: float) -> torch.Tensor:
    """``max_j mlp(offsets[:, j])`` per point and channel.

    Args:
        offsets: (N, J, 3) neighbour offsets (J >= 1; no gradient flows to them).
        linears: the MLP's Linear layers; a LeakyReLU of ``slope`` follows every one but the
            last, whose bias is not applied.
        slope: the LeakyReLU's negative slope (> 0).

    Returns:
        (N, W_out): in the autocast dtype where autocast is on, else the weights' dtype.
    """
    params = []
    for lin in linears[:-1]:
        params += [lin.weight, lin.bias]
    params.append(linears[-1].weight)
    return _PointMLPMax.apply(offsets.detach(), float(slope), _dtype(), *params)

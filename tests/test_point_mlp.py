"""The encoder's blocked point MLP + max (model/point_mlp.py) against autograd over the plain
Linear / LeakyReLU stack: same values, same weight gradients, ties included."""

import pytest
import torch
from torch import nn
from torch.nn import functional as F

from nerve_cad.model import point_mlp
from nerve_cad.model.point_mlp import point_mlp_max

SLOPE = 0.2


def _linears(layers, width, seed):
    torch.manual_seed(seed)
    dims = [3] + [width] * layers
    return [nn.Linear(dims[i], dims[i + 1]).double() for i in range(layers)]


def _reference(offsets, linears):
    h = offsets
    for lin in linears[:-1]:
        h = F.leaky_relu(lin(h), SLOPE)
    return F.linear(h, linears[-1].weight).amax(dim=1)


def _offsets(n, j, seed, ties=True):
    g = torch.Generator().manual_seed(seed)
    off = torch.randn(n, j, 3, generator=g, dtype=torch.float64)
    if ties:  # duplicated neighbours: exact ties in the max, which share the gradient
        off[::7, 1] = off[::7, 0]
        off[::11, 2:] = off[::11, 1:2]
    return off


def _grads(linears, out, seed):
    probe = torch.randn(out.shape, generator=torch.Generator().manual_seed(seed),
                        dtype=out.dtype)
    params = [p for lin in linears for p in lin.parameters()]
    got = torch.autograd.grad((out * probe).sum(), params, allow_unused=True)
    return [g if g is not None else torch.zeros_like(p) for g, p in zip(got, params, strict=True)]


@pytest.mark.parametrize("layers", [1, 2, 4])
def test_values_and_weight_gradients_equal_autograd(layers, monkeypatch):
    monkeypatch.setattr(point_mlp, "BLOCK_POINTS", 64)  # several blocks and a short last one
    linears = _linears(layers, 12, seed=layers)
    off = _offsets(300, 7, seed=1)
    got = point_mlp_max(off, linears, SLOPE)
    want = _reference(off, linears)
    torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)
    g_got, g_want = _grads(linears, got, 2), _grads(linears, want, 2)
    # the last layer's bias takes no part (it is added after the max)
    assert float(g_want[-1].abs().max()) == 0.0
    for a, b in zip(g_got[:-1], g_want[:-1], strict=True):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-10)


def test_gradcheck_of_the_weights():
    linears = _linears(3, 5, seed=3)
    off = _offsets(20, 4, seed=4, ties=False)
    flat = [p for lin in linears[:-1] for p in (lin.weight, lin.bias)] + [linears[-1].weight]
    inputs = tuple(p.detach().clone().requires_grad_(True) for p in flat)
    assert torch.autograd.gradcheck(
        lambda *ps: point_mlp._PointMLPMax.apply(off, SLOPE, *ps), inputs)


def test_offsets_get_no_gradient_and_autocast_runs_in_bfloat16():
    linears = [lin.float() for lin in _linears(4, 16, seed=5)]
    off = _offsets(200, 7, seed=6).float().requires_grad_(True)
    full = point_mlp_max(off, linears, SLOPE)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        low = point_mlp_max(off, linears, SLOPE)
    assert low.dtype == torch.bfloat16
    torch.testing.assert_close(low.float(), full.detach(), rtol=0.05, atol=0.05)
    low.float().sum().backward()
    assert off.grad is None
    assert all(lin.weight.grad.dtype == torch.float32 for lin in linears)
    assert all(torch.isfinite(lin.weight.grad).all() for lin in linears)


def test_without_gradients_the_values_are_equal(monkeypatch):
    monkeypatch.setattr(point_mlp, "BLOCK_POINTS", 50)
    linears = _linears(4, 8, seed=7)
    off = _offsets(230, 7, seed=8)
    with torch.no_grad():
        got = point_mlp_max(off, linears, SLOPE)
        want = _reference(off, linears)
    torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)
    assert not got.requires_grad

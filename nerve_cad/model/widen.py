"""A trained network made wider without changing what it computes (Net2WiderNet).

``train --init WEIGHTS --width W`` with W above the file's width starts from the file's
network widened to W: every hidden unit of the wider network is a copy of one trained
unit (the first ``w`` are the trained units themselves, the others copies of units drawn at
random), with the trained unit's incoming weights and bias, and every unit that reads copies
of one unit reads each with the trained weight divided by the number of copies. Each layer
of the network (linear layers, 3x3x3 convolutions, LeakyReLU, the max over the neighbours,
the mean into cubes, the orientation decoder's concatenation) acts on each channel apart or
linearly, so the wider network's outputs are the trained one's. A copy's incoming weights
then get a little noise (``noise`` times the layer's weight spread), without which two
copies would get the same gradients and stay the same unit; the outputs move a little.

The layers' roles are read from ``NerveNet``: the encoder's first layer reads the 3
offsets, each decoder's last layer writes its outputs (1 or 3), the orientation decoder's
first layer reads ``[f, f_nb, onehot(a)]`` (two blocks of the feature width and 3); the
encoder's position weights (``NerveConfig.position_input``) write its features.

``train --init WEIGHTS --position-input`` starts from the file's network with the position
input added at zero weights (``with_position_input``): the same outputs, to be trained.
"""

from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

import torch
from torch import nn

from .network import NerveNet

__all__ = ["widen", "with_position_input"]


class _Map(NamedTuple):
    """Which trained unit each wider unit copies (index), and the weight a reader of the
    wider units gives each (scale: 1 / the copies of its unit)."""

    index: torch.Tensor
    scale: torch.Tensor

    @classmethod
    def draw(cls, old: int, new: int, gen: torch.Generator) -> _Map:
        """The first ``old`` wider units are the trained ones, the rest drawn at random."""
        index = torch.cat((torch.arange(old), torch.randint(0, old, (new - old,), generator=gen)))
        copies = torch.bincount(index, minlength=old).to(torch.float32)
        return cls(index, 1.0 / copies[index])


class _Widener:
    def __init__(self, old: int, new: int, noise: float, seed: int):
        self.old, self.new, self.noise = old, new, noise
        self.gen = torch.Generator().manual_seed(int(seed))

    def layer(self, src, dst, in_map, out_map):
        """Copy ``src`` (Linear or Conv3d) into the wider ``dst``: ``in_map`` / ``out_map``
        (``_Map``, or None for an input or output that keeps its size)."""
        w = src.weight.detach()
        if in_map is not None:
            w = w[:, in_map.index] * in_map.scale.view(1, -1, *([1] * (w.dim() - 2)))
        b = src.bias.detach()
        if out_map is not None:
            w, b = w[out_map.index].clone(), b[out_map.index].clone()
            copies = torch.arange(len(out_map.index)) >= self.old
            if self.noise > 0 and copies.any():
                shape = w[copies].shape
                jitter = torch.randn(shape, generator=self.gen) * (self.noise * w.std())
                w[copies] += jitter
        with torch.no_grad():
            dst.weight.copy_(w)
            dst.bias.copy_(b)

    def new_map(self) -> _Map:
        return _Map.draw(self.old, self.new, self.gen)


def _like(model: NerveNet, config) -> NerveNet:
    """A new network of ``config`` with ``model``'s mode, thresholds and passes."""
    new = NerveNet(config, mode=model.mode)
    new.threshold, new.low_threshold = model.threshold, model.low_threshold
    new.passes = model.passes
    return new


def _linears(seq: nn.Sequential) -> list[nn.Linear]:
    return [m for m in seq if isinstance(m, nn.Linear)]


def _chain(wd: _Widener, src: list, dst: list, in_map, *, last_out: bool):
    """Widen a chain of layers whose hidden units all have the feature width; returns the
    last layer's output mapping (None when ``last_out`` is False: the chain's outputs keep
    their size)."""
    for i, (s, d) in enumerate(zip(src, dst, strict=True)):
        out_map = wd.new_map() if (i < len(src) - 1 or last_out) else None
        wd.layer(s, d, in_map, out_map)
        in_map = out_map
    return in_map


def widen(model: NerveNet, width: int, *, noise: float = 0.01, seed: int = 0) -> NerveNet:
    """The network of ``model`` at feature width ``width`` (at least the model's), computing
    the same outputs up to the symmetry-breaking ``noise`` (0: the same to float rounding).

    The returned model has ``model``'s mode, threshold, low threshold and passes.
    """
    old = model.config.width
    if width < old:
        raise ValueError(f"cannot narrow a width-{old} network to {width}")
    wide = _like(model, replace(model.config, width=int(width)))
    wd = _Widener(old, int(width), float(noise), seed)
    feat = _chain(wd, _linears(model.encoder), _linears(wide.encoder), None, last_out=True)
    if model.config.position_input:  # added to the encoder's output units: copied with them
        with torch.no_grad():
            wide.encoder_position.weight.copy_(model.encoder_position.weight[feat.index])
    for s, d in zip(model.convs, wide.convs, strict=True):
        out_map = wd.new_map()
        wd.layer(s, d, feat, out_map)
        feat = out_map
    for name in ("occupancy", "position"):
        _chain(wd, _linears(getattr(model, name)), _linears(getattr(wide, name)), feat,
               last_out=False)
    # the orientation decoder reads [f, f_nb, onehot(a)]: two blocks of features, three more
    both = _Map(torch.cat((feat.index, feat.index + old, torch.arange(3) + 2 * old)),
                torch.cat((feat.scale, feat.scale, torch.ones(3))))
    _chain(wd, _linears(model.orientation), _linears(wide.orientation), both, last_out=False)
    return wide


def with_position_input(model: NerveNet) -> NerveNet:
    """``model`` made to read each point's place in its cube (``NerveConfig.position_input``)
    through new weights that start at zero: its outputs are unchanged until training moves
    them. A model that reads it already is returned as it is."""
    if model.config.position_input:
        return model
    grown = _like(model, replace(model.config, position_input=True))
    missing, unexpected = grown.load_state_dict(model.state_dict(), strict=False)
    assert missing == ["encoder_position.weight"] and not unexpected, (missing, unexpected)
    with torch.no_grad():
        grown.encoder_position.weight.zero_()
    return grown.to(next(model.parameters()).device)

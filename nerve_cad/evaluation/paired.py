"""Two evaluations of the same items, compared item by item.

A change to the model or the back end moves every item's figures a little: on the 64 real
val parts, 3 test-time passes in place of 4 moved the mean fitted HD by +0.004 with 32 parts
better and 32 worse (docs/benchmarks.md). Whether a change does more than that is read
from the paired differences (B - A) over the items that both evaluations scored: their
mean, a bootstrap interval of the mean (items resampled with replacement, seeded), and how
many items got better or worse.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from .evaluate import FIGURES

__all__ = ["LOWER_IS_BETTER", "PairedFigure", "paired_figures"]

#: Figures where a smaller value is the better one (distances); the rest are shares.
LOWER_IS_BETTER = frozenset({"cd_nerve", "hd_nerve", "cd_mean", "hd", "point_distance"})


class PairedFigure(NamedTuple):
    """One figure over the n items both evaluations have it for: the means of A and B, the
    mean of B - A and its bootstrap interval (low, high), and the items where B is better,
    worse or the same (by the figure's direction, ``LOWER_IS_BETTER``)."""

    group: str
    name: str
    n: int
    mean_a: float
    mean_b: float
    diff: float
    low: float
    high: float
    better: int
    worse: int
    same: int


def _values(items: Sequence[dict], group: str, name: str) -> dict[str, float]:
    """{item id: figure} of the items that have it (evaluated, not NaN)."""
    out = {}
    for it in items:
        g = it.get(group)
        if it.get("status") in ("ok", "partial") and g and g.get(name) is not None:
            v = float(g[name])
            if not math.isnan(v):
                out[str(it["id"])] = v
    return out


def paired_figures(a_items: Sequence[dict], b_items: Sequence[dict],
                   figures: Sequence[tuple[str, str]] = FIGURES, *, resamples: int = 10000,
                   confidence: float = 0.95, seed: int = 0) -> list[PairedFigure]:
    """Paired differences of two evaluations' items (the ``items`` of ``nerve-cad evaluate
    --json``: dicts with ``id``, ``status`` and a dict per figure group).

    Returns one ``PairedFigure`` per figure that both have for at least one item, in the
    order of ``figures``.

    Raises:
        ValueError: no item id in common, or ``confidence`` not in (0, 1).
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    ids_a = {str(it["id"]) for it in a_items}
    if not ids_a & {str(it["id"]) for it in b_items}:
        raise ValueError("the two evaluations have no item in common; evaluate the same "
                         "dataset and split")
    rng = np.random.default_rng(seed)
    out = []
    for group, name in figures:
        va, vb = _values(a_items, group, name), _values(b_items, group, name)
        ids = sorted(set(va) & set(vb))
        if not ids:
            continue
        a = np.array([va[i] for i in ids])
        b = np.array([vb[i] for i in ids])
        d = b - a
        means = d[rng.integers(0, d.size, (int(resamples), d.size))].mean(axis=1)
        tail = 50.0 * (1.0 - confidence)
        low, high = np.percentile(means, [tail, 100.0 - tail])
        gain = -d if name in LOWER_IS_BETTER else d
        out.append(PairedFigure(group, name, len(ids), float(a.mean()), float(b.mean()),
                                float(d.mean()), float(low), float(high),
                                int((gain > 0).sum()), int((gain < 0).sum()),
                                int((gain == 0).sum())))
    return out

"""Round-trip figures of output curves against a source part's sharp curves (numpy only).

The computation behind ``nerve-cad roundtrip`` and the oracle round trip
(``benchmarks/oracle_roundtrip.py``): both curve sets are sampled uniformly by arc length
(step ``S``) in a frame (normally the source's bounding box, centre at the origin, largest
side spanning [-1, 1]: ``constants.ROUNDTRIP_HALF_EXTENT``), then

- ``cd_nerve``: NerVE's Chamfer distance, ``mean(d_so^2) + mean(d_os^2)``;
- ``cd_mean``: ``(mean(d_so) + mean(d_os)) / 2``;
- ``hd_nerve``: NerVE's Hausdorff distance, ``(max(d_so) + max(d_os)) / 2``;
- ``hd``: the true Hausdorff distance, ``max(max(d_so), max(d_os))``;
- ``recall`` / ``precision``: shares of source / output samples within the tolerance;
- ``curves_found``: source curves all of whose samples are within the tolerance of the
  output, and output curves all of whose samples are within it of the source;
- ``types``: whether the curves came back as what they are (``type_figures``): for each
  source curve type, the shares of its samples whose nearest output sample (within the
  tolerance) lies on a Line, a Circle (full or arc), an Ellipse or a BSpline, or that are
  missed; ``agreement``, the share of the covered source samples whose nearest output curve
  is of their own curve's type, and ``output_agreement``, the same from the output's side;
- ``pieces``: how many output curves each source curve comes back as (``piece_figures``):
  one line cut into three lines is three pieces, though its samples are all covered.

``d_so`` is the distance from each source sample to the nearest output sample, ``d_os`` the
reverse. With cube edge ``l = 2 / r`` the defaults are step ``l / 10`` and tolerance
``l / 2`` (``constants.ROUNDTRIP_STEP_CUBES``, ``ROUNDTRIP_TOLERANCE_CUBES``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .. import constants
from ..errors import NerveInputError
from ..values.curves import curve_type_name, transform_curve
from . import metrics

__all__ = [
    "TYPE_ORDER",
    "type_counts",
    "ordered_counts",
    "sample_in_frame",
    "compare_curves",
    "type_figures",
    "piece_figures",
    "sampling_step",
    "MIN_STEP",
]

#: Order of curve type names in the count dicts.
TYPE_ORDER = ("Line", "Circle", "Arc", "Ellipse", "BSpline", "Other")


def ordered_counts(counts) -> dict[str, int]:
    """Plain {type name: int} of a mapping, in ``TYPE_ORDER`` then alphabetical order."""
    d = {str(k): int(v) for k, v in dict(counts).items()}
    keys = [k for k in TYPE_ORDER if k in d] + sorted(k for k in d if k not in TYPE_ORDER)
    return {k: d[k] for k in keys}


def counts_text(counts) -> str:
    """"Line 32, Circle 8, Arc 7" for people; where there are arcs, says that a STEP file
    (and so ``inspect``, ``roundtrip`` and FreeCAD) counts them as trimmed circles."""
    d = ordered_counts(counts)
    text = ", ".join(f"{k} {v}" for k, v in d.items())
    if d.get("Arc"):
        text += f"; in the STEP file {d.get('Circle', 0) + d['Arc']} Circle, arcs being trimmed "
        text += "circles"
    return text


def type_counts(names) -> dict[str, int]:
    """Counts of curve type names, in ``TYPE_ORDER`` then alphabetical order."""
    d: dict[str, int] = {}
    for n in names:
        d[n] = d.get(n, 0) + 1
    return ordered_counts(d)


#: Finest sampling step (frame units; the part's box spans 1.8): ~10^5 samples per unit of
#: curve length. Finer ones (a --step 1e-9 or --resolution 10^9) ask for many GiB.
MIN_STEP = 1e-5


def sampling_step(resolution: int, step: float | None = None) -> float:
    """The sampling step: ``step``, or ``ROUNDTRIP_STEP_CUBES`` cube edges at ``resolution``.

    Raises:
        NerveInputError: the step is below ``MIN_STEP``.
    """
    step = float(step) if step is not None else constants.ROUNDTRIP_STEP_CUBES * 2.0 / resolution
    if not step >= MIN_STEP:
        raise NerveInputError(None, f"sampling step {step:g} (frame units, from --step or "
                              f"--resolution) is below {MIN_STEP:g}: the samples would not fit "
                              "in memory; use a coarser --step or a smaller --resolution")
    return step


def sample_in_frame(curves: Sequence, frame, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Samples of every curve mapped into ``frame``.

    Args:
        curves: curve values in model coordinates.
        frame: ``nerve_cad.values.frame.Frame``.
        step: arc-length step in frame units.

    Returns:
        ((K, 3) float64 samples, (K,) int64 index of the curve of each sample).

    Raises:
        ValueError: no curves.
    """
    if not len(curves):
        raise ValueError("no curves to sample")
    inv = 1.0 / frame.scale
    pts, owner = [], []
    for i, c in enumerate(curves):
        p = np.asarray(transform_curve(c, inv, -frame.center * inv).sample(step), np.float64)
        pts.append(p)
        owner.append(np.full(len(p), i, dtype=np.int64))
    return np.concatenate(pts), np.concatenate(owner)


def type_figures(source_types: np.ndarray, d_so: np.ndarray, near_types: np.ndarray,
                 output_types: np.ndarray, d_os: np.ndarray, near_source_types: np.ndarray,
                 tolerance: float) -> dict:
    """The ``types`` entry of ``compare_curves``, from per-sample type names.

    Args:
        source_types: (K,) the type of each source sample's curve; d_so: (K,) its distance
            to the output; near_types: (K,) the type of the output curve nearest to it.
        output_types, d_os, near_source_types: the same from the output samples' side.
        tolerance: a sample farther than this is missed (source) or off the source (output).

    Returns:
        {"agreement", "output_agreement", "by_source": {TYPE: {"share": share of the
        source samples, "Line", "Circle", "Ellipse", "BSpline", "missed": shares of this
        type's samples}}} (agreements None when nothing is covered).
    """
    out_names = [t for t in TYPE_ORDER if t not in ("Arc", "Other")]
    hit = d_so <= tolerance
    on = d_os <= tolerance
    by_source = {}
    for t in [t for t in TYPE_ORDER if t in set(source_types)]:
        mine = source_types == t
        row = {"share": float(mine.mean())}
        for o in out_names:
            row[o] = float(np.mean(mine & hit & (near_types == o)) / mine.mean())
        row["missed"] = float(np.mean(mine & ~hit) / mine.mean())
        by_source[t] = row

    def agree(a, b, ok):
        return float(np.mean(a[ok] == b[ok])) if ok.any() else None

    return {"agreement": agree(source_types, near_types, hit),
            "output_agreement": agree(output_types, near_source_types, on),
            "by_source": by_source}


def piece_figures(source_owner: np.ndarray, near_owner: np.ndarray, covered: np.ndarray,
                  min_samples: int, curve_types: np.ndarray | None = None) -> dict:
    """The ``pieces`` entry of ``compare_curves``: into how many output curves each source
    curve that came back is cut.

    A source curve came back when at least half of its samples are covered. A piece of it
    is an output curve that is the nearest one to at least ``min_samples`` of its covered
    inner samples, or to half of them when it has fewer (so that a short curve counts one
    piece); a curve that came back counts at least one piece. Inner samples are those at
    least ``min_samples`` samples (a quarter of the curve, if less) from either end: where
    two curves meet at a corner or run into each other tangentially (a line into a
    fillet), the output curve on either side is within the tolerance of the other's end,
    and that is no cut.

    Args:
        source_owner: (K,) the source curve of each source sample, each curve's samples
            in order along it and one curve after another (``sample_in_frame``).
        near_owner: (K,) the output curve nearest to each source sample.
        covered: (K,) bool, the sample is within the tolerance of the output.
        min_samples: samples that make a piece (a cube edge's worth, say).
        curve_types: (C,) each source curve's type name, for ``by_source``.

    Returns:
        {"mean": mean pieces per source curve that came back, "one_piece": share of them
        that came back as one output curve, "curves": how many came back} (mean and
        one_piece None when none did); with ``curve_types`` also "by_source": {TYPE: the
        same three for that type's curves}.
    """
    total = np.bincount(source_owner)
    back = np.flatnonzero(2 * np.bincount(source_owner[covered], minlength=len(total)) >= total)
    rank = np.arange(len(source_owner)) - (np.cumsum(total) - total)[source_owner]
    margin = np.minimum(min_samples, total // 4)[source_owner]
    inner = (rank >= margin) & (total[source_owner] - 1 - rank >= margin)
    keep = covered & inner & np.isin(source_owner, back)
    held = np.bincount(source_owner[keep], minlength=len(total))
    per_curve = np.zeros(0, dtype=np.int64)
    if len(back):
        pairs, counts = np.unique(np.stack([source_owner[keep], near_owner[keep]], axis=1),
                                  axis=0, return_counts=True)
        piece = counts >= np.minimum(min_samples, np.maximum(held[pairs[:, 0]] // 2, 1))
        per_curve = np.maximum(np.bincount(pairs[piece, 0], minlength=len(total))[back], 1)

    def figures(n):
        if not len(n):
            return {"mean": None, "one_piece": None, "curves": 0}
        return {"mean": float(n.mean()), "one_piece": float(np.mean(n == 1)),
                "curves": int(len(n))}

    report = figures(per_curve)
    if curve_types is not None:
        types = np.asarray(curve_types)[back] if len(per_curve) else np.zeros(0, str)
        report["by_source"] = {t: figures(per_curve[types == t])
                               for t in TYPE_ORDER if t in set(curve_types)}
    return report


def _type_names(curves: Sequence, given: Sequence[str] | None) -> np.ndarray:
    """Each curve's type name: ``given`` (e.g. a STEP file's edge kinds), else the curve
    value's (``curve_type_name``); an arc is a Circle either way."""
    names = [str(k) for k in given] if given is not None else [curve_type_name(c) for c in curves]
    return np.array(["Circle" if n == "Arc" else n for n in names])


def compare_curves(
    source_curves: Sequence,
    output_curves: Sequence,
    frame,
    *,
    resolution: int = 32,
    tolerance: float | None = None,
    step: float | None = None,
    details: bool = False,
    source_types: Sequence[str] | None = None,
    output_types: Sequence[str] | None = None,
) -> dict:
    """The round-trip figures of ``output_curves`` against ``source_curves`` in ``frame``.

    Args:
        source_curves: the reference (sharp) curves, model coordinates.
        output_curves: the curves to evaluate, model coordinates.
        frame: the comparison frame (``Frame``; figures are in its units).
        resolution: r; cube edge ``l = 2 / r`` sets the default step and tolerance.
        tolerance: recall/precision distance in frame units (default ``l / 2``).
        step: sampling step in frame units (default ``l / 10``).
        details: also return ``"per_curve"``: for each source curve and each output curve
            its largest distance to the other set (frame units).
        source_types, output_types: each curve's type name for ``types`` (default: the
            curve values' own, ``curve_type_name``).

    Returns:
        dict with ``resolution``, ``step``, ``tolerance``, ``samples`` ({source, output}),
        ``cd_nerve``, ``cd_mean``, ``hd_nerve``, ``hd``, ``directed`` ({name:
        {source_to_output, output_to_source}}), ``recall``, ``precision``,
        ``curves_found`` ({source: [k, n], output: [k, n]}), ``types``
        (``type_figures``), ``pieces`` (``piece_figures``, a piece being a cube edge's
        worth of samples) and, with ``details``,
        ``per_curve`` ({source: [max distance...], output: [...]}).

    Raises:
        ValueError: a curve set is empty.
        NerveInputError: the step is below ``MIN_STEP``.
    """
    cube = 2.0 / int(resolution)
    tol = tolerance if tolerance is not None else constants.ROUNDTRIP_TOLERANCE_CUBES * cube
    step = sampling_step(resolution, step)
    src, src_owner = sample_in_frame(source_curves, frame, step)
    out, out_owner = sample_in_frame(output_curves, frame, step)
    d_so, near_out = metrics.nearest(src, out)
    d_os, near_src = metrics.nearest(out, src)
    src_types = _type_names(source_curves, source_types)
    src_t = src_types[src_owner]
    out_t = _type_names(output_curves, output_types)[out_owner]

    figures = metrics.from_distances(d_so, d_os)

    def worst(d, owner, n):
        w = np.zeros(n)
        np.maximum.at(w, owner, d)
        return w

    w_src = worst(d_so, src_owner, len(source_curves))
    w_out = worst(d_os, out_owner, len(output_curves))

    def pair(r):
        return {"source_to_output": r.a_to_b, "output_to_source": r.b_to_a}

    report = {
        "resolution": int(resolution),
        "step": float(step),
        "tolerance": float(tol),
        "samples": {"source": int(len(src)), "output": int(len(out))},
        **{name: d.value for name, d in figures.items()},
        "directed": {name: pair(d) for name, d in figures.items()},
        "recall": float(np.mean(d_so <= tol)),
        "precision": float(np.mean(d_os <= tol)),
        "curves_found": {
            "source": [int((w_src <= tol).sum()), int(len(source_curves))],
            "output": [int((w_out <= tol).sum()), int(len(output_curves))],
        },
        "types": type_figures(src_t, d_so, out_t[near_out], out_t, d_os, src_t[near_src], tol),
        "pieces": piece_figures(src_owner, out_owner[near_out], d_so <= tol,
                                max(int(round(cube / step)), 1), src_types),
    }
    if details:
        report["per_curve"] = {"source": w_src.tolist(), "output": w_out.tolist()}
    return report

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
  output, and output curves all of whose samples are within it of the source.

``d_so`` is the distance from each source sample to the nearest output sample, ``d_os`` the
reverse. With cube edge ``l = 2 / r`` the defaults are step ``l / 10`` and tolerance
``l / 2`` (``constants.ROUNDTRIP_STEP_CUBES``, ``ROUNDTRIP_TOLERANCE_CUBES``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from . import constants, metrics
from .curves import transform_curve

__all__ = ["TYPE_ORDER", "type_counts", "sample_in_frame", "compare_curves"]

#: Order of curve type names in the count dicts.
TYPE_ORDER = ("Line", "Circle", "Ellipse", "BSpline", "Other")


def type_counts(names) -> dict[str, int]:
    """Counts of curve type names, in ``TYPE_ORDER`` then alphabetical order."""
    d: dict[str, int] = {}
    for n in names:
        d[n] = d.get(n, 0) + 1
    keys = [k for k in TYPE_ORDER if k in d] + sorted(k for k in d if k not in TYPE_ORDER)
    return {k: d[k] for k in keys}


def sample_in_frame(curves: Sequence, frame, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Samples of every curve mapped into ``frame``.

    Args:
        curves: curve values in model coordinates.
        frame: ``nerve_cad.frame.Frame``.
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


def compare_curves(
    source_curves: Sequence,
    output_curves: Sequence,
    frame,
    *,
    resolution: int = 32,
    tolerance: float | None = None,
    step: float | None = None,
    details: bool = False,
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

    Returns:
        dict with ``resolution``, ``step``, ``tolerance``, ``samples`` ({source, output}),
        ``cd_nerve``, ``cd_mean``, ``hd_nerve``, ``hd``, ``directed`` ({name:
        {source_to_output, output_to_source}}), ``recall``, ``precision``,
        ``curves_found`` ({source: [k, n], output: [k, n]}) and, with ``details``,
        ``per_curve`` ({source: [max distance...], output: [...]}).

    Raises:
        ValueError: a curve set is empty.
    """
    cube = 2.0 / int(resolution)
    tol = tolerance if tolerance is not None else constants.ROUNDTRIP_TOLERANCE_CUBES * cube
    step = step if step is not None else constants.ROUNDTRIP_STEP_CUBES * cube
    src, src_owner = sample_in_frame(source_curves, frame, step)
    out, out_owner = sample_in_frame(output_curves, frame, step)
    d_so = metrics.nearest_distances(src, out)
    d_os = metrics.nearest_distances(out, src)

    cdn = metrics.chamfer_nerve(src, out)
    cdm = metrics.chamfer_mean(src, out)
    hdn = metrics.hausdorff_nerve(src, out)
    hd = metrics.hausdorff(src, out)
    rp = metrics.recall_precision(src, out, tolerance=tol)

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
        "cd_nerve": cdn.value,
        "cd_mean": cdm.value,
        "hd_nerve": hdn.value,
        "hd": hd.value,
        "directed": {
            "cd_nerve": pair(cdn),
            "cd_mean": pair(cdm),
            "hd_nerve": pair(hdn),
            "hd": pair(hd),
        },
        "recall": rp.recall,
        "precision": rp.precision,
        "curves_found": {
            "source": [int((w_src <= tol).sum()), int(len(source_curves))],
            "output": [int((w_out <= tol).sum()), int(len(output_curves))],
        },
    }
    if details:
        report["per_curve"] = {"source": w_src.tolist(), "output": w_out.tolist()}
    return report

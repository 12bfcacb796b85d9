"""The check that a written model's YAML sharp flags agree with the sharp edges of its STEP.

:func:`check_sharp_agreement` reads a model written by ``converters.abc.write`` back and
matches its YAML curves to the STEP's edges by geometry (:class:`SharpAgreement`). The
agreement of real ABC models' YAML with their STEP is ``converters.abc.agreement``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["SharpAgreement", "check_sharp_agreement"]


class SharpAgreement(NamedTuple):
    """Result of :func:`check_sharp_agreement` on one written model.

    Attributes:
        n_curves: curves in the YAML.
        n_step_edges: unique edges of the STEP file read back.
        n_sharp: sharp curves in the YAML.
        unmatched: YAML curves with no STEP edge through their mesh vertices.
        disagree: matched curves whose sharp flag differs from the STEP edge's.
    """

    n_curves: int
    n_step_edges: int
    n_sharp: int
    unmatched: int
    disagree: int

    @property
    def ok(self) -> bool:
        return self.unmatched == 0 and self.disagree == 0 and self.n_curves == self.n_step_edges


def check_sharp_agreement(paths: dict, *, tolerance: float = 2e-3) -> SharpAgreement:
    """Compare a written model's YAML sharp flags with the sharp edges of its STEP file.

    The STEP is read back (:func:`converters.step.read.step_edges`) and each YAML curve is matched
    by geometry, not list order: the STEP edge of the same type whose end points and dense
    samples pass within ``tolerance`` x the mesh's bounding-box diagonal of the curve's OBJ
    vertices.

    Args:
        paths: {"step", "features", "trimesh"} -> Path (e.g. ``AbcModel.paths``).
        tolerance: match distance as a fraction of the model's size.
    """
    import yaml
    from scipy.spatial import cKDTree

    from converters.step.read import step_edges

    with open(paths["features"], encoding="utf-8") as fh:
        curves = yaml.load(fh, Loader=yaml.CSafeLoader).get("curves") or []
    with open(paths["trimesh"], encoding="utf-8") as fh:
        verts = np.array([ln.split()[1:4] for ln in fh if ln.startswith("v ")], dtype=float)
    size = float(np.linalg.norm(verts.max(0) - verts.min(0)))
    tol = tolerance * size
    edges = step_edges(paths["step"])
    samples = []
    for e in edges:
        n = int(min(20000, max(50, e.curve.length() / (0.25 * tol))))
        p = e.curve.evaluate(np.linspace(e.curve.t0, e.curve.t1, n))
        samples.append((cKDTree(p), p[[0, -1]]))
    used: set[int] = set()
    unmatched = disagree = 0
    for c in curves:
        pts = verts[np.asarray(c["vert_indices"], dtype=np.int64)]
        hit = None
        for k, (tree, ends) in enumerate(samples):
            if k in used or edges[k].kind != c["type"]:
                continue
            d_ends = min(
                np.linalg.norm(ends - pts[[0, -1]], axis=1).max(),
                np.linalg.norm(ends - pts[[-1, 0]], axis=1).max(),
            )
            if d_ends <= tol and tree.query(pts)[0].max() <= tol:
                hit = k
                break
        if hit is None:
            unmatched += 1
            continue
        used.add(hit)
        disagree += int(bool(edges[hit].sharp) != bool(c["sharp"]))
    return SharpAgreement(
        len(curves), len(edges), sum(bool(c["sharp"]) for c in curves), unmatched, disagree
    )

"""STEP files through OpenCascade: reading, unique edges as curve values, sharpness, meshing.

The public face of the STEP reader (docs/design.md, "Public faces"); the edges' code lives
in ``edges`` (``StepEdge``, ``shape_edges``, ``seam_edges``, sharpness), ``curves`` (an OCC
edge as a curve value) and ``topology`` (which edges are curves; split circles joined).

- :func:`read_step` reads a STEP file into one ``TopoDS_Shape`` (every reader status checked).
- :func:`shape_edges` / :func:`step_edges` list the shape's unique edges (an edge shared by two
  faces counts once; degenerate and seam edges are left out; a circle the reader cut in
  pieces at a seam it added is one edge again) as :class:`StepEdge` values holding a
  :mod:`nerve_cad.values.curves` value whose parameterisation matches OCC's, and a sharp flag
  from the dihedral angle between the two faces' normals along the edge.
- ``converters.step.mesh.mesh_shape`` triangulates a shape (its own module).
- :func:`summarize_step` counts edges and sharp edges by type (``nerve-cad inspect --json``).

The sharpness rule is documented in ``docs/sharpness.md``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from converters.occ import quiet
from nerve_cad.errors import NerveInputError
from nerve_cad.values.curves import Curve

from .edges import StepEdge, seam_edges, shape_edges
from .topology import sew_unsewn

__all__ = [
    "read_step",
    "StepEdge",
    "shape_edges",
    "read_step_edges",
    "step_edges",
    "seam_edges",
    "sharp_curves",
    "summarize_step",
]

_STEP_MAGIC = b"ISO-10303-21"
_STEP_END = b"END-ISO-10303-21"


def read_step(path: str | os.PathLike):
    """Read a STEP file into one OCC shape (a compound when the file holds several roots).

    Faces written unsewn (touching along separate copies of their edges) are sewn
    (``topology.sew_unsewn``), so their edges get two faces and a dihedral.

    Args:
        path: a STEP (ISO 10303-21) file.

    Returns:
        ``OCP.TopoDS.TopoDS_Shape``, not null.

    Raises:
        NerveInputError: the file is missing, a directory, empty, not STEP, truncated,
            unreadable by OpenCascade, or holds no shape.
    """
    from OCP.IFSelect import IFSelect_ReturnStatus
    from OCP.STEPControl import STEPControl_Reader

    p = Path(path)
    if not p.exists():
        raise NerveInputError(p, "no such file; check the path")
    if p.is_dir():
        raise NerveInputError(p, "is a directory, not a STEP file; give a .step file")
    try:
        size = p.stat().st_size
        with open(p, "rb") as fh:
            head = fh.read(256)
            fh.seek(max(0, size - 4096))
            tail = fh.read()
    except OSError as err:
        raise NerveInputError(p, f"cannot be read ({err.strerror}); check its permissions") from err
    if size == 0:
        raise NerveInputError(p, "is empty; give a STEP file with a shape in it")
    if _STEP_MAGIC not in head.lstrip()[: len(_STEP_MAGIC) + 16]:
        raise NerveInputError(
            p, "is not a STEP file (no ISO-10303-21 header); give a STEP (.step/.stp) file"
        )
    if _STEP_END not in tail:
        raise NerveInputError(
            p, "STEP file is truncated (no END-ISO-10303-21 line); re-export or re-download it"
        )
    reader = STEPControl_Reader()
    with quiet():
        status = reader.ReadFile(os.fspath(p))
    if status != IFSelect_ReturnStatus.IFSelect_RetDone:
        raise NerveInputError(
            p, f"OpenCascade could not parse this STEP file ({status.name}); "
            "check that it is a complete, valid STEP file"
        )
    n_fail, first_fail = _load_failures(reader)
    if n_fail:
        raise NerveInputError(
            p, f"STEP file is corrupt or truncated: {n_fail} load failures, first: "
            f"{first_fail}; re-export or re-download it"
        )
    with quiet():
        n_roots = reader.NbRootsForTransfer()
        n_transferred = reader.TransferRoots() if n_roots > 0 else 0
    if n_roots == 0 or n_transferred == 0 or reader.NbShapes() == 0:
        raise NerveInputError(
            p, f"STEP file holds no shape ({n_roots} roots, {n_transferred} transferred); "
            "give a STEP file with geometry in it"
        )
    shape = reader.OneShape()
    if shape is None or shape.IsNull():
        raise NerveInputError(p, "STEP file gave a null shape; give a STEP file with geometry")
    with quiet():
        return sew_unsewn(shape)


def _load_failures(reader) -> tuple[int, str]:
    """(number of entities that failed to load, first failure message) of a read STEP model."""
    checks = reader.WS().ModelCheckList()
    checks.Start()
    n, first = 0, ""
    while checks.More():
        check = checks.Value()
        if check.HasFailed():
            n += 1
            if not first and check.NbFails() > 0:
                first = str(check.CFail(1, True)).strip()
        checks.Next()
    return n, first


def read_step_edges(path: str | os.PathLike, **kw) -> tuple[Any, list[StepEdge]]:
    """``(shape, shape_edges(shape, **kw))`` of the STEP file.

    Raises:
        NerveInputError: the file cannot be read (see :func:`read_step`) or an edge of it
            cannot be converted to a curve value.
    """
    shape = read_step(path)
    try:
        return shape, shape_edges(shape, **kw)
    except ValueError as err:
        raise NerveInputError(path, f"{err}; the STEP geometry is not supported") from err


def step_edges(path: str | os.PathLike, **kw) -> list[StepEdge]:
    """``shape_edges(read_step(path), **kw)``; raises as :func:`read_step_edges`."""
    return read_step_edges(path, **kw)[1]


def sharp_curves(path_or_shape, **kw) -> list[Curve]:
    """The curve values of the sharp edges of a STEP file (path) or an OCC shape."""
    if isinstance(path_or_shape, (str, os.PathLike)):
        edges = step_edges(path_or_shape, **kw)
    else:
        edges = shape_edges(path_or_shape, **kw)
    return [e.curve for e in edges if e.sharp]


# ---------------------------------------------------------------- summary


def summarize_step(path: str | os.PathLike) -> dict:
    """Edge counts of a STEP file by kind, for ``nerve-cad inspect --json``.

    Returns:
        ``{"kind": "step", "edges": {KIND: n}, "sharp": {KIND: n}}`` with KIND one of Line,
        Circle, Ellipse, BSpline, Other (only kinds present; ``sharp`` has the same keys,
        possibly with 0).

    Raises:
        NerveInputError: the file cannot be read or converted (see :func:`step_edges`).
    """
    edges = step_edges(path)
    order = ["Line", "Circle", "Ellipse", "BSpline", "Other"]
    kinds = [k for k in order if any(e.kind == k for e in edges)]
    return {
        "kind": "step",
        "edges": {k: sum(e.kind == k for e in edges) for k in kinds},
        "sharp": {k: sum(e.kind == k and e.sharp for e in edges) for k in kinds},
    }

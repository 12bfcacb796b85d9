"""STEP files through OpenCascade: reading, unique edges as curve values, sharpness, meshing.

- :func:`read_step` reads a STEP file into one ``TopoDS_Shape`` (every reader status checked).
- :func:`shape_edges` / :func:`step_edges` list the shape's unique edges (an edge shared by two
  faces counts once; degenerate and seam edges are left out) as :class:`StepEdge` values
  holding a :mod:`nerve_cad.curves` value whose parameterisation matches OCC's, and a sharp
  flag from the dihedral angle between the two faces' normals along the edge.
- :func:`mesh_shape` triangulates the shape into one indexed mesh, watertight along edges,
  with each edge's mesh vertex indices.
- :func:`summarize_step` counts edges and sharp edges by type (``nerve-cad inspect --json``).

The sharpness rule is documented in ``docs/sharpness.md``.
"""

from __future__ import annotations

import os
from pathlib import Path

from converters.occ import quiet
from nerve_cad.errors import NerveInputError

__all__ = [
    "read_step",
]

_STEP_MAGIC = b"ISO-10303-21"
_STEP_END = b"END-ISO-10303-21"


def read_step(path: str | os.PathLike):
    """Read a STEP file into one OCC shape (a compound when the file holds several roots).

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
    return shape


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

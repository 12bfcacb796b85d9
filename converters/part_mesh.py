"""A CAD part as one triangle mesh, whatever file it comes in: STEP (meshed by OpenCascade)
or a mesh file (OBJ, STL, OFF, PLY with faces, through trimesh)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from nerve_cad import constants
from nerve_cad.errors import NerveInputError

__all__ = ["load_part_mesh", "step_surface_mesh"]

_STEP = (".step", ".stp")


def step_surface_mesh(shape, path, diagonal: float) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices, faces)`` of a STEP shape meshed with a linear deflection of
    ``STEP_MESH_DEFLECTION_REL`` times the model's ``diagonal`` (model units).

    Raises:
        NerveInputError: zero size, the mesher fails, or no faces.
    """
    from .step.mesh import mesh_shape

    if not diagonal > 0:
        raise NerveInputError(path, "the model has zero size")
    try:
        mesh = mesh_shape(shape, linear_deflection=constants.STEP_MESH_DEFLECTION_REL * diagonal)
    except ValueError as err:
        raise NerveInputError(path, f"cannot mesh the shape: {err}") from err
    if mesh.faces.shape[0] == 0:
        raise NerveInputError(path, "no faces: the STEP holds no solid or surface to sample")
    return mesh.vertices, mesh.faces


def _step_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    from OCP.Bnd import Bnd_Box
    from OCP.BRepBndLib import BRepBndLib

    from .step.read import read_step

    shape = read_step(path)
    box = Bnd_Box()
    BRepBndLib.Add_s(shape, box)
    if box.IsVoid():
        raise NerveInputError(path, "the STEP shape has no extent; nothing to scan")
    lo, hi = np.array(box.CornerMin().Coord()), np.array(box.CornerMax().Coord())
    return step_surface_mesh(shape, path, float(np.linalg.norm(hi - lo)))


def load_part_mesh(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (V, 3) float64, faces (F, 3) int64)`` of a STEP or mesh file.

    Raises:
        NerveInputError: missing or unreadable file, unknown type, no faces.
    """
    from .points import MESH_SUFFIXES, load_mesh

    p = Path(path)
    suffix = p.suffix.lower()
    if suffix in _STEP:
        return _step_mesh(p)
    if suffix in MESH_SUFFIXES:
        return load_mesh(p)
    raise NerveInputError(p, f"unknown part type {suffix or '(no suffix)'!r}; give a STEP "
                          f"(.step .stp) or mesh ({' '.join(sorted(set(MESH_SUFFIXES)))}) file")

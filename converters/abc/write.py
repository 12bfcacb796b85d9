"""Write a B-rep part the way the ABC dataset stores a model: STEP, features YAML, triangle OBJ.

:func:`write_abc_model` writes ``DIR/{id:08d}/`` with

- ``{id:08d}_{hash}_step_000.step`` (STEPControl_Writer, transfer and write status checked),
- ``{id:08d}_{hash}_trimesh_000.obj`` (``v x y z`` lines, ``f a b c`` 1-based; the mesh of
  :func:`converters.step.mesh.mesh_shape`, shared along edges),
- ``{id:08d}_{hash}_features_000.yml``: ``curves`` (one per unique edge of
  :func:`converters.step.read.shape_edges`, with its ``sharp`` flag, so the YAML agrees with the
  STEP's sharp edges by construction) and ``surfaces`` (one per B-rep face) in the field names
  of the ABC files (seed 001; e.g. Ellipse ``maj_radius``/``min_radius``), with 0-based
  ``vert_indices`` into the OBJ, ``vert_parameters`` and ``face_indices``.

Every file is written to a temp file in the same folder and moved into place (nerve_cad.io).
The mesh (``write_mesh``), the YAML records (``write_records``) and the YAML-vs-STEP check
(``write_check``) live in parts of their own; their public names are re-exported here.
"""

from __future__ import annotations

import errno
import hashlib
import os
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from converters.occ import quiet
from converters.step.read import shape_edges
from nerve_cad.io import atomic_open, atomic_path

from .write_check import SharpAgreement, check_sharp_agreement
from .write_mesh import AbcMesh, mesh_for_abc
from .write_records import curve_record, surface_record

__all__ = [
    "AbcModel",
    "AbcMesh",
    "model_hash",
    "model_paths",
    "is_complete",
    "write_abc_model",
    "write_step_file",
    "mesh_for_abc",
    "curve_record",
    "surface_record",
    "SharpAgreement",
    "check_sharp_agreement",
]

_KINDS = ("step", "features", "trimesh")
_EXT = {"step": "step", "features": "yml", "trimesh": "obj"}


@dataclass(frozen=True)
class AbcModel:
    """What :func:`write_abc_model` wrote.

    Attributes:
        model_id: the 8-digit id (int).
        paths: {"step", "features", "trimesh"} -> Path.
        curve_types: Counter of all curve types (Line, Circle, Ellipse, BSpline, Other).
        sharp_types: Counter of the sharp curves' types.
        n_vertices, n_faces: OBJ sizes.
    """

    model_id: int
    paths: dict
    curve_types: Counter
    sharp_types: Counter
    n_vertices: int
    n_faces: int

    @property
    def n_sharp(self) -> int:
        return sum(self.sharp_types.values())


def model_hash(seed: int, index: int) -> str:
    """24 lowercase hex digits, deterministic in (seed, index) (ABC's Onshape-id slot)."""
    return hashlib.sha1(f"nerve-cad-synth:{seed}:{index}".encode()).hexdigest()[:24]


def model_paths(out_dir: str | os.PathLike, model_id: int, hash24: str) -> dict:
    """{"step", "features", "trimesh"} -> Path of the files of one model under ``out_dir``."""
    folder = Path(out_dir) / f"{model_id:08d}"
    return {k: folder / f"{model_id:08d}_{hash24}_{k}_000.{_EXT[k]}" for k in _KINDS}


def is_complete(out_dir: str | os.PathLike, model_id: int, hash24: str) -> bool:
    """True when all three files of the model exist and are non-empty."""
    return all(
        p.is_file() and p.stat().st_size > 0
        for p in model_paths(out_dir, model_id, hash24).values()
    )


def _atomic_text(path: Path, text: str) -> None:
    with atomic_open(path, newline="\n") as fh:
        fh.write(text)


def write_step_file(shape, path: str | os.PathLike) -> Path:
    """Write an OCC shape to a STEP file atomically.

    Raises:
        ValueError: the transfer did not report success.
        OSError: the write did not (the file could not be written).
    """
    from OCP.IFSelect import IFSelect_ReturnStatus
    from OCP.Interface import Interface_Static
    from OCP.STEPControl import STEPControl_StepModelType, STEPControl_Writer

    path = Path(path)
    with atomic_path(path) as tmp:
        with quiet():
            writer = STEPControl_Writer()
            Interface_Static.SetCVal_s("write.step.schema", "AP214")
            Interface_Static.SetCVal_s("write.step.unit", "MM")
            status = writer.Transfer(shape, STEPControl_StepModelType.STEPControl_AsIs)
            if status != IFSelect_ReturnStatus.IFSelect_RetDone:
                raise ValueError(f"STEP transfer failed for {path.name} (status {status})")
            status = writer.Write(str(tmp))
        if status != IFSelect_ReturnStatus.IFSelect_RetDone or tmp.stat().st_size == 0:
            # the shape transferred, so the write failed on the file itself (a full disk,
            # a folder gone): an I/O error, not a bad shape
            raise OSError(errno.EIO, f"OpenCascade could not write the STEP file (status "
                          f"{status.name}); is the disk full?", str(path))
    return path


def _obj_text(vertices: np.ndarray, faces: np.ndarray) -> str:
    lines = ["# nerve-cad synth"]
    lines += [f"v {x:.10g} {y:.10g} {z:.10g}" for x, y, z in vertices.tolist()]
    lines += [f"f {a} {b} {c}" for a, b, c in (faces + 1).tolist()]
    return "\n".join(lines) + "\n"


def write_abc_model(
    shape,
    out_dir: str | os.PathLike,
    model_id: int,
    hash24: str,
    *,
    deflection: float | None = None,
) -> AbcModel:
    """Write one model in ABC's layout under ``out_dir/{model_id:08d}/``.

    Args:
        shape: TopoDS_Shape (e.g. ``cadquery.Solid.wrapped``).
        out_dir: corpus folder (created).
        model_id: the 8-digit id.
        hash24: 24 hex digits (see :func:`model_hash`).
        deflection: mesh linear deflection (model units); default relative to the size.

    Returns:
        AbcModel with the paths and counts.

    Raises:
        ValueError: STEP transfer/write, meshing or an edge conversion failed.
    """
    import yaml

    paths = model_paths(out_dir, model_id, hash24)
    paths["step"].parent.mkdir(parents=True, exist_ok=True)
    edges = shape_edges(shape)
    mesh = mesh_for_abc(shape, edges, deflection=deflection)
    curves = []
    for se in edges:
        vi = mesh.edge_vertices.get(se.index, np.zeros(0, dtype=np.int64))
        vp = mesh.edge_parameters.get(se.index, np.zeros(0))
        curves.append(curve_record(se, vi, vp))
    from OCP.TopAbs import TopAbs_ShapeEnum
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS
    from OCP.TopTools import TopTools_IndexedMapOfShape

    fmap = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, TopAbs_ShapeEnum.TopAbs_FACE, fmap)
    order = np.argsort(mesh.face_ids, kind="stable")
    bounds = np.searchsorted(mesh.face_ids[order], np.arange(fmap.Size() + 1))
    surfaces = []
    for i in range(fmap.Size()):
        face = TopoDS.Face_s(fmap.FindKey(i + 1))
        surfaces.append(
            surface_record(
                face, mesh.face_vertices[i], mesh.face_uv[i], order[bounds[i] : bounds[i + 1]]
            )
        )
    text = yaml.dump(
        {"curves": curves, "surfaces": surfaces},
        Dumper=yaml.CSafeDumper,
        default_flow_style=None,
        width=100,
    )
    write_step_file(shape, paths["step"])
    _atomic_text(paths["trimesh"], _obj_text(mesh.vertices, mesh.faces))
    _atomic_text(paths["features"], text)
    types = Counter(c["type"] for c in curves)
    sharp = Counter(c["type"] for c in curves if c["sharp"])
    return AbcModel(model_id, paths, types, sharp, len(mesh.vertices), len(mesh.faces))

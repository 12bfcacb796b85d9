"""ABC's files of a model: the file naming, models in a folder, the trimesh OBJ.

:func:`parse_abc_name` / :func:`find_abc_models`: ABC file names
``{8-digit id}_{24-hex}_{kind}_{3-digit index}.{ext}``; :func:`load_obj` and
:func:`check_indices`: the trimesh OBJ, in the file's vertex order, and the check that the
YAML's vertex indices fit it.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nerve_cad.errors import NerveInputError

from .records import FeatureCurve, Features, _max, _scoped

__all__ = [
    "ABC_KINDS",
    "AbcModel",
    "AbcName",
    "parse_abc_name",
    "find_abc_models",
    "load_obj",
    "check_indices",
]

#: ABC file kinds and the extension each is written with.
ABC_KINDS = {
    "step": "step",
    "features": "yml",
    "trimesh": "obj",
    "stats": "yml",
    "metadata": "yml",
    "featurescript": "yml",
}


# --------------------------------------------------------------------------- naming

_NAME = re.compile(
    r"^(?P<id>\d{8})_(?P<hash>[0-9a-fA-F]{24})_(?P<kind>step|features|trimesh|stats|metadata|"
    r"featurescript)_(?P<index>\d{3})\.(?P<ext>step|yml|obj)$"
)


@dataclass(frozen=True)
class AbcName:
    """The parts of an ABC file name."""

    model_id: str
    onshape_hash: str
    kind: str
    index: str


@dataclass(frozen=True)
class AbcModel:
    """The files of one ABC model part found in a folder.

    Attributes:
        model_id: the 8-digit model id ("00000050").
        onshape_hash: the 24-hex Onshape id.
        index: the 3-digit part index of the file names ("000").
        files: kind ("step", "features", "trimesh", "stats", ...) -> Path.
        duplicates: further files of an already present kind (e.g. the same file in
            two sub-folders), sorted; ``files`` holds the shallowest one.
    """

    model_id: str
    onshape_hash: str
    index: str
    files: dict[str, Path] = field(default_factory=dict)
    duplicates: tuple[Path, ...] = ()


def parse_abc_name(path: str | os.PathLike) -> AbcName | None:
    """``(model_id, onshape_hash, kind, index)`` of an ABC file name, or None.

    The extension must be the kind's (step -> .step, trimesh -> .obj, others -> .yml).
    """
    m = _NAME.match(Path(path).name)
    if m is None or ABC_KINDS[m["kind"]] != m["ext"]:
        return None
    return AbcName(m["id"], m["hash"].lower(), m["kind"], m["index"])


def find_abc_models(folder: str | os.PathLike) -> list[AbcModel]:
    """All ABC models under ``folder`` (searched recursively), sorted by id and index.

    Files are grouped by (id, hash, index); any combination of kinds may be present.

    Raises:
        NerveInputError: ``folder`` is missing or not a folder.
    """
    root = Path(folder)
    if not root.is_dir():
        raise NerveInputError(root, "no such folder; give the folder holding ABC files")
    found: dict[tuple[str, str, str], dict] = {}
    paths = sorted(root.rglob("*"), key=lambda q: (len(q.relative_to(root).parts), str(q)))
    for q in paths:
        name = parse_abc_name(q)
        if name is None or not q.is_file():
            continue
        slot = found.setdefault(
            (name.model_id, name.onshape_hash, name.index), {"files": {}, "dups": []}
        )
        if name.kind in slot["files"]:
            slot["dups"].append(q)
        else:
            slot["files"][name.kind] = q
    return [
        AbcModel(k[0], k[1], k[2], v["files"], tuple(sorted(v["dups"])))
        for k, v in sorted(found.items())
    ]


# --------------------------------------------------------------------------- OBJ


def load_obj(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of an ABC trimesh OBJ, in the file's vertex order.

    Returns:
        vertices (V, 3) float64 and faces (F, 3) int64 (0-based); the YAML's vertex
        indices index ``vertices``.

    Raises:
        NerveInputError: missing file, a folder, or no triangles could be read.
    """
    import trimesh

    p = Path(path)
    if not p.exists():
        raise NerveInputError(p, "no such file; check the path to the trimesh .obj")
    if p.is_dir():
        raise NerveInputError(p, "is a folder; give the trimesh .obj file itself")
    try:
        mesh = trimesh.load(p, file_type="obj", process=False, maintain_order=True, force="mesh")
    except Exception as err:  # trimesh raises many types on bad input
        raise NerveInputError(
            p,
            f"not a readable OBJ mesh ({type(err).__name__}: {err}); "
            "give an ABC *_trimesh_*.obj file",
        ) from err
    v = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64)
    f = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64)
    if v.shape[0] == 0 or f.shape[0] == 0:
        raise NerveInputError(
            p,
            f"no triangles read ({v.shape[0]} vertices, {f.shape[0]} "
            "faces); give an ABC *_trimesh_*.obj file",
        )
    return v.reshape(-1, 3), f.reshape(-1, 3)


def check_indices(
    features: Features,
    n_vertices: int,
    path: str | os.PathLike,
    *,
    n_faces: int | None = None,
    scope: str = "all",
) -> None:
    """Check that the features' indices fit the mesh read from ``path``.

    Args:
        features: loaded features (0-based indices).
        n_vertices: vertex count of the OBJ at ``path``.
        path: the OBJ file (named in the error).
        n_faces: face count of the OBJ; when given, surface ``face_indices`` are checked.
        scope: ``"all"``, ``"curves"`` (only curve vertex indices; enough for feature
            curves) or ``"surfaces"``.

    Raises:
        NerveInputError: an index is >= the count; names both files and the first record.
    """
    for r in _scoped(features, scope):
        kind = "curve" if isinstance(r, FeatureCurve) else "surface"
        if _max(r.vert_indices) >= n_vertices:
            raise NerveInputError(
                features.path,
                f"{kind} {r.index} ({r.type}) names vertex {_max(r.vert_indices)} (0-based) "
                f"but {Path(path)} has {n_vertices} vertices; use the trimesh .obj of the same "
                "model id and index",
            )
        if n_faces is not None and kind == "surface" and _max(r.face_indices) >= n_faces:
            raise NerveInputError(
                features.path,
                f"surface {r.index} ({r.type}) names face {_max(r.face_indices)} but "
                f"{Path(path)} has {n_faces} faces; use the trimesh .obj of the same model id "
                "and index",
            )

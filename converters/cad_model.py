"""CAD models for build-dataset: which models a folder holds, and their geometry.

Curves and surfaces per source kind (``nerve_cad.data.dataset.ModelSource.kind``):

- ``step``: sharp edges of the STEP B-rep (``converters.step.read``), surface = its BRepMesh.
- ``abc``: sharp curves of the ABC features YAML (``converters.abc.load``), surface = the model's
  trimesh OBJ.
- ``abc-step``: sharp curves of the features YAML, surface = the mesh of the model's STEP
  (ABC models shipped without their OBJ).

``READER`` is the ``nerve_cad.data.dataset.ModelReader`` that ``build-dataset`` hands the
pipeline; ``build_cad_dataset`` is ``find_sources`` then ``nerve_cad.data.dataset.build_dataset``.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from nerve_cad.data.dataset import BuildOptions, Manifest, ModelGeometry, ModelSource, build_dataset
from nerve_cad.errors import NerveInputError

from .abc.load import find_abc_models, load_features, load_obj, parse_abc_name
from .part_mesh import step_surface_mesh
from .scansim import ScanOptions, simulate_scan
from .step.read import read_step, read_step_edges

__all__ = ["READER", "CadReader", "build_cad_dataset", "find_sources", "load_model"]

_STEP_SUFFIXES = (".step", ".stp")


def find_sources(inputs: Iterable[str | os.PathLike]) -> list[ModelSource]:
    """The models in STEP files, folders of STEP files and ABC-layout folders.

    In a folder, ABC-named files are grouped by model (``converters.abc.load.find_abc_models``):
    features + trimesh OBJ -> ``abc``, features + STEP -> ``abc-step``, a STEP alone ->
    ``step``; a features file with neither is listed as ``abc`` with no mesh (it fails
    with a reason). Other ``*.step``/``*.stp`` files are ``step`` models named by their stem.
    Ids are unique: a repeated id gets the first of ``_2``, ``_3``... that no other model
    has, in input order.

    Raises:
        NerveInputError: an input is missing, or a file that is not STEP is given.
    """
    out: list[ModelSource] = []
    for inp in inputs:
        p = Path(inp)
        if not p.exists():
            raise NerveInputError(p, "no such file or folder; give STEP files or folders")
        if p.is_file():
            if p.suffix.lower() not in _STEP_SUFFIXES:
                raise NerveInputError(p, "not a STEP file (.step/.stp); give STEP files or "
                                      "folders of STEP or ABC files")
            name = parse_abc_name(p)
            mid = name.model_id if name is not None else p.stem
            out.append(ModelSource(mid, "step", str(inp), (("step", str(p)),)))
            continue
        abc_paths = set()
        for m in find_abc_models(p):
            files = {k: str(v) for k, v in m.files.items() if k in ("step", "features",
                                                                    "trimesh")}
            abc_paths.update(str(v) for v in m.files.values())
            abc_paths.update(str(v) for v in m.duplicates)
            if not files:
                continue
            if "features" in files:
                kind = "abc" if "trimesh" in files or "step" not in files else "abc-step"
                src = files["features"]
            else:
                kind, src = "step", files["step"]
            out.append(ModelSource(m.model_id, kind, src, tuple(sorted(files.items()))))
        for q in sorted(p.rglob("*")):
            if q.is_file() and q.suffix.lower() in _STEP_SUFFIXES and str(q) not in abc_paths:
                out.append(ModelSource(q.stem, "step", str(q), (("step", str(q)),)))
    # a repeated id takes the first free "_n": never one that another model has as its own
    # name (a/foo.step, b/foo.step, c/foo_2.step -> foo, foo_3, foo_2)
    taken = {s.id for s in out}
    assigned: set[str] = set()
    unique = []
    for s in out:
        mid, n = s.id, 1
        while mid in assigned or (n > 1 and mid in taken):
            n += 1
            mid = f"{s.id}_{n}"
        assigned.add(mid)
        unique.append(s if mid == s.id else s._replace(id=mid))
    return unique


def load_model(source: ModelSource) -> ModelGeometry:
    """The sharp curves (model units) and the surface mesh of a model.

    Raises:
        NerveInputError: unreadable files, or no mesh.
    """
    curves = None
    if source.kind in ("abc", "abc-step"):
        feats = load_features(source.file("features"))
        curves = []
        for c in feats.curves:
            if not c.sharp:
                continue
            v = c.to_curve()
            if v is not None:
                curves.append(v)
    if source.kind == "abc":
        if source.file("trimesh") is None:
            raise NerveInputError(source.source, "features YAML without its trimesh OBJ or "
                                  "STEP: no surface to sample")
        vertices, faces = load_obj(source.file("trimesh"))
        # the curves' indices (the surfaces' of real ABC models overrun the OBJ by a few
        # vertices, e.g. 00000026: 6938 of 6933, and are not used here)
        top = feats.max_vertex_index(scope="curves")
        if top >= len(vertices):
            raise NerveInputError(source.file("trimesh"), f"has {len(vertices)} vertices but "
                                  f"the features YAML's curves index vertex {top}: the two "
                                  "files are not of the same model")
        return ModelGeometry(curves, vertices, faces)
    path = source.file("step")
    if curves is None:
        shape, edges = read_step_edges(path)
        curves = [e.curve for e in edges if e.sharp]
        every = [e.curve for e in edges]
    else:
        shape, every = read_step(path), curves
    if not every:
        raise NerveInputError(path, "no edges: nothing to size the mesh by")
    # the mesh is sized by the box of the edges (the B-rep's box holds tolerance margins)
    samples = np.vstack([c.sample(max(c.length(), 1e-9) / 8) for c in every])
    diag = float(np.linalg.norm(samples.max(axis=0) - samples.min(axis=0)))
    return ModelGeometry(curves, *step_surface_mesh(shape, path, diag))


class CadReader:
    """``nerve_cad.data.dataset.ModelReader`` of STEP and ABC models (OpenCascade, trimesh)."""

    def load(self, source: ModelSource) -> ModelGeometry:
        return load_model(source)

    def scan(self, vertices: np.ndarray, faces: np.ndarray, views: int, rng) -> np.ndarray:
        return simulate_scan(vertices, faces, ScanOptions(views=views), seed=rng).points


#: The reader build-dataset uses.
READER = CadReader()


def build_cad_dataset(inputs: Iterable[str | os.PathLike], out_dir: str | os.PathLike,
                      options: BuildOptions | None = None, **kwargs) -> Manifest:
    """``build_dataset`` of the models in STEP files and folders (``find_sources``), read by
    ``READER``; ``kwargs`` as ``nerve_cad.data.dataset.build_dataset``'s.

    Raises:
        NerveInputError: as ``find_sources`` and ``build_dataset``.
    """
    return build_dataset(find_sources(inputs), out_dir, options, reader=READER, **kwargs)

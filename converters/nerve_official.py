"""Our dataset items <-> the per-model pickles of the official NerVE code.

The official code keeps one folder per model holding (names as it writes them):

- ``nerve_reso{r}.pkl``: ``{"grid_size": r, "cube_idx": (M,3) int64 (np.argwhere order, i.e.
  sorted by i, then j, then k), "cube_points": (M,3) float64 curve points in *global*
  normalised coordinates (offset included), "cube_tan": (M,3) float64 unit tangents,
  "cube_faces": (M,3) bool, "stable_offset": (3,) float64}``. ``cube_faces[m, a]`` flags the
  face of cube m on its ``-e_a`` side, i.e. the curve passes into ``cube_idx[m] - e_a`` (the
  convention of our ``NerveGrid``). Its loader turns the points cube-local with
  ``(p - centre) * r``, which is our ``[-1, 1]^3`` cube-local scale.
- ``nerve_reso{r}_curve.pkl``: ``{"points", "edges", "stable_offset"}``, the PWL graph of the
  grid (cube points joined along face flags).
- ``pc_obj.pkl``: ``{"pc": (N,3) float64 cloud in the normalised frame plus the offset,
  "pc_grid_idx": (N,3) int64 floor((pc + 1) / l), "pc_KNN_idx": (N,8) int64 k-nearest
  neighbours (the point itself first), "cube_grid_idx": (C,3) int64 cubes holding points,
  dilated by their 26 neighbours, "grid_size", "leaf_size": 8, "stable_offset"}``.
- ``step_edge_reso{r}.pkl``: the GT curves as samples: ``{"vertices": (V,3), "edge{i}":
  {"is_closed", "type", "parameters", "samples": (K,3)}}`` in the frame *without* the offset
  (the official labeller adds it).

``stable_offset`` is the official labeller's random shift of the model (a fraction of a
cube) that keeps samples off grid planes. Our labeller needs none (exact traversal with a
tie rule), so exports write a zero offset; imports keep the official geometry as it is
(cubes were computed on the shifted model) and fold the offset into the item's frame:
``frame_center = -stable_offset``, ``frame_scale = 1``, so ``from_frame`` gives the
official normalised model without offset. The official files do not keep the model's own
coordinates, so an imported item's "model coordinates" are that normalised frame.

Pickles can run code when loaded: :func:`import_official` uses an unpickler that only
accepts numpy arrays and plain Python containers.
"""

from __future__ import annotations

import io
import os
import pickle
from pathlib import Path

import numpy as np

from nerve_cad.errors import NerveInputError
from nerve_cad.graph.pwl import merge_close_ends, trace_paths
from nerve_cad.io import atomic_open
from nerve_cad.values.grid import PWLGraph, cube_index

__all__ = [
    "export_official",
    "import_official",
    "KNN_SIZE",
]

#: The official point encoder's neighbourhood size (seed 000, Sec. A.1).
KNN_SIZE = 8


# --------------------------------------------------------------------------- helpers


def _atomic_pickle(path: Path, obj) -> None:
    with atomic_open(path, "wb") as fh:
        pickle.dump(obj, fh, protocol=4)


class _SafeUnpickler(pickle.Unpickler):
    _ALLOWED = {
        ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
        ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
        ("numpy.core.numeric", "_frombuffer"), ("numpy._core.numeric", "_frombuffer"),
        ("numpy", "ndarray"), ("numpy", "dtype"), ("builtins", "bool"),
    }

    def find_class(self, module, name):
        if (module, name) in self._ALLOWED:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refusing to load {module}.{name}")


def _load_pickle(path: Path):
    try:
        return _SafeUnpickler(io.BytesIO(path.read_bytes())).load()
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError) as err:
        raise NerveInputError(path, f"not a readable NerVE pickle ({err}); only numpy arrays "
                              "and plain containers are accepted") from err


def _tangents(points: np.ndarray, gt_points: np.ndarray, gt_edges: np.ndarray) -> np.ndarray:
    """Unit tangent of the GT segment nearest each point (zeros when there is no GT)."""
    if gt_edges.shape[0] == 0 or points.shape[0] == 0:
        return np.zeros_like(points)
    from scipy.spatial import cKDTree

    a, b = gt_points[gt_edges[:, 0]], gt_points[gt_edges[:, 1]]
    _, j = cKDTree(0.5 * (a + b)).query(points)
    d = b[j] - a[j]
    n = np.linalg.norm(d, axis=1, keepdims=True)
    return np.where(n > 0, d / np.where(n > 0, n, 1.0), 0.0)


def _grid_pwl(cubes: np.ndarray, faces: np.ndarray, points: np.ndarray, r: int):
    lin = cube_index(cubes.astype(np.int64), r)
    index = {int(v): m for m, v in enumerate(lin)}
    edges = []
    for m in range(cubes.shape[0]):
        for a in range(3):
            if faces[m, a]:
                nb = cubes[m].copy()
                nb[a] -= 1
                j = index.get(int(cube_index(nb, r)))
                if j is not None:
                    edges.append([m, j])
    return {"points": points, "edges": edges}


# --------------------------------------------------------------------------- export


def export_official(item_npz: str | os.PathLike, out_dir: str | os.PathLike,
                    resolution: int) -> list[Path]:
    """Write one item as the official per-model pickles into ``out_dir`` (the model's folder).

    Writes ``nerve_reso{r}.pkl``, ``nerve_reso{r}_curve.pkl``, ``pc_obj.pkl`` and
    ``step_edge_reso{r}.pkl`` (each atomically), with a zero ``stable_offset``. Tangents
    (``cube_tan``) are those of the nearest GT polyline segment.

    Returns:
        the paths written.

    Raises:
        NerveInputError: the item is unreadable or has no grid at ``resolution``.
    """
    from scipy.ndimage import binary_dilation
    from scipy.spatial import cKDTree

    src = Path(item_npz)
    r = int(resolution)
    try:
        with np.load(src, allow_pickle=False) as z:
            d = {k: z[k] for k in z.files}
    except (OSError, ValueError) as err:
        raise NerveInputError(src, f"not a readable dataset item ({err})") from err
    for key in (f"r{r}_cubes", f"r{r}_faces", f"r{r}_points", "points"):
        if key not in d:
            raise NerveInputError(src, f"no {key} in the item; build it with --resolution {r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    offset = np.zeros(3)
    l = 2.0 / r
    cubes = d[f"r{r}_cubes"].astype(np.int64)
    local = d[f"r{r}_points"].astype(np.float64)
    glob = -1.0 + (cubes + 0.5) * l + local * (l / 2.0) + offset
    gt_p = d.get("gt_points", np.zeros((0, 3))).astype(np.float64)
    gt_e = d.get("gt_edges", np.zeros((0, 2), np.int64)).astype(np.int64)
    faces = d[f"r{r}_faces"].astype(bool)
    written = []

    nerve = {"grid_size": r, "cube_idx": cubes, "cube_points": glob,
             "cube_tan": _tangents(glob - offset, gt_p, gt_e), "cube_faces": faces,
             "stable_offset": offset}
    p = out / f"nerve_reso{r}.pkl"
    _atomic_pickle(p, nerve)
    written.append(p)
    p = out / f"nerve_reso{r}_curve.pkl"
    _atomic_pickle(p, {**_grid_pwl(cubes, faces, glob, r), "stable_offset": offset})
    written.append(p)

    pc = d["points"].astype(np.float64) + offset
    pcid = np.clip(np.floor((pc + 1.0) / l), 0, r - 1).astype(np.int64)
    occ = np.zeros((r, r, r), dtype=bool)
    occ[pcid[:, 0], pcid[:, 1], pcid[:, 2]] = True
    occ = binary_dilation(occ, structure=np.ones((3, 3, 3), dtype=bool))
    k = min(KNN_SIZE, pc.shape[0])
    _, knn = cKDTree(pc).query(pc, k=k)
    pc_obj = {"pc": pc, "pc_grid_idx": pcid, "pc_KNN_idx": np.asarray(knn, np.int64).reshape(
        pc.shape[0], k), "cube_grid_idx": np.argwhere(occ).astype(np.int64), "grid_size": r,
        "leaf_size": KNN_SIZE, "stable_offset": offset}
    p = out / "pc_obj.pkl"
    _atomic_pickle(p, pc_obj)
    written.append(p)

    chains = [(path.vertices, path.closed) for path in trace_paths(PWLGraph(gt_p, gt_e))]
    ends = sorted({int(c[0]) for c, closed in chains if not closed}
                  | {int(c[-1]) for c, closed in chains if not closed})
    step = {"vertices": gt_p[ends] if ends else np.zeros((0, 3))}
    for i, (chain, closed) in enumerate(chains):
        s = gt_p[chain]
        seg = np.linalg.norm(np.diff(s, axis=0), axis=1)
        step[f"edge{i}"] = {"is_closed": bool(closed), "type": "Polyline",
                            "parameters": np.concatenate([[0.0], np.cumsum(seg)]),
                            "samples": s}
    p = out / f"step_edge_reso{r}.pkl"
    _atomic_pickle(p, step)
    written.append(p)
    return written


# --------------------------------------------------------------------------- import


def import_official(folder: str | os.PathLike, *, merge_tolerance: float = 1e-6) -> dict:
    """Read an official per-model folder as an item dict (the keys of our ``.npz`` items).

    Every ``nerve_reso{r}.pkl`` becomes ``r{r}_cubes/faces/points``; the cloud comes from
    ``pc_obj.pkl`` (or the first other ``*.pkl`` holding ``pc``); ``gt_points``/``gt_edges``
    from ``step_edge_reso{r}.pkl`` when present (chains' shared end points merged), else
    empty. Coordinates stay the official ones (offset included); ``frame_center =
    -stable_offset``, ``frame_scale = 1``.

    Raises:
        NerveInputError: missing folder, no ``nerve_reso*.pkl``, unreadable pickles, or
            pickles disagreeing on ``stable_offset``.
    """
    root = Path(folder)
    if not root.is_dir():
        raise NerveInputError(root, "no such folder; give an official NerVE model folder")
    grids = sorted(p for p in root.glob("nerve_reso*.pkl") if not p.stem.endswith("_curve"))
    if not grids:
        raise NerveInputError(root, "no nerve_reso{r}.pkl in the folder")
    item: dict = {}
    offset = None

    def check_offset(p, off):
        nonlocal offset
        off = np.broadcast_to(np.asarray(0.0 if off is None else off, np.float64), (3,)).copy()
        if offset is None:
            offset = off
        elif not np.allclose(off, offset, atol=1e-12):
            raise NerveInputError(p, f"stable_offset {off} differs from {offset} of the other "
                                  "files of this model")

    for p in grids:
        d = _load_pickle(p)
        try:
            r = int(d["grid_size"])
            cubes = np.asarray(d["cube_idx"], np.int64).reshape(-1, 3)
            faces = np.asarray(d["cube_faces"], bool).reshape(-1, 3)
            glob = np.asarray(d["cube_points"], np.float64).reshape(-1, 3)
        except (KeyError, TypeError, ValueError) as err:
            raise NerveInputError(p, f"missing or malformed field ({err})") from err
        check_offset(p, d.get("stable_offset"))
        l = 2.0 / r
        local = (glob - (-1.0 + (cubes + 0.5) * l)) * (2.0 / l)
        order = np.lexsort((cubes[:, 2], cubes[:, 1], cubes[:, 0]))
        item[f"r{r}_cubes"] = cubes[order].astype(np.int32)
        item[f"r{r}_faces"] = faces[order]
        item[f"r{r}_points"] = np.clip(local[order], -1.0, 1.0).astype(np.float32)
    pcs = [root / "pc_obj.pkl"] if (root / "pc_obj.pkl").is_file() else []
    pcs += sorted(p for p in root.glob("*.pkl") if p not in pcs and p not in grids
                  and not p.stem.endswith("_curve") and not p.stem.startswith("step_edge"))
    for p in pcs:
        d = _load_pickle(p)
        if isinstance(d, dict) and "pc" in d:
            check_offset(p, d.get("stable_offset"))
            item["points"] = np.asarray(d["pc"], np.float64).reshape(-1, 3).astype(np.float32)
            break
    else:
        raise NerveInputError(root, "no point cloud pickle (pc_obj.pkl with 'pc')")
    gt_p, gt_e = np.zeros((0, 3)), np.zeros((0, 2), np.int64)
    steps = sorted(root.glob("step_edge_reso*.pkl"))
    if steps:
        d = _load_pickle(steps[0])
        pts, eds, ends, base = [], [], [], 0
        for key in sorted((k for k in d if str(k).startswith("edge")),
                          key=lambda k: int(str(k)[4:]) if str(k)[4:].isdigit() else 0):
            s = np.asarray(d[key]["samples"], np.float64).reshape(-1, 3) + offset
            closed = bool(d[key].get("is_closed", False))
            if closed and s.shape[0] > 2 and np.allclose(s[0], s[-1]):
                s = s[:-1]
            k = s.shape[0]
            idx = np.arange(base, base + k)
            e = np.stack([idx[:-1], idx[1:]], axis=1)
            if closed and k > 2:
                e = np.vstack([e, [[idx[-1], idx[0]]]])
            else:
                ends += [base, base + k - 1]
            pts.append(s)
            eds.append(e)
            base += k
        if pts:
            gt_p, gt_e = merge_close_ends(np.vstack(pts), np.vstack(eds).astype(np.int64),
                                      np.asarray(ends, np.int64), merge_tolerance)
    item["gt_points"] = gt_p.astype(np.float32)
    item["gt_edges"] = gt_e.astype(np.int64)
    item["frame_center"] = -offset
    item["frame_scale"] = np.float64(1.0)
    item["id"] = root.name
    item["source"] = str(root)
    return item

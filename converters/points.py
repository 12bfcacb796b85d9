"""Point files in and out: PLY, XYZ, PCD, NPY point clouds and OBJ/STL/OFF/PLY meshes.

One suffix registry, :data:`LOADERS` (``{".ply": loader, ...}``), as trimesh's ``exchange``
modules do; :func:`load_points` dispatches on it and an unknown suffix raises an error listing
the supported ones. Meshes are turned into points by area-uniform surface sampling.

Formats:

- ``.ply``: points, or a mesh (sampled) when it has faces; read through trimesh.
- ``.xyz`` / ``.txt``: whitespace separated text, ``x y z`` per line, extra columns ignored,
  ``#`` starts a comment.
- ``.pcd``: Point Cloud Library files, ``DATA ascii`` or ``DATA binary`` with fields
  ``x y z`` (other fields skipped); also ``binary_compressed`` (LZF); read by
  :mod:`converters.pcd`.
- ``.npy``: a numeric array of shape (N, 3) or (N, >=3) (first three columns used).
- ``.obj`` / ``.stl`` / ``.off``: meshes, sampled to points; read through trimesh with the
  file's vertex order kept (``process=False``), so ABC's YAML indices stay valid.

Every problem with an input file raises :class:`nerve_cad.errors.NerveInputError` naming the
file, the problem and what to do (missing file, a folder, empty file, unreadable bytes, zero
points, NaN/inf coordinates, wrong array shape).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from nerve_cad.constants import DEFAULT_POINTS
from nerve_cad.data.sampling import sample_surface
from nerve_cad.errors import NerveInputError, first_line
from nerve_cad.io import atomic_open

from .pcd import read_pcd

__all__ = [
    "LOADERS",
    "MESH_SUFFIXES",
    "POINT_SUFFIXES",
    "SAVERS",
    "PointCloud",
    "check_file",
    "load_mesh",
    "load_points",
    "read_file",
    "save_points",
    "supported_suffixes",
]


class PointCloud(NamedTuple):
    """Points read from a file, in the file's own coordinates and units.

    Attributes:
        points: (N, 3) float64.
        source_kind: ``"points"`` (read as stored) or ``"mesh"`` (sampled from a surface).
        n_raw: points stored in the file (point files) or mesh vertices (meshes).
    """

    points: np.ndarray
    source_kind: str
    n_raw: int


class _Mesh(NamedTuple):
    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int64


# ----------------------------------------------------------------------------- checks


def check_file(path: str | os.PathLike) -> Path:
    """Return ``path`` as a Path after checking it names a non-empty, readable file.

    Raises:
        NerveInputError: missing, a folder, empty, or unreadable.
    """
    p = Path(path)
    if not p.exists():
        raise NerveInputError(p, "no such file; check the path and spelling")
    if p.is_dir():
        raise NerveInputError(p, "is a folder, not a file; give the path of one file in it")
    try:
        size = p.stat().st_size
    except OSError as err:
        raise NerveInputError(p, f"cannot read the file ({err.strerror})") from err
    if size == 0:
        raise NerveInputError(p, "file is empty (0 bytes); re-export or re-copy it")
    if not os.access(p, os.R_OK):
        raise NerveInputError(p, "file is not readable; check its permissions")
    return p


def _check_points(arr, path: Path, what: str) -> np.ndarray:
    """Validate an array as (N, >=3) finite numbers; return (N, 3) float64."""
    arr = np.asarray(arr)
    if arr.dtype.kind not in "fiub":
        raise NerveInputError(
            path, f"{what} holds {arr.dtype} values, not numbers; store x y z as floats"
        )
    if arr.ndim == 1 and arr.size in (0, 3):
        arr = arr.reshape(-1, 3)
    if arr.ndim != 2 or arr.shape[1] < 3:
        raise NerveInputError(
            path, f"{what} has shape {arr.shape}; expected (N, 3) or (N, >=3) with x y z first"
        )
    if arr.shape[0] == 0:
        raise NerveInputError(
            path,
            f"{what} has zero points; the file holds no point data (only a header or comments?)",
        )
    pts = np.ascontiguousarray(arr[:, :3], dtype=np.float64)
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        raise NerveInputError(
            path,
            f"{int(bad.sum())} of {len(pts)} points have NaN or infinite coordinates; "
            "remove them (e.g. drop rows where any of x y z is not finite) and retry",
        )
    return pts


def _check_mesh(vertices, faces, path: Path) -> _Mesh:
    v = _check_points(vertices, path, "the mesh's vertex list")
    f = np.asarray(faces)
    if f.size == 0:
        f = np.zeros((0, 3), dtype=np.int64)
    if f.ndim != 2 or f.shape[1] != 3:
        raise NerveInputError(path, f"faces have shape {f.shape}; expected triangles (F, 3)")
    f = f.astype(np.int64)
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise NerveInputError(
            path,
            f"a face refers to vertex {int(f.max())} but the mesh has {len(v)} vertices; "
            "the file is truncated or corrupt",
        )
    return _Mesh(v, f)


# ----------------------------------------------------------------------------- readers


def _read_xyz(path: Path) -> np.ndarray:
    try:
        with open(path, encoding="utf-8") as fh, warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data": checked below
            data = np.loadtxt(fh, comments="#", usecols=(0, 1, 2), ndmin=2, dtype=np.float64)
    except UnicodeDecodeError as err:
        raise NerveInputError(
            path, "is not text (undecodable bytes); an XYZ file is lines of 'x y z'"
        ) from err
    except (ValueError, IndexError) as err:
        msg = first_line(err)
        raise NerveInputError(
            path, f"cannot read as XYZ text ({msg}); expected lines of 'x y z [more columns]'"
        ) from err
    return data


def _check_npy_size(path: Path) -> None:
    """Refuse an .npy whose header declares more data than the file holds (before numpy
    allocates what the header asks for: a 1 KB file may declare terabytes)."""
    fmt = np.lib.format
    with open(path, "rb") as fh:
        major, _ = fmt.read_magic(fh)
        read = fmt.read_array_header_1_0 if major == 1 else fmt.read_array_header_2_0
        shape, _, dtype = read(fh, max_header_size=10000)
        have = os.fstat(fh.fileno()).st_size - fh.tell()
    need = int(np.prod(shape, dtype=object)) * dtype.itemsize
    if dtype.hasobject:
        raise ValueError("it holds Python objects, not numbers")
    if need > have:
        raise ValueError(f"its header declares shape {shape} of {dtype} ({need} bytes) but "
                         f"the file holds {have}: truncated or forged")


def _read_npy(path: Path) -> np.ndarray:
    with open(path, "rb") as fh:
        magic = fh.read(6)
    if magic != b"\x93NUMPY":
        raise NerveInputError(
            path, "is not a NumPy .npy file (no NumPy header); save the array with numpy.save"
        )
    try:
        _check_npy_size(path)
        arr = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as err:
        msg = first_line(err)
        raise NerveInputError(
            path, f"cannot read as a NumPy .npy array ({msg}); save it with numpy.save"
        ) from err
    if isinstance(arr, np.lib.npyio.NpzFile):  # pragma: no cover - .npz named .npy
        arr.close()
        raise NerveInputError(path, "is an .npz archive, not an .npy array")
    return arr


def _read_trimesh(path: Path, file_type: str):
    """Read with trimesh keeping vertex order; returns points (N,3) or a _Mesh."""
    try:
        import trimesh
    except ImportError as err:  # pragma: no cover
        raise NerveInputError(
            path, "reading this format needs trimesh: pip install trimesh"
        ) from err
    try:
        with warnings.catch_warnings():  # bad values are reported once, by the checks below
            warnings.simplefilter("ignore")
            obj = trimesh.load(path, file_type=file_type, process=False, maintain_order=True)
    except NerveInputError:
        raise
    except Exception as err:  # trimesh raises many kinds on bad bytes
        msg = first_line(err)
        if isinstance(err, (ImportError, UnicodeDecodeError)):  # text decoding of binary junk
            msg = "undecodable bytes"
        raise NerveInputError(
            path, f"cannot read as {file_type.upper()} ({msg[:120]}); re-export the file"
        ) from err
    if isinstance(obj, trimesh.Scene):
        geoms = list(obj.geometry.values())
        meshes = [g for g in geoms if isinstance(g, trimesh.Trimesh)]
        if meshes:
            obj = trimesh.util.concatenate(meshes) if len(meshes) > 1 else meshes[0]
        elif geoms:
            obj = geoms[0]
        else:
            raise NerveInputError(path, f"the {file_type.upper()} file holds no geometry")
    if isinstance(obj, trimesh.Trimesh) and len(obj.faces):
        return _check_mesh(np.asarray(obj.vertices), np.asarray(obj.faces), path)
    verts = np.asarray(getattr(obj, "vertices", np.zeros((0, 3))))
    return _check_points(verts, path, f"the {file_type.upper()} vertex list")


def _trimesh_reader(file_type: str):
    return lambda path: _read_trimesh(path, file_type)


#: The suffix registry: suffix -> reader(path) returning points (N, >=3) or a mesh
#: (vertices, faces); read_file / load_points validate what it returns.
LOADERS: dict[str, Callable[[Path], object]] = {
    ".ply": _trimesh_reader("ply"),
    ".xyz": _read_xyz,
    ".txt": _read_xyz,
    ".pcd": read_pcd,
    ".npy": _read_npy,
    ".obj": _trimesh_reader("obj"),
    ".stl": _trimesh_reader("stl"),
    ".off": _trimesh_reader("off"),
}

POINT_SUFFIXES = (".ply", ".xyz", ".txt", ".pcd", ".npy")
MESH_SUFFIXES = (".obj", ".stl", ".off", ".ply")


def supported_suffixes() -> list[str]:
    """Suffixes :func:`load_points` reads, sorted."""
    return sorted(LOADERS)


def _suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in LOADERS:
        raise NerveInputError(
            path,
            f"unknown point file type {suffix or '(no suffix)'!r}; supported: "
            + ", ".join(supported_suffixes()),
        )
    return suffix


def read_file(path: str | os.PathLike) -> np.ndarray | _Mesh:
    """Read a point or mesh file as stored, without sampling.

    Returns:
        (N, 3) float64 points, or a mesh ``(vertices (V, 3) float64, faces (F, 3) int64)``
        (a NamedTuple with ``.vertices`` and ``.faces``) for files with faces.

    Raises:
        NerveInputError: unknown suffix or any problem with the file.
    """
    p = check_file(path)
    suffix = _suffix(p)
    out = LOADERS[suffix](p)
    if isinstance(out, _Mesh):
        return out
    return _check_points(out, p, "the point data")


# ----------------------------------------------------------------------------- sampling


def _mesh_area(mesh: _Mesh) -> float:
    tri = mesh.vertices[mesh.faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return float(0.5 * np.linalg.norm(cross, axis=1).sum())


# ----------------------------------------------------------------------------- public API


def load_points(
    path: str | os.PathLike, *, mesh_points: int = DEFAULT_POINTS, seed: int = 0
) -> PointCloud:
    """Read a point cloud, or sample a mesh file's surface to one.

    Args:
        path: a file with one of :func:`supported_suffixes`.
        mesh_points: points sampled (area-uniform) when the file is a mesh.
        seed: random seed of the mesh sampling.

    Returns:
        PointCloud with points (N, 3) float64 in the file's own coordinates.

    Raises:
        NerveInputError: unknown suffix, missing/empty/unreadable file, zero points,
            NaN or infinite coordinates, wrong array shape, a mesh of zero area.
    """
    data = read_file(path)
    if isinstance(data, _Mesh):
        if mesh_points < 1:
            raise NerveInputError(None, f"mesh_points must be >= 1, got {mesh_points}")
        if _mesh_area(data) <= 0.0:
            raise NerveInputError(path, "the mesh's faces have zero total area; nothing to sample")
        pts = sample_surface(data.vertices, data.faces, int(mesh_points), seed=seed)
        return PointCloud(pts, "mesh", len(data.vertices))
    return PointCloud(data, "points", len(data))


def load_mesh(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh (OBJ, STL, OFF, or PLY with faces), vertex order as in the file.

    Returns:
        ``(vertices (V, 3) float64, faces (F, 3) int64)``.

    Raises:
        NerveInputError: unknown suffix, not a mesh (no faces), or a bad file.
    """
    p = check_file(path)
    suffix = p.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise NerveInputError(
            p,
            f"unknown mesh type {suffix or '(no suffix)'!r}; supported: "
            + ", ".join(sorted(set(MESH_SUFFIXES))),
        )
    data = LOADERS[suffix](p)
    if not isinstance(data, _Mesh):
        raise NerveInputError(p, "has vertices but no faces; it is a point cloud, not a mesh")
    return data.vertices, data.faces


def _atomic_write(path: Path, write: Callable[[object], None], *, binary: bool) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "wb" if binary else "w") as fh:  # mode as open() gives
        write(fh)


def _write_ply(points: np.ndarray, fh) -> None:
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment written by nerve-cad\n"
        f"element vertex {len(points)}\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    )
    fh.write(header.encode("ascii"))
    fh.write(np.ascontiguousarray(points, dtype="<f4").tobytes())


def _write_xyz(points: np.ndarray, fh) -> None:
    np.savetxt(fh, points, fmt="%.9g")


def _write_npy(points: np.ndarray, fh) -> None:
    np.save(fh, points)


#: Suffix -> (writer(points, fh), binary?) for save_points.
SAVERS = {".ply": (_write_ply, True), ".xyz": (_write_xyz, False), ".npy": (_write_npy, True)}


def save_points(points, path: str | os.PathLike) -> Path:
    """Write points (N, 3) to ``.ply`` (binary float32), ``.xyz`` (text) or ``.npy`` (float64).

    The file is written to a temporary name in the same folder and renamed, so a failed
    write never leaves a half-written file.

    Returns:
        The path written.

    Raises:
        NerveInputError: unknown suffix.
        ValueError: points not (N, 3) finite numbers.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in SAVERS:
        raise NerveInputError(
            p,
            f"cannot write {suffix or '(no suffix)'!r} point files; use one of "
            + ", ".join(sorted(SAVERS)),
        )
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
    if not np.isfinite(pts).all():
        raise ValueError(f"{int((~np.isfinite(pts)).any(axis=1).sum())} points are not finite")
    writer, binary = SAVERS[suffix]
    _atomic_write(p, lambda fh: writer(pts, fh), binary=binary)
    return p

"""Reading a dataset item ``{id}.npz`` (keys in docs/dataset-format.md): one reader and one
validator for every command that reads items (``curves``, ``train``, ``evaluate``).

A damaged or forged item (truncated zip, NaN or huge coordinates, cubes outside the grid,
arrays of the wrong shape or type) is refused with a one-line ``NerveInputError`` naming the
file and the key, never passed on to fail somewhere deep in the network or the back end.
"""

from __future__ import annotations

import os
import re
import zipfile
from pathlib import Path

import numpy as np

from ..errors import NerveInputError
from ..values.frame import Frame
from ..values.grid import NerveGrid

__all__ = ["load_item", "item_grid", "item_frame", "item_resolutions", "is_scan_item",
           "POINT_BOUND"]

#: Largest |coordinate| of an item's points in the frame (the part's box is [-0.9, 0.9]^3;
#: noise and outliers of a scan stay well inside this).
POINT_BOUND = 4.0
_STRINGS = ("id", "source", "build_key", "cloud", "source_sha256")


def _coords(arrays: dict, key: str, path, *, required: bool) -> None:
    """``arrays[key]`` must be a finite (N, 3) float array within POINT_BOUND."""
    if key not in arrays:
        if required:
            raise NerveInputError(path, f"item has no {key!r} array; rebuild it")
        return
    a = arrays[key]
    if a.dtype.kind not in "fiu" or a.ndim != 2 or a.shape[1] != 3:
        raise NerveInputError(path, f"{key!r} must be (N, 3) numbers, got {a.dtype} "
                              f"{a.shape}")
    if not np.isfinite(a).all():
        raise NerveInputError(path, f"{key!r} holds non-finite values")
    if a.size and np.abs(a).max() > POINT_BOUND:
        raise NerveInputError(path, f"{key!r} reaches {np.abs(a).max():.3g}, outside the "
                              f"frame (|x| <= {POINT_BOUND}); the item is damaged")


def load_item(path: str | os.PathLike, *, points: bool = True) -> dict:
    """The arrays of an item file, checked (strings as ``str``). ``points=False``: an item
    without a point cloud is accepted (``curves`` needs only the grid and the frame).

    Raises:
        NerveInputError: missing or unreadable file, or an array of the wrong shape, type
            or range (points, frame, GT polyline; grids are checked by :func:`item_grid`).
    """
    path = Path(path)
    if not path.is_file():
        raise NerveInputError(path, "no such file; give a dataset item {id}.npz")
    try:
        with np.load(path, allow_pickle=False) as z:
            if not isinstance(z, np.lib.npyio.NpzFile):
                raise NerveInputError(path, "is a single .npy array, not an .npz item")
            arrays = {k: z[k] for k in z.files}
    except NerveInputError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as err:
        raise NerveInputError(path, f"not a readable .npz dataset item ({err}); rebuild it "
                              "with build-dataset") from err
    except AttributeError as err:  # np.load of a plain .npy returns an ndarray
        raise NerveInputError(path, "is not an .npz dataset item") from err
    for k in _STRINGS:
        if k in arrays:
            arrays[k] = str(arrays[k])
    _coords(arrays, "points", path, required=points)
    if "points" in arrays and len(arrays["points"]) == 0:
        raise NerveInputError(path, "item has no points")
    _coords(arrays, "gt_points", path, required=False)
    if "gt_edges" in arrays:
        e = arrays["gt_edges"]
        n = len(arrays.get("gt_points", ()))
        if e.dtype.kind not in "iu" or e.ndim != 2 or e.shape[1] != 2 or (
                e.size and (e.min() < 0 or e.max() >= n)):
            raise NerveInputError(path, f"'gt_edges' must be (E, 2) indices into the {n} "
                                  "gt_points")
    return arrays


def is_scan_item(arrays) -> bool:
    """Whether an item's cloud is a simulated scan (its ``cloud`` string is ``scan:N``, from
    ``build-dataset --scan-views``), to be scored against the GT it saw; items built before
    the key existed are surface samples."""
    return str(arrays.get("cloud", "")).startswith("scan")


def item_resolutions(arrays: dict) -> list[int]:
    """The resolutions r an item has a grid for (``r{r}_cubes`` keys), ascending."""
    return sorted(int(m.group(1)) for k in arrays if (m := re.fullmatch(r"r(\d+)_cubes", k)))


def item_grid(arrays: dict, resolution: int, path) -> NerveGrid:
    """The item's ground-truth grid at ``resolution``, checked.

    Raises:
        NerveInputError: no grid at that resolution, or cubes / faces / points of the wrong
            type, shape or range.
    """
    r = int(resolution)
    p = f"r{r}_"
    if p + "cubes" not in arrays:
        have = ", ".join(map(str, item_resolutions(arrays))) or "none"
        raise NerveInputError(path, f"no grid at resolution {r}; it has {have}; rebuild the "
                              "dataset with this resolution or pass the one it has")
    cubes, faces, points = (arrays.get(p + k) for k in ("cubes", "faces", "points"))
    if faces is None or points is None:
        raise NerveInputError(path, f"the r = {r} grid lacks its faces or points")
    if cubes.dtype.kind not in "iu" or cubes.ndim != 2 or cubes.shape[1] != 3:
        raise NerveInputError(path, f"{p}cubes must be (M, 3) integers, got {cubes.dtype} "
                              f"{cubes.shape}")
    if faces.dtype.kind not in "biu" or faces.shape != cubes.shape:
        raise NerveInputError(path, f"{p}faces must be (M, 3) flags like {p}cubes")
    if points.dtype.kind != "f" or points.shape != cubes.shape or not (
            np.isfinite(points).all() and (points.size == 0 or np.abs(points).max() <= 1.0001)):
        raise NerveInputError(path, f"{p}points must be (M, 3) finite cube-local points in "
                              "[-1, 1]")
    if cubes.size and (cubes.min() < 0 or cubes.max() >= r):
        raise NerveInputError(path, f"{p}cubes holds indices outside [0, {r})")
    return NerveGrid(r, cubes, faces, points)


def item_frame(arrays: dict, path) -> Frame:
    """The item's frame (model units <- frame), checked.

    Raises:
        NerveInputError: missing, or not a finite centre (3,) and a positive scale ().
    """
    for k in ("frame_center", "frame_scale"):
        if k not in arrays:
            raise NerveInputError(path, f"missing {k!r}; cannot map curves back to the model")
    center, scale = np.asarray(arrays["frame_center"]), np.asarray(arrays["frame_scale"])
    if center.shape != (3,) or not np.isfinite(center).all():
        raise NerveInputError(path, f"frame_center must be 3 finite numbers, got {center}")
    if scale.shape != () or not (np.isfinite(scale) and scale > 0):
        raise NerveInputError(path, f"frame_scale must be one positive number, got {scale}")
    return Frame(center.astype(np.float64), float(scale))

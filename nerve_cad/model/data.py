"""Training data: a torch Dataset over a folder of dataset items, with scan augmentation.

A folder holds ``{id}.npz`` items and (normally) ``manifest.json`` (docs/dataset-format.md).
Each item has ``points`` (N, 3) float32 in the frame and, per resolution r, ``r{r}_cubes``,
``r{r}_faces``, ``r{r}_points`` (a ``NerveGrid``); ``gt_points``/``gt_edges`` (the GT PWL)
are needed only for arbitrary rotations.

Splits: an item's split is the manifest entry's ``"split"`` (``train``/``val``/``test``);
items without one are assigned by a stable hash of the id (``VAL_SHARE`` to ``val``, the rest
to ``train``). Items whose manifest status is a failure are skipped. An item whose cloud is
a simulated scan (``build-dataset --scan-views``: its ``cloud`` says ``scan:N``) is asked for
the GT cubes within one cube of a cube holding one of its points only, the GT ``evaluate``
scores a scan against: a curve on a side no view saw is not asked for.

Augmentation (``augment=True``), drawn per item from ``(seed, epoch, index)``:

- ``rotations="axis"`` (default): one of the 48 signed axis permutations (the 24 rotations
  of the cube and their mirror images). They map the grid onto itself exactly, so the GT grid
  is permuted (cubes, cube-local points and face flags, the flag moving to the other cube of
  its face when an axis is mirrored) with no re-voxelisation, and the frame stays valid (the
  bounding box stays centred, in [-0.9, 0.9]^3). One caveat: a GT curve lying exactly on a
  grid plane is labelled on the plane's higher side (``labels`` convention) and mirrored
  onto the lower side; both are valid cubes of that curve.
- ``rotations="any"``: a uniformly random rotation; the points and the GT PWL are rotated,
  the frame is refit to the rotated points' bounding box, and the GT is re-voxelised with
  ``nerve_cad.labels.voxelize.voxelize`` (slower; needs ``gt_points``/``gt_edges``).
- ``rotations="none"``.
- with probability ``view_probability``, the cloud cut to what 1 to ``max_views`` random
  viewpoints see (``nerve_cad.data.views``, hidden point removal), as a scan leaves it; the GT
  then keeps the cubes a deployed model decodes (within one cube of a cube holding a kept
  point): a curve no view saw is not asked for;
- a random point count in ``[min_points, max_points]`` (a subsample without replacement);
- Gaussian noise with probability ``noise_probability``, sigma uniform in
  ``[0, noise_max_cubes * l]`` (``l = 2 / r``; the paper tests l/4 and l/2).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from ..errors import NerveInputError
from ..values.grid import NerveGrid, cube_index

__all__ = [
    "NerveDataset",
    "SIGNED_PERMUTATIONS",
    "transform_grid",
    "item_split",
    "dataset_folders",
    "list_items",
    "plain_id",
    "VAL_SHARE",
]

#: Share of items without a manifest split that go to validation.
VAL_SHARE = 0.1
_FAILED = {"failed", "error", "timeout", "invalid"}

#: The 48 (perm, signs) pairs: new axis b takes old axis perm[b] times signs[b].
SIGNED_PERMUTATIONS: tuple[tuple[tuple[int, int, int], tuple[int, int, int]], ...] = tuple(
    (p, (sx, sy, sz))
    for p in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0))
    for sx in (1, -1)
    for sy in (1, -1)
    for sz in (1, -1)
)


def item_split(item_id: str, *, val_share: float = VAL_SHARE) -> str:
    """Stable ``"train"``/``"val"`` for an item id without a manifest split."""
    h = int.from_bytes(hashlib.sha1(item_id.encode()).digest()[:8], "big") / 2.0**64
    return "val" if h < val_share else "train"


def plain_id(item_id: str) -> bool:
    """Whether an item id is a plain file name: ``{id}.npz`` and ``{id}.png`` stay inside
    their folders (no separator, no ``..``, no absolute path, no NUL)."""
    return (bool(item_id) and item_id not in (".", "..") and "/" not in item_id
            and "\\" not in item_id and "\0" not in item_id and not item_id.startswith(".."))


def dataset_folders(dataset) -> list[Path]:
    """One dataset folder or several, as the list of folders (``train`` and the datasets
    take either)."""
    if isinstance(dataset, (str, os.PathLike)):
        return [Path(dataset)]
    return [Path(d) for d in dataset]


def list_items(root: str | os.PathLike, split: str | None = None) -> list[tuple[str, Path]]:
    """``(id, npz path)`` of the usable items of a dataset folder, optionally one split.

    Raises:
        NerveInputError: the folder does not exist, the manifest is unreadable, or it
            holds no items.
    """
    root = Path(root)
    if not root.is_dir():
        raise NerveInputError(root, "not a folder; pass a dataset folder made by build-dataset")
    manifest = root / "manifest.json"
    entries: list[tuple[str, Path, str]] = []
    if manifest.is_file():
        try:
            data = json.loads(manifest.read_text())
        except (OSError, ValueError) as err:
            raise NerveInputError(manifest, f"unreadable manifest ({err})") from err
        items = data.get("items", []) if isinstance(data, dict) else []
        for it in items:
            if not isinstance(it, dict) or "id" not in it:
                continue
            if str(it.get("status", "ok")).lower() in _FAILED:
                continue
            iid = str(it["id"])
            if not plain_id(iid):
                raise NerveInputError(manifest, f"item id {iid!r} is not a plain file name "
                                      "(no folders, no '..'); rebuild the manifest")
            path = root / f"{iid}.npz"
            if path.is_file():
                entries.append((iid, path, str(it.get("split") or item_split(iid))))
    else:
        for path in sorted(root.glob("*.npz")):
            entries.append((path.stem, path, item_split(path.stem)))
    if not entries:
        raise NerveInputError(root, "no dataset items (*.npz listed in manifest.json) found")
    return [(i, p) for i, p, s in entries if split is None or s == split]


def transform_grid(grid: NerveGrid, perm, signs) -> NerveGrid:
    """A NerveGrid under the signed axis permutation ``x'_b = signs[b] * x[perm[b]]``.

    Exact: cubes, cube-local points and face flags are permuted; along a mirrored axis
    a face flag moves to the cube on the other side of its face (``faces[m, a]`` names the
    face towards ``m - e_a``). A flag whose other cube is not in the grid is dropped.
    """
    r = grid.resolution
    perm = np.asarray(perm, dtype=np.int64)
    signs = np.asarray(signs, dtype=np.int64)
    cubes = grid.cubes.astype(np.int64)[:, perm]
    cubes = np.where(signs < 0, r - 1 - cubes, cubes)
    points = grid.points[:, perm] * signs.astype(np.float32)
    lin = cube_index(cubes, r)
    order = np.argsort(lin)
    cubes, points, lin = cubes[order], points[order], lin[order]
    old_faces = grid.faces[order][:, perm]
    faces = np.zeros_like(old_faces)
    for b in range(3):
        rows = np.nonzero(old_faces[:, b])[0]
        if signs[b] > 0:
            faces[rows, b] = True
            continue
        target = cubes[rows].copy()
        target[:, b] += 1  # the face now lies towards +e_b: flag the cube above it
        ok = target[:, b] < r
        target = target[ok]
        tl = cube_index(target, r)
        pos = np.clip(np.searchsorted(lin, tl), 0, max(len(lin) - 1, 0))
        hit = lin[pos] == tl if len(lin) else np.zeros(0, bool)
        faces[pos[hit], b] = True
    return NerveGrid(r, cubes, faces, points)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _seen_part(grid: NerveGrid, pts: np.ndarray, arrays) -> NerveGrid:
    """The GT cubes a scan item's cloud saw (as ``evaluate`` scores a scan); all of them for
    surface samples."""
    from ..data.item import is_scan_item

    if not is_scan_item(arrays):
        return grid
    from ..data.views import visible_grid

    return visible_grid(grid, pts)


class NerveDataset(torch.utils.data.Dataset):
    """Dataset items as training samples.

    Args:
        root: dataset folder, or a sequence of them (their items in turn: real and
            synthetic parts in one training set).
        split: "train", "val", "test" or None (all items).
        resolution: grid resolution r whose GT is read (``r{r}_*`` keys).
        augment: apply the augmentation above.
        rotations: "axis", "any" or "none".
        min_points, max_points: random point count range (augment only; without
            augmentation the first ``max_points`` points are kept if there are more).
        noise_probability, noise_max_cubes: Gaussian noise (augment only).
        view_probability, max_views: partial views (augment only).
        seed: base seed; ``set_epoch`` changes the draw each epoch.
        repeats: with several roots, how many times each root's items are listed (a
            sampling weight per folder; each copy draws its own augmentation).

    Items are dicts: ``id`` (str), ``points`` (N, 3) float32 tensor, ``cubes`` (M, 3) int64,
    ``faces`` (M, 3) bool, ``local`` (M, 3) float32 (cube-local GT points).

    Raises:
        NerveInputError: no items, or (when read) an item without the resolution's keys.
    """

    def __init__(
        self,
        root,
        *,
        split: str | None = "train",
        resolution: int = 32,
        augment: bool = False,
        rotations: str = "axis",
        min_points: int = 4096,
        max_points: int = 16384,
        noise_probability: float = 0.5,
        noise_max_cubes: float = 0.5,
        view_probability: float = 0.0,
        max_views: int = 3,
        seed: int = 0,
        repeats: Sequence[int] | None = None,
    ):
        if rotations not in ("axis", "any", "none"):
            raise ValueError(f"rotations must be 'axis', 'any' or 'none', got {rotations!r}")
        if max_points < 1 or (augment and not 1 <= min_points <= max_points):
            raise ValueError(f"need 1 <= min_points <= max_points, got {min_points}, {max_points}")
        roots = dataset_folders(root)
        repeats = [1] * len(roots) if repeats is None else [int(k) for k in repeats]
        if not roots or len(repeats) != len(roots) or min(repeats) < 1:
            raise ValueError(f"need one repeat count >= 1 per dataset folder, got {repeats} "
                             f"for {len(roots)} folders")
        self.items = [it for folder, k in zip(roots, repeats, strict=True)
                      for it in list_items(folder, split) * k]
        self.resolution = int(resolution)
        self.augment = bool(augment)
        self.rotations = rotations
        self.min_points, self.max_points = int(min_points), int(max_points)
        self.noise_probability = float(noise_probability)
        self.noise_max_cubes = float(noise_max_cubes)
        if not (0.0 <= float(view_probability) <= 1.0 and int(max_views) >= 1):
            raise ValueError(f"need view_probability in [0, 1] and max_views >= 1, got "
                             f"{view_probability}, {max_views}")
        self.view_probability, self.max_views = float(view_probability), int(max_views)
        self.seed = int(seed)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.items)

    def load(self, index: int) -> tuple[str, np.ndarray, NerveGrid, dict]:
        """The raw item: (id, points (N,3) float32, GT NerveGrid, the npz arrays)."""
        from ..data.item import item_grid, load_item

        iid, path = self.items[index]
        arrays = load_item(path)
        grid = item_grid(arrays, self.resolution, path)
        pts = np.asarray(arrays["points"], dtype=np.float32)
        return iid, pts, _seen_part(grid, pts, arrays), arrays

    def __getitem__(self, index: int) -> dict:
        iid, pts, grid, arrays = self.load(index)
        if self.augment:
            rng = np.random.default_rng([self.seed, self.epoch, int(index)])
            pts, grid = self._augment(rng, pts, grid, arrays)
        elif pts.shape[0] > self.max_points:
            pts = pts[: self.max_points]
        return {
            "id": iid,
            "points": torch.from_numpy(np.ascontiguousarray(pts, dtype=np.float32)),
            "cubes": torch.from_numpy(grid.cubes.astype(np.int64)),
            "faces": torch.from_numpy(grid.faces.copy()),
            "local": torch.from_numpy(grid.points.copy()),
        }

    def _augment(self, rng, pts, grid, arrays):
        r = self.resolution
        if self.rotations == "axis":
            perm, signs = SIGNED_PERMUTATIONS[int(rng.integers(len(SIGNED_PERMUTATIONS)))]
            pts = pts[:, list(perm)] * np.asarray(signs, dtype=np.float32)
            grid = transform_grid(grid, perm, signs)
        elif self.rotations == "any":
            if "gt_points" not in arrays or "gt_edges" not in arrays:
                raise NerveInputError(
                    self.items[0][1].parent, "rotations='any' needs gt_points/gt_edges"
                )
            from ..labels.voxelize import voxelize
            from ..values.frame import Frame

            rot = _random_rotation(rng)
            p = pts.astype(np.float64) @ rot.T
            g = np.asarray(arrays["gt_points"], dtype=np.float64) @ rot.T
            frame = Frame.from_points(p)
            pts = frame.to_frame(p).astype(np.float32)
            grid = voxelize(frame.to_frame(g), np.asarray(arrays["gt_edges"]), r)
            grid = _seen_part(grid, pts, arrays)
        if self.view_probability > 0 and rng.random() < self.view_probability:
            pts, grid = self._partial_view(rng, pts, grid)
        n = pts.shape[0]
        hi = min(self.max_points, n)
        lo = min(self.min_points, hi)
        count = int(rng.integers(lo, hi + 1))
        if count < n:
            pts = pts[rng.choice(n, size=count, replace=False)]
        if self.noise_max_cubes > 0 and rng.random() < self.noise_probability:
            sigma = rng.uniform(0.0, self.noise_max_cubes * 2.0 / r)
            pts = pts + rng.normal(0.0, sigma, pts.shape).astype(np.float32)
        return pts, grid

    def _partial_view(self, rng, pts, grid):
        """The points seen from 1 to ``max_views`` random views and the GT cubes within one
        cube of theirs; the whole cloud where the views see too little (under a tenth)."""
        from ..data.views import random_views, visible_grid

        seen = random_views(pts, rng, int(rng.integers(1, self.max_views + 1)))
        if len(seen) < max(64, len(pts) // 10):
            return pts, grid
        pts = pts[seen]
        return pts, visible_grid(grid, pts)

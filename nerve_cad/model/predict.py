"""Inference: a trained network's grid for one cloud, with test-time augmentation.

The network's output is averaged over exact symmetries of the grid (signed axis
permutations, ``TTA_TRANSFORMS``): the occupancy of every cube, the curve points and face
logits of the cubes likely to be kept. The occupancy is thresholded with hysteresis, as
Canny's edge detector does: a cube above ``threshold`` is occupied, and so is a cube above
``low_threshold`` that cubes above ``low_threshold`` join (26-neighbours) to one above
``threshold``; a faint stretch of a curve survives, a faint blob on its own does not. The
thresholds and the number of passes are the loaded model's (``NerveNet.threshold``,
``low_threshold`` and ``passes``; ``load_model`` reads the threshold and passes from the
model file) unless the caller gives them.

A face flag is set where the orientation logit is above 0, or above ``NOISY_FACE_LOGIT`` on
a noisy cloud (:func:`noise_level`; linear between the two ``NOISE_LEVELS``): noise lowers
the network's confidence in the links between curve cubes, which the PWL graph is made of.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from ..values.grid import NerveGrid, cube_index
from .config import (
    DETAIL_PROBABILITY,
    NOISE_LEVELS,
    NOISY_FACE_LOGIT,
    PASS_PROBABILITY,
    TTA_TRANSFORMS,
)
from .infer import Decoded, knn_offsets, probability

__all__ = ["TTA_TRANSFORMS", "Occupancy", "averaged_occupancy", "cloud_noise_level",
           "face_logit", "hysteresis", "noise_level", "occupancy_thresholds",
           "pass_subsamples", "predict_grid", "predict_occupancy"]


def _transform_cubes(cubes: np.ndarray, perm, signs, r: int) -> np.ndarray:
    """Cube indices under the signed axis permutation (perm, signs), as ``transform_grid``
    (nerve_cad.model.data) maps GT cubes: new axis b is old axis perm[b], mirrored where
    signs[b] < 0."""
    moved = cubes[:, list(perm)]
    return np.where(np.asarray(signs) < 0, r - 1 - moved, moved)


def _inverse(perm, signs):
    """The (perm, signs) that undoes (perm, signs)."""
    inv = [list(perm).index(a) for a in range(3)]
    return inv, [signs[b] for b in inv]


def _array(a, dtype) -> np.ndarray:
    """A numpy array of a numpy array or a (CPU or GPU) torch tensor."""
    if hasattr(a, "detach"):
        a = a.detach().cpu().numpy()
    return np.asarray(a, dtype)


_NOISE_SAMPLE = 4096
#: noise_level's unit: half a cube of this grid, whatever the model's resolution (the
#: clouds, and what makes a clean one read above 0, do not depend on the model)
_NOISE_GRID = 32
#: noise_level reads a point's nearest this many neighbours (itself included), whatever k
#: the model reads: ``NOISE_LEVELS`` were measured with them
NOISE_K = 8


def noise_level(offsets: np.ndarray, resolution: int = _NOISE_GRID) -> float:
    """How noisy a cloud is: the 25th percentile over points of the RMS distance of a
    point's ``NOISE_K`` nearest neighbours to their best-fitting plane, in half cubes of a
    32^3 grid.

    Args:
        offsets: (N, k, 3) neighbour offsets in half cubes of ``resolution`` (``knn_offsets``,
            nearest first, k >= 3; the first ``NOISE_K`` are read).

    A sampled surface reads 0 wherever a point's neighbours lie on one face (most points,
    even at 4096 points); Gaussian noise lifts every point's reading, scans' depth noise
    barely (``NOISE_LEVELS`` gives the measured ranges).
    """
    off = np.asarray(offsets)
    if off.ndim != 3 or off.shape[0] == 0 or off.shape[1] < 3:
        return 0.0
    # a percentile: an evenly strided sample of the points gives it (4x faster at 16384)
    off = off[:: max(1, off.shape[0] // _NOISE_SAMPLE), :NOISE_K].astype(np.float64)
    centred = off - off.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", centred, centred) / off.shape[1]
    smallest = np.linalg.eigvalsh(cov)[:, 0]
    spread = np.percentile(np.sqrt(np.maximum(smallest, 0.0)), 25)
    return float(spread) * _NOISE_GRID / int(resolution)


def cloud_noise_level(points, resolution: int = _NOISE_GRID) -> float:
    """:func:`noise_level` of a cloud, its ``NOISE_K`` neighbours searched for the strided
    sample of points that it reads only (a quarter of a 16384-point cloud's search)."""
    n = np.asarray(points).shape[0]
    if n == 0:
        return 0.0
    return noise_level(knn_offsets(points, NOISE_K, resolution,
                                   every=max(1, n // _NOISE_SAMPLE)),
                       resolution)


def face_logit(noise: float) -> float:
    """The orientation logit above which a face flag is set, for a cloud of this
    :func:`noise_level`: 0 when clean, ``NOISY_FACE_LOGIT`` when noisy, linear between."""
    lo, hi = NOISE_LEVELS
    share = min(max((float(noise) - lo) / (hi - lo), 0.0), 1.0)
    return share * NOISY_FACE_LOGIT if share > 0 else 0.0


def _positions_back(position: np.ndarray, perm, signs) -> np.ndarray:
    """Cube-local positions of a pass under (perm, signs) in the identity's axes."""
    back = np.empty_like(position)
    for b in range(3):
        back[:, perm[b]] = signs[b] * position[:, b]
    return back


def _add_rows(lin_s: np.ndarray, order: np.ndarray, query: np.ndarray):
    """(rows, hit): ``order[i]`` where ``lin_s[i]`` (sorted, not empty) equals each
    ``query`` linear index, and whether it does."""
    pos = np.minimum(np.searchsorted(lin_s, query), lin_s.size - 1)
    return order[pos], lin_s[pos] == query


def averaged_occupancy(model, points, offsets, passes: int = 1,
                       candidates=None) -> tuple[Decoded, np.ndarray]:
    """The network's output averaged over ``passes`` exact grid symmetries.

    ``model`` is a ``network.NerveNet`` or an ``infer.InferenceNet`` (their ``decode``);
    points (N, 3) and offsets (N, k, 3) are numpy arrays or tensors, or two lists of them
    (subsamples of one cloud in one frame, and their offsets): pass i then reads subsample
    i mod their number (the first pass, whose cubes the others map onto, the first).
    Pass i > 1 runs the network on the cloud under ``TTA_TRANSFORMS[i - 1]`` (an exact
    grid symmetry: the neighbour offsets are transformed, not searched again) and maps its
    output back onto the identity's cubes: the occupancy probability of every cube, and the
    cube-local positions and face logits of the cubes whose identity probability is at least
    ``DETAIL_PROBABILITY`` (the others keep the identity's; a face flag of a mirrored axis
    lands on the neighbour cube it points from). Each value is the mean over the passes
    that decode it. A cube whose identity probability is below ``PASS_PROBABILITY`` has
    position 0 (its centre) and face logits 0 (a grid thresholded below that probability
    keeps it without faces).

    Returns:
        (Decoded, prob): the identity's cubes with the averaged positions and face logits
        (its occupancy logits are the identity pass's), and the averaged probability.
    """
    if not 1 <= int(passes) <= len(TTA_TRANSFORMS):
        raise ValueError(f"passes must be in 1..{len(TTA_TRANSFORMS)}, got {passes}")
    r = model.config.resolution
    if not isinstance(points, (list, tuple)):
        points, offsets = [points], [offsets]
    banks = [(_array(p, np.float32), _array(o, np.float32))
             for p, o in zip(points, offsets, strict=True)]
    points, offsets = banks[0]
    # position and face logits where a threshold may keep the cube only (0 elsewhere: a
    # cube below PASS_PROBABILITY keeps the identity's probability, below any threshold)
    base = model.decode(points, candidates, offsets=offsets, likely=PASS_PROBABILITY)
    lin0 = cube_index(base.cubes, r)
    total = probability(base.occupancy_logits)
    count = np.ones_like(total)
    position = base.position.astype(np.float64)
    orientation = base.orientation_logits.astype(np.float64)
    detail0 = total >= DETAIL_PROBABILITY
    p_count = np.ones(lin0.size)
    o_count = np.ones((lin0.size, 3))
    # a face of a mirrored axis a is read at the cube it points from: decode the -e_a
    # neighbours of the detail cubes as well
    wanted = base.cubes[detail0][:, None, :] - np.eye(3, dtype=np.int64)[None]
    wanted = np.concatenate([base.cubes[detail0], wanted.reshape(-1, 3)])
    wanted = wanted[(wanted >= 0).all(axis=1)]
    wanted = wanted[np.isin(cube_index(wanted, r), lin0)]  # a cube never decoded is empty
    wanted_lin = cube_index(wanted, r)
    # the other passes decode the cubes that may be kept only (a cube far below the
    # threshold on the identity is not lifted to it by the average)
    likely = np.concatenate([base.cubes[total >= PASS_PROBABILITY], wanted])
    for i, (perm, signs) in enumerate(TTA_TRANSFORMS[1 : int(passes)], start=1):
        points, offsets = banks[i % len(banks)]
        sign = np.asarray(signs, np.float32)
        cand = _transform_cubes(likely, perm, signs, r)
        detail = cube_index(_transform_cubes(wanted, perm, signs, r), r)
        out = model.decode(points[:, list(perm)] * sign, cand,
                           offsets=offsets[..., list(perm)] * sign, detail=detail)
        back = _transform_cubes(out.cubes, *_inverse(perm, signs), r)
        lin = cube_index(back, r)
        if lin.size == 0:
            continue
        order = np.argsort(lin)
        rows, hit = _add_rows(lin[order], order, lin0)
        total = total + np.where(hit, probability(out.occupancy_logits)[rows], 0.0)
        count = count + hit
        decoded = np.isin(lin, wanted_lin)  # the rows given detail
        at = hit & detail0
        position[at] += _positions_back(out.position[rows[at]], perm, signs)
        p_count += at
        for b in range(3):
            a = perm[b]
            # the pass's flag (c', b) joins c' and c' - e_b: back in the identity, q and
            # q - e_a, or q and q + e_a where axis a is mirrored (the flag of q + e_a)
            target = back.copy()
            if signs[b] < 0:
                target[:, a] += 1
            src = np.flatnonzero(decoded & (target[:, a] < r))
            at_rows, found = _add_rows(lin0, np.arange(lin0.size), cube_index(target[src], r))
            take = found & detail0[at_rows]
            np.add.at(orientation[:, a], at_rows[take], out.orientation_logits[src[take], b])
            np.add.at(o_count[:, a], at_rows[take], 1.0)
    averaged = Decoded(base.cubes, base.occupancy_logits,
                       (position / p_count[:, None]).astype(np.float32),
                       (orientation / o_count).astype(np.float32))
    return averaged, total / count


def hysteresis(cubes, prob, threshold: float, low_threshold: float, resolution: int) -> np.ndarray:
    """Which cubes are occupied under hysteresis thresholding.

    Args:
        cubes: (M, 3) int cube indices in [0, resolution).
        prob: (M,) occupancy probabilities.
        threshold: a cube above it is occupied.
        low_threshold: a cube above it is occupied when a chain of cubes above it, each a
            26-neighbour of the next, reaches a cube above ``threshold``
            (``low_threshold >= threshold``: plain thresholding).
        resolution: r.

    Returns:
        (M,) bool.
    """
    from scipy.ndimage import label

    cubes = np.asarray(cubes, np.int64).reshape(-1, 3)
    prob = np.asarray(prob, np.float64).reshape(-1)
    strong = prob > threshold
    if low_threshold >= threshold:
        return strong
    weak = prob > low_threshold
    r = int(resolution)
    volume = np.zeros((r, r, r), np.int32)
    volume[tuple(cubes[weak].T)] = 1
    labels, _ = label(volume, structure=np.ones((3, 3, 3), bool))
    of_cube = labels[tuple(cubes.T)]
    return weak & np.isin(of_cube, of_cube[strong])


def occupancy_thresholds(model, threshold: float | None = None,
                         low_threshold: float | None = None) -> tuple[float, float]:
    """The (threshold, low_threshold) that :func:`predict_grid` applies: the given ones, or
    the model's (its low threshold capped at the threshold).

    Raises:
        ValueError: a threshold outside [0, 1], or the low one above the other.
    """
    threshold = float(model.threshold if threshold is None else threshold)
    if low_threshold is None:
        low_threshold = min(model.low_threshold, threshold)
    low_threshold = float(low_threshold)
    for name, t in (("threshold", threshold), ("low threshold", low_threshold)):
        if not 0.0 <= t <= 1.0:
            raise ValueError(f"the {name} {t} is not in [0, 1]")
    if low_threshold > threshold:
        raise ValueError(f"the low threshold {low_threshold} is above the threshold {threshold}")
    return threshold, low_threshold


class Occupancy(NamedTuple):
    """A cloud's network output (the identity pass's cubes, positions and face logits
    averaged over the test-time passes), its occupancy probability averaged likewise,
    before any threshold, and its :func:`noise_level`."""

    output: Decoded
    prob: np.ndarray
    resolution: int
    noise: float = 0.0

    def grid(self, threshold: float, low_threshold: float) -> NerveGrid:
        """The NerveGrid of the cubes that :func:`hysteresis` keeps (``low_threshold =
        threshold``: the cubes above the threshold), face flags by :func:`face_logit`."""
        keep = hysteresis(self.output.cubes, self.prob, threshold, low_threshold,
                          self.resolution)
        return self.output.grid(keep, self.resolution, face_logit(self.noise))


def pass_subsamples(points, pass_points: int | None) -> list:
    """A cloud as the test-time passes read it: ``[points]``, or, where it holds at least
    twice ``pass_points`` points, its consecutive blocks of ``pass_points`` (the rest
    dropped), one per pass in turn. The caller's order must make each block a uniform
    subsample (``pipeline.scan.frame_scan`` keeps a cloud so)."""
    m = int(pass_points or 0)
    n = len(points)
    if m <= 0 or n < 2 * m:
        return [points]
    return [points[j * m : (j + 1) * m] for j in range(n // m)]


def predict_occupancy(model, points, *, candidates=None, seconds: dict | None = None,
                      passes: int | None = None, pass_points: int | None = None) -> Occupancy:
    """The network on one cloud: output and averaged occupancy (see :func:`predict_grid`
    for the arguments; ``pass_points``: :func:`pass_subsamples`, each with its own
    neighbour search)."""
    pts = _array(points, np.float32)
    r = int(model.config.resolution)
    t0 = time.perf_counter()
    banks = pass_subsamples(pts, pass_points)
    offsets = [knn_offsets(b, model.config.k, r) for b in banks]
    t1 = time.perf_counter()
    out, prob = averaged_occupancy(model, banks, offsets,
                                   model.passes if passes is None else passes, candidates)
    if seconds is not None:
        seconds["knn"] = t1 - t0
        seconds["network"] = time.perf_counter() - t1
    return Occupancy(out, prob, r, noise_level(offsets[0], r))


def predict_grid(
    model,
    points,
    *,
    threshold: float | None = None,
    candidates=None,
    seconds: dict | None = None,
    passes: int | None = None,
    low_threshold: float | None = None,
) -> NerveGrid:
    """Predicted NerveGrid of one cloud.

    Args:
        model: a ``network.NerveNet`` (run without gradients) or an
            ``infer.InferenceNet`` (numpy).
        points: (N, 3) frame coordinates (numpy array or tensor).
        threshold: a cube is occupied when ``sigmoid(occupancy) > threshold``; default
            the model's own (``model.threshold``).
        low_threshold: and when it is above this one and joined to such a cube
            (:func:`hysteresis`); default ``model.low_threshold``, at most ``threshold``;
            ``low_threshold = threshold`` thresholds plainly.
        candidates: optional cubes to decode (see ``NerveNet.forward``).
        seconds: if given, ``"knn"`` (the neighbour search) and ``"network"`` (the rest)
            wall times are stored in it.
        passes: test-time augmentation, the occupancy averaged over this many exact grid
            symmetries (1-4, :func:`averaged_occupancy`); default the model's own
            (``model.passes``).

    Returns:
        NerveGrid at ``model.config.resolution``: occupied cubes, faces where the
        orientation logit is above :func:`face_logit` of the cloud's :func:`noise_level`
        (0, probability 0.5, on a clean cloud), points = predicted cube-local positions.

    Raises:
        ValueError: see :func:`occupancy_thresholds`.
    """
    thresholds = occupancy_thresholds(model, threshold, low_threshold)
    occ = predict_occupancy(model, points, candidates=candidates, seconds=seconds,
                            passes=passes)
    return occ.grid(*thresholds)

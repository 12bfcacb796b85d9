"""The trained network's forward pass in numpy: inference without torch.

``InferenceNet`` computes what ``network.NerveNet`` computes in sparse mode (same cubes, same
outputs to float32 rounding; tests/test_infer.py holds them side by side on real parts) from
the same model file, read by ``torch_file``: importing torch (about 1.3-1.9 s here) took
longer than the network's whole run in ``extract``. Training, gradients and the GPU stay
with NerveNet; ``evaluate`` and the benchmarks use either (``predict`` takes both).

The stages, as in network.py: k-neighbour offsets and the shared point MLP, max over the
neighbours, mean into the cubes that hold points; the convolutions on shrinking cube sets
around the decoded cubes (an im2col gather and one matrix product per block of rows); the
occupancy, position and orientation decoders.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

from ..errors import NerveInputError
from ..values.grid import NerveGrid, cube_index
from .config import DEFAULT_LOW_THRESHOLD, DEFAULT_THRESHOLD, NerveConfig
from .files import check_finite, check_model_file, existing_model, shipped_weights

__all__ = ["Decoded", "InferenceNet", "knn_offsets", "load_inference_model", "point_cubes"]


class Decoded(NamedTuple):
    """Per-cube outputs of one network run, as numpy arrays (``network.NerveOutput``'s
    fields): cubes (M, 3) int64 sorted by linear index, occupancy_logits (M,), position
    (M, 3) cube-local, orientation_logits (M, 3)."""

    cubes: np.ndarray
    occupancy_logits: np.ndarray
    position: np.ndarray
    orientation_logits: np.ndarray

    def grid(self, keep, resolution: int, face_logit: float = 0.0) -> NerveGrid:
        """The NerveGrid of the cubes where ``keep`` ((M,) bool) holds: faces where the
        orientation logit is above ``face_logit`` (0: probability 0.5)."""
        keep = np.asarray(keep, bool)
        faces = self.orientation_logits[keep] > np.float32(face_logit)
        return NerveGrid(int(resolution), self.cubes[keep], faces, self.position[keep])


def probability(logits) -> np.ndarray:
    """Occupancy probabilities (float64) of logits."""
    return 1.0 / (1.0 + np.exp(-np.asarray(logits).astype(np.float64)))


def point_cubes(points: np.ndarray, resolution: int) -> np.ndarray:
    """(N, 3) float32 frame points -> (N, 3) int64 cube indices, clipped to the grid."""
    l = np.float32(2.0 / resolution)
    cubes = np.floor((points + np.float32(1.0)) / l).astype(np.int64)
    return np.clip(cubes, 0, resolution - 1)


def cube_local(points: np.ndarray, cubes: np.ndarray, resolution: int) -> np.ndarray:
    """(N, 3) float32 place of each point in its cube, -1 to 1 (``network.cube_local``)."""
    l = np.float32(2.0 / resolution)
    local = ((points + np.float32(1.0)) / l - cubes.astype(np.float32) - np.float32(0.5))
    return np.clip(local * np.float32(2.0), -1.0, 1.0).astype(np.float32)


def knn_offsets(points: np.ndarray, k: int, resolution: int, every: int = 1) -> np.ndarray:
    """(N, k, 3) offsets ``(neighbour - point) * r`` to each point's k nearest points (the
    point itself first; with fewer than k points, the nearest N), in float64 for float64
    points, else float32; with ``every`` > 1, of ``points[::every]`` only (their neighbours
    among all points)."""
    from scipy.spatial import cKDTree

    pts = np.asarray(points)
    pts = pts if pts.dtype == np.float64 else pts.astype(np.float32)
    n = pts.shape[0]
    kk = max(1, min(int(k), n))
    wide, step = pts.astype(np.float64), max(1, int(every))
    query = pts[::step]
    _, idx = cKDTree(wide).query(wide[::step], k=kk)
    idx = np.asarray(idx, np.int64).reshape(query.shape[0], kk)
    return (pts[idx] - query[:, None, :]) * pts.dtype.type(resolution)


def _back_neighbours(cubes: np.ndarray, r: int) -> tuple[np.ndarray, np.ndarray]:
    """(K, 3) linear indices of each cube's -e_a neighbours (a clipped index where off the
    grid) and (K, 3) whether each is on the grid."""
    moved = cubes[:, None, :] - np.eye(3, dtype=np.int64)[None]
    return cube_index(np.maximum(moved, 0), r), (moved >= 0).all(axis=-1)


def _unravel(index: np.ndarray, r: int) -> np.ndarray:
    return np.stack((index // (r * r), (index // r) % r, index % r), axis=1)


def _dilate(index: np.ndarray, r: int, steps: int) -> np.ndarray:
    """Sorted linear indices within Chebyshev distance ``steps`` of ``index``."""
    if steps <= 0:
        return np.unique(index)
    grid = np.zeros(r**3, bool)
    grid[index] = True
    grid = grid.reshape(r, r, r)
    for axis in range(3):  # a box is three 1-D dilations: shifted ORs, 5x scipy's filter
        out = grid.copy()
        for step in range(1, min(steps, r - 1) + 1):
            ahead, behind = [slice(None)] * 3, [slice(None)] * 3
            ahead[axis], behind[axis] = slice(step, None), slice(None, -step)
            out[tuple(ahead)] |= grid[tuple(behind)]
            out[tuple(behind)] |= grid[tuple(ahead)]
        grid = out
    return np.flatnonzero(grid)


#: (27, 3) conv taps in Conv3d's flattened (kd, kh, kw) order (as ``sparse.OFFSETS``).
_TAPS = np.stack(np.meshgrid(*(np.arange(-1, 2),) * 3, indexing="ij"), axis=-1).reshape(27, 3)


def _table(out_index: np.ndarray, in_index: np.ndarray, r: int, taps=_TAPS) -> np.ndarray:
    """(M, T) rows of ``in_index`` (sorted) at each output cube's taps: K off the grid (the
    zero row), K + 1 in the grid but not an input (the background row)."""
    k, size = in_index.size, r + 2
    lut = np.full((size, size, size), k, np.int64)
    lut[1:-1, 1:-1, 1:-1] = k + 1
    lut = lut.reshape(-1)
    lut[cube_index(_unravel(in_index, r) + 1, size)] = np.arange(k)
    shift = cube_index(taps, size)
    return lut[cube_index(_unravel(out_index, r) + 1, size)[:, None] + shift[None, :]]


#: A conv with fewer input rows than this share of its output rows runs from the input
#: side (``_conv_scatter``: K x 27 W products instead of M x 27 W).
_SCATTER_SHARE = 0.8
#: Points per block of the encoder MLP (their (k - 1) neighbour rows pass it together).
_ENCODER_POINTS = 2048
#: Rows of one im2col block: a (B, 27 W) gather and one product (fewer, larger blocks beat
#: cache-sized ones in numpy, whose per-call overhead is larger than torch's).
_BLOCK_ROWS = 2048


class _Linear(NamedTuple):
    weight_t: np.ndarray  # (in, out), contiguous
    bias: np.ndarray


def _linears(state: dict, prefix: str, layers: int) -> list[_Linear]:
    """The Linear layers of an ``nn.Sequential`` MLP (Linear at every even index)."""
    out = []
    for i in range(layers):
        w = np.asarray(state[f"{prefix}.{2 * i}.weight"], np.float32)
        b = np.asarray(state[f"{prefix}.{2 * i}.bias"], np.float32)
        out.append(_Linear(np.ascontiguousarray(w.T), b))
    return out


def _expected_shapes(c: NerveConfig) -> dict[str, tuple]:
    """The state-dict shapes of a NerveNet with config ``c``."""
    w = c.width
    mlps = {"encoder": [3] + [w] * c.encoder_layers,
            "occupancy": [w] * c.decoder_layers + [1],
            "position": [w] * c.decoder_layers + [3],
            "orientation": [2 * w + 3] + [w] * (c.decoder_layers - 1) + [1]}
    shapes = {}
    for name, dims in mlps.items():
        for i in range(len(dims) - 1):
            shapes[f"{name}.{2 * i}.weight"] = (dims[i + 1], dims[i])
            shapes[f"{name}.{2 * i}.bias"] = (dims[i + 1],)
    for i in range(c.conv_layers):
        shapes[f"convs.{i}.weight"], shapes[f"convs.{i}.bias"] = (w, w, 3, 3, 3), (w,)
    if c.position_input:
        shapes["encoder_position.weight"] = (w, 3)
    return shapes


def _check_shapes(config: NerveConfig, state: dict) -> None:
    """Refuse a state dict that is not a NerveNet's of ``config`` (as ``load_state_dict``)."""
    want = _expected_shapes(config)
    if set(state) != set(want):
        odd = sorted(set(state) ^ set(want))
        raise ValueError(f"{len(odd)} missing or unexpected tensors, e.g. {odd[0]}")
    for key, shape in want.items():
        if tuple(np.shape(state[key])) != shape:
            raise ValueError(f"{key} is {tuple(np.shape(state[key]))}, the config asks {shape}")


class InferenceNet:
    """NerVE inference in numpy, from a NerveNet state dict.

    Args:
        config: the model's NerveConfig.
        state: its state dict as numpy arrays (``torch_file.read_torch_file``).

    Attributes:
        threshold, low_threshold, passes: as ``NerveNet``'s (``predict_grid`` defaults).
    """

    def __init__(self, config: NerveConfig, state: dict):
        _check_shapes(config, state)
        self.config = config
        self.threshold = DEFAULT_THRESHOLD
        self.low_threshold = DEFAULT_LOW_THRESHOLD
        self.passes = 1
        c = config
        self.encoder = _linears(state, "encoder", c.encoder_layers)
        self.encoder_position = (
            np.ascontiguousarray(np.asarray(state["encoder_position.weight"], np.float32).T)
            if c.position_input else None)
        self.occupancy = _linears(state, "occupancy", c.decoder_layers)
        self.position = _linears(state, "position", c.decoder_layers)
        self.orientation = _linears(state, "orientation", c.decoder_layers)
        self.convs = []
        for i in range(c.conv_layers):
            w = np.asarray(state[f"convs.{i}.weight"], np.float32)  # (C', C, 3, 3, 3)
            c_out, c_in = w.shape[:2]
            flat = w.reshape(c_out, c_in, 27).transpose(2, 1, 0).reshape(27 * c_in, c_out)
            self.convs.append(_Linear(np.ascontiguousarray(flat),
                                      np.asarray(state[f"convs.{i}.bias"], np.float32)))

    def _act(self, x: np.ndarray) -> np.ndarray:
        return np.maximum(x, x * np.float32(self.config.negative_slope), out=x)

    def _mlp(self, layers: list[_Linear], x: np.ndarray, *, last_act: bool) -> np.ndarray:
        for i, lin in enumerate(layers):
            x = x @ lin.weight_t
            x += lin.bias
            if i < len(layers) - 1 or last_act:
                x = self._act(x)
        return x

    def _encode(self, points: np.ndarray, offsets: np.ndarray):
        """(sorted linear indices of the cubes holding points, their mean features)."""
        n, kk, _ = offsets.shape
        body, last = self.encoder[:-1], self.encoder[-1]
        # as in network.py: the offset-0 row once, the max before the last bias and act
        feats = self._mlp(body, np.zeros((1, 3), np.float32), last_act=True) @ last.weight_t
        feats = np.repeat(feats, n, axis=0)
        for s in range(0, n, _ENCODER_POINTS):  # row blocks: buffers stay small
            block = offsets[s : s + _ENCODER_POINTS, 1:].reshape(-1, 3)
            if block.size:
                rest = self._mlp(body, block, last_act=True) @ last.weight_t
                np.maximum(rest.reshape(-1, kk - 1, rest.shape[1]).max(axis=1),
                           feats[s : s + _ENCODER_POINTS], out=feats[s : s + _ENCODER_POINTS])
        r = self.config.resolution
        cubes = point_cubes(points, r)
        if self.encoder_position is not None:
            feats += cube_local(points, cubes, r) @ self.encoder_position
        feats = self._act(feats + last.bias)
        lin = cube_index(cubes, r)
        order = np.argsort(lin, kind="stable")
        index, starts, counts = np.unique(lin[order], return_index=True, return_counts=True)
        sums = np.add.reduceat(feats[order], starts, axis=0)
        return index, sums / counts[:, None].astype(np.float32)

    def _conv(self, feats, background, table, lin: _Linear) -> np.ndarray:
        width = feats.shape[1]
        padded = np.concatenate((feats, np.zeros((1, width), np.float32),
                                 background[None, :].astype(np.float32)))
        out = np.empty((table.shape[0], lin.weight_t.shape[1]), np.float32)
        for s in range(0, table.shape[0], _BLOCK_ROWS):
            # take on the flat rows: 1.5-2x the speed of indexing with the (B, 27) table
            rows = np.take(padded, table[s : s + _BLOCK_ROWS].reshape(-1), axis=0)
            rows = rows.reshape(-1, 27 * width)
            np.matmul(rows, lin.weight_t, out=out[s : s + _BLOCK_ROWS])
        out += lin.bias
        return self._act(out)

    def _conv_scatter(self, feats, background, out_index, in_index, lin: _Linear):
        """``_conv`` from the input side, for sparse inputs (fewer rows than the output):
        each input row's 27 tap products in one product, added to the output rows they
        reach; a background input adds its constant product per tap."""
        r, (k, width) = self.config.resolution, feats.shape
        c_out = lin.weight_t.shape[1]
        taps = lin.weight_t.reshape(27, width, c_out)
        per_input = np.ascontiguousarray(taps.transpose(1, 0, 2).reshape(width, 27 * c_out))
        m = out_index.size
        out = np.zeros((m + 2, c_out), np.float32)  # rows m, m + 1: nowhere (off the outputs)
        reach = _table(in_index, out_index, r, taps=-_TAPS)  # (K, 27) output rows
        for s in range(0, k, _BLOCK_ROWS):
            prod = (feats[s : s + _BLOCK_ROWS] @ per_input).reshape(-1, 27, c_out)
            for t in range(27):  # for one tap, distinct inputs reach distinct outputs
                out[reach[s : s + _BLOCK_ROWS, t]] += prod[:, t]
        out = out[:m]
        if background.any():
            seen = _table(out_index, in_index, r) == k + 1  # (M, 27): reads the background
            out += seen.astype(np.float32) @ (background @ taps)
        out += lin.bias
        return self._act(out)

    def _convs(self, p_index, p_feats, top):
        r, n = self.config.resolution, len(self.convs)
        if n == 0:
            table = _table(top, p_index, r, taps=np.zeros((1, 3), np.int64))
            padded = np.concatenate((p_feats, np.zeros((2, p_feats.shape[1]), np.float32)))
            return padded[table[:, 0]]
        sets = [top]
        for _ in range(n - 1):
            sets.insert(0, _dilate(sets[0], r, 1))
        if n >= 2:
            sets[0] = sets[0][np.isin(sets[0], _dilate(p_index, r, 1))]
        feats, index = p_feats, p_index
        background = np.zeros(p_feats.shape[1], np.float32)
        for layer, (lin, out_index) in enumerate(zip(self.convs, sets, strict=True)):
            if index.size < _SCATTER_SHARE * out_index.size:
                feats = self._conv_scatter(feats, background, out_index, index, lin)
            else:
                feats = self._conv(feats, background, _table(out_index, index, r), lin)
            index = out_index
            # the first conv's output off dilate(P, 1) is leaky_relu(bias) (network.py)
            background = (self._act(lin.bias.copy()) if layer == 0
                          else np.zeros(feats.shape[1], np.float32))
        return feats

    def decode(self, points, candidates=None, *, offsets=None, detail=None,
               likely: float | None = None) -> Decoded:
        """Decode one cloud, as ``NerveNet.decode`` (same arguments, numpy arrays).

        ``likely`` (a probability, in place of ``detail``): position and orientation only on
        the cubes whose occupancy probability is at least this, 0 elsewhere. The convs then
        run on the decoded cubes first and reach the few -e_a neighbours of those cubes
        that lie outside them afterwards (at 64^3, 8% of the decoded cubes pass 0.05: the
        convs' rows fall by a quarter, the decoders' by an order of magnitude); the values
        are those of ``detail`` = the same cubes."""
        pts = np.asarray(points, np.float32)
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 1:
            raise ValueError(f"points must be (N, 3) with N >= 1, got {pts.shape}")
        if likely is not None and detail is not None:
            raise ValueError("give detail or likely, not both")
        r = self.config.resolution
        if offsets is None:
            offsets = knn_offsets(pts, self.config.k, r)
        offsets = np.asarray(offsets, np.float32)
        if candidates is None:
            p_index, p_feats = self._encode(pts, offsets)
            dec = _dilate(p_index, r, self.config.candidate_dilation)
        else:
            cand = np.asarray(candidates, np.int64).reshape(-1, 3)
            if cand.size and (cand.min() < 0 or cand.max() >= r):
                raise ValueError(f"candidate cubes outside [0, {r})")
            dec = np.unique(cube_index(cand, r))
            # a decoded cube sees the points within one cube per conv layer (and the -e_a
            # neighbours, for its faces, one more): encode those points only
            seen = np.isin(cube_index(point_cubes(pts, r), r),
                           _dilate(dec, r, len(self.convs) + 1))
            seen |= not seen.any()  # no point in reach: any subset is as good as all
            p_index, p_feats = self._encode(pts[seen], offsets[seen])
        cubes = _unravel(dec, r)
        m = dec.size
        # position and orientation on these rows of dec; orientation also reads each one's
        # -e_a neighbours, which the convs must then reach (as network.py)
        if likely is None:
            keep = (np.arange(m) if detail is None
                    else np.flatnonzero(np.isin(dec, np.asarray(detail, np.int64).reshape(-1))))
            nb, inside = _back_neighbours(cubes[keep], r)
            top = np.unique(np.concatenate((dec, nb[inside])))
        else:
            top = dec
        top_feats = self._convs(p_index, p_feats, top)
        f = top_feats if top is dec else top_feats[np.searchsorted(top, dec)]
        occupancy = self._mlp(self.occupancy, f, last_act=False)[:, 0]
        if likely is not None:  # the cubes a threshold may keep, and their neighbours' rows
            keep = np.flatnonzero(probability(occupancy) >= float(likely))
            nb, inside = _back_neighbours(cubes[keep], r)
            extra = np.setdiff1d(nb[inside], top)
            if extra.size:
                top = np.concatenate((top, extra))
                top_feats = np.concatenate((top_feats, self._convs(p_index, p_feats, extra)))
                order = np.argsort(top, kind="stable")
                top, top_feats = top[order], top_feats[order]
        position = np.zeros((m, 3), np.float32)
        orientation = np.zeros((m, 3), np.float32)
        if keep.size:
            fk = f[keep]
            nb_rows = np.minimum(np.searchsorted(top, nb), top.size - 1)
            position[keep] = np.tanh(self._mlp(self.position, fk, last_act=False))
            orientation[keep] = self._orientation(fk, top_feats, nb_rows, inside)
        return Decoded(cubes, occupancy, position, orientation)

    def _orientation(self, f, top_feats, nb_rows, inside):
        """(M, 3) logits of the orientation MLP on [f, feature at -e_a, onehot(a)]."""
        w = f.shape[1]
        first = self.orientation[0]
        w_self, w_nb, w_axis = (first.weight_t[:w], first.weight_t[w : 2 * w],
                                first.weight_t[2 * w :])
        h_self = f @ w_self + first.bias
        h_nb = (top_feats[nb_rows.reshape(-1)] @ w_nb).reshape(*nb_rows.shape, -1)
        h = h_self[:, None, :] + h_nb * inside[..., None] + w_axis[None]
        h = self._act(h.reshape(-1, h.shape[-1]))
        return self._mlp(self.orientation[1:], h, last_act=False).reshape(-1, 3)


def load_inference_model(path: str | os.PathLike | None = None, *,
                         resolution: int | None = None) -> InferenceNet:
    """A model file as an InferenceNet with its threshold and passes (``checkpoint.load_model``
    without torch; the same checks, the same errors).

    Raises:
        NerveInputError: no shipped model at that resolution, a bad file, or a file at
            another resolution than asked.
    """
    from .torch_file import TorchFileError, read_torch_file

    path = existing_model(shipped_weights(resolution) if path is None else path)
    try:
        data = read_torch_file(path)
    except TorchFileError as err:
        raise NerveInputError(path, f"not a readable torch checkpoint ({err})") from err
    config, threshold, passes = check_model_file(data, path, resolution)
    state = data["state_dict"]
    try:
        model = InferenceNet(config, state)
    except (KeyError, ValueError) as err:
        raise NerveInputError(path, f"checkpoint does not fit the network ({err})") from err
    check_finite([k for k, v in state.items()
                  if np.issubdtype(np.asarray(v).dtype, np.floating) and not np.isfinite(v).all()],
                 path)
    model.threshold, model.passes = threshold, passes
    return model

"""PCD (Point Cloud Library) point files: :func:`read_pcd` returns their x y z.

Reads PCD v0.7 files with ``DATA ascii``, ``DATA binary`` (an array of little-endian
structs, one per point) or ``DATA binary_compressed`` (LZF, decoded here in pure Python;
the data is then a struct of arrays). Fields ``x y z`` are required and may sit anywhere
among the others, which are skipped; a field with ``COUNT`` > 1 spans that many columns.
``SIZE``, ``TYPE`` and ``COUNT`` default to 4, ``F`` and 1 when absent; the point count is
``POINTS``, else ``WIDTH`` x ``HEIGHT``.

Not read: the ``VERSION`` line (not checked), ``VIEWPOINT`` (ignored: points stay in the
file's frame), colour and other fields (``rgb`` packed floats, normals, intensity), big-endian
data, and any ``DATA`` mode other than the three above. Nothing is written. The points are
returned as stored: NaN/inf and empty-cloud checks are the caller's
(``converters.points.read_file``).

Every problem with the file raises :class:`nerve_cad.errors.NerveInputError` naming it.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np

from nerve_cad.errors import NerveInputError

__all__ = ["read_pcd"]


_PCD_TYPES = {
    ("F", 4): "f4",
    ("F", 8): "f8",
    ("I", 1): "i1",
    ("I", 2): "i2",
    ("I", 4): "i4",
    ("I", 8): "i8",
    ("U", 1): "u1",
    ("U", 2): "u2",
    ("U", 4): "u4",
    ("U", 8): "u8",
}


class _PcdLayout(NamedTuple):
    """What a PCD header says of the data that follows it."""

    fields: list[str]  # lower case
    sizes: list[int]
    kinds: list[str]  # numpy dtype strings (binary modes; empty for ascii)
    counts: list[int]
    n_points: int
    mode: str


def read_pcd(path: str | os.PathLike) -> np.ndarray:
    """Read a PCD file's x y z as an (N, 3) float64 array (N as the header declares).

    Raises:
        NerveInputError: not a PCD file, a malformed header, an unsupported DATA mode or
            field type, or data that is truncated, corrupt or disagrees with the header.
    """
    path = Path(path)
    raw = path.read_bytes()
    layout, pos = _pcd_header(raw, path)
    if layout.mode == "ascii":
        return _pcd_ascii(raw[pos:], layout, path)
    if layout.mode == "binary":
        return _pcd_binary(raw, pos, layout, path)
    return _pcd_compressed(raw, pos, layout, path)


def _pcd_header(raw: bytes, path: Path) -> tuple[_PcdLayout, int]:
    """The header's layout and the offset of the data."""
    header: dict[str, list[str]] = {}
    pos = 0
    while True:
        end = raw.find(b"\n", pos)
        if end < 0 or pos > 65536:
            raise NerveInputError(
                path, "no 'DATA' line in the PCD header; the file is not a PCD point cloud"
            )
        try:
            line = raw[pos:end].decode("ascii").strip()
        except UnicodeDecodeError as err:
            raise NerveInputError(
                path, "the PCD header holds non-text bytes; the file is not a PCD point cloud"
            ) from err
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        header[key.upper()] = vals
        if key.upper() == "DATA":
            break
    try:
        fields = header["FIELDS"]
        n_fields = len(fields)
        sizes = [int(s) for s in header.get("SIZE", ["4"] * n_fields)]
        types = [t.upper() for t in header.get("TYPE", ["F"] * n_fields)]
        counts = [int(c) for c in header.get("COUNT", ["1"] * n_fields)]
        n_points = (
            int(header["POINTS"][0])
            if "POINTS" in header
            else (int(header["WIDTH"][0]) * int(header.get("HEIGHT", ["1"])[0]))
        )
        mode = header["DATA"][0].lower()
    except (KeyError, IndexError, ValueError) as err:
        raise NerveInputError(
            path, f"PCD header is incomplete or malformed ({err!s}); re-export the file"
        ) from err
    if n_points < 0 or min(counts, default=1) < 1 or min(sizes, default=1) < 1:
        raise NerveInputError(path, f"PCD header declares {n_points} points, COUNT {counts}, "
                              f"SIZE {sizes}: negative or zero; the header is wrong")
    if not (len(sizes) == len(types) == len(counts) == n_fields):
        raise NerveInputError(path, "PCD header's FIELDS, SIZE, TYPE and COUNT differ in length")
    lower = [f.lower() for f in fields]
    missing = [a for a in "xyz" if a not in lower]
    if missing:
        raise NerveInputError(
            path, f"PCD fields are {fields}, no {' '.join(missing)}; need fields x y z"
        )
    kinds: list[str] = []
    if mode != "ascii":
        if mode not in ("binary", "binary_compressed"):
            raise NerveInputError(
                path,
                f"PCD 'DATA {mode}' is not supported; save it as 'ascii', 'binary' or "
                "'binary_compressed'",
            )
        try:
            kinds = ["<" + _PCD_TYPES[(t, s)] for t, s in zip(types, sizes, strict=True)]
        except KeyError as err:
            raise NerveInputError(path, f"PCD field type/size {err.args[0]} is not valid") from err
    return _PcdLayout(lower, sizes, kinds, counts, n_points, mode), pos


def _pcd_ascii(data: bytes, layout: _PcdLayout, path: Path) -> np.ndarray:
    text = data.decode("ascii", errors="replace")
    # column offset of each field (a field with COUNT c spans c columns)
    offsets = np.cumsum([0] + layout.counts)
    cols = tuple(int(offsets[layout.fields.index(a)]) for a in "xyz")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data": checked below
            out = np.loadtxt(text.splitlines(), usecols=cols, ndmin=2, dtype=np.float64)
    except (ValueError, IndexError) as err:
        raise NerveInputError(
            path, f"cannot read the PCD ascii data ({str(err).splitlines()[0]})"
        ) from err
    if len(out) != layout.n_points:
        raise NerveInputError(
            path,
            f"PCD header says {layout.n_points} points, the data has {len(out)}; "
            "the file is truncated or its header is wrong",
        )
    return out


def _pcd_binary(raw: bytes, pos: int, layout: _PcdLayout, path: Path) -> np.ndarray:
    """An array of structs, one record per point."""
    n = layout.n_points
    dtype = np.dtype(
        [
            (f"f{i}", k, (c,) if c > 1 else ())
            for i, (k, c) in enumerate(zip(layout.kinds, layout.counts, strict=True))
        ]
    )
    need = n * dtype.itemsize
    if len(raw) - pos < need:
        raise NerveInputError(
            path,
            f"PCD binary data has {len(raw) - pos} bytes, {n} points need "
            f"{need}; the file is truncated",
        )
    rec = np.frombuffer(raw, dtype=dtype, count=n, offset=pos)
    return np.stack([rec[f"f{layout.fields.index(a)}"].astype(np.float64) for a in "xyz"],
                    axis=1)


def _pcd_compressed(raw: bytes, pos: int, layout: _PcdLayout, path: Path) -> np.ndarray:
    """uint32 compressed size, uint32 raw size, LZF data; the raw data is a struct of arrays
    (all points' first field, then the second field, ...)."""
    n, kinds, counts = layout.n_points, layout.kinds, layout.counts
    if len(raw) - pos < 8:
        raise NerveInputError(path, "PCD compressed data is missing; the file is truncated")
    packed, unpacked = np.frombuffer(raw, dtype="<u4", count=2, offset=pos)
    block = raw[pos + 8 : pos + 8 + int(packed)]
    if len(block) < packed:
        raise NerveInputError(
            path, f"PCD compressed data has {len(block)} of {int(packed)} bytes; truncated"
        )
    try:
        data = _lzf_decompress(block, int(unpacked))
    except ValueError as err:
        raise NerveInputError(path, f"PCD compressed data is corrupt ({err})") from err
    widths = [np.dtype(k).itemsize * c for k, c in zip(kinds, counts, strict=True)]
    if len(data) != n * sum(widths):
        raise NerveInputError(
            path,
            f"PCD compressed data holds {len(data)} bytes, {n} points of fields "
            f"{layout.fields} need {n * sum(widths)}; the header is wrong",
        )
    starts = np.cumsum([0] + [n * w for w in widths])
    cols = []
    for a in "xyz":
        i = layout.fields.index(a)
        col = np.frombuffer(data, dtype=kinds[i], count=n * counts[i], offset=starts[i])
        cols.append(col.reshape(n, counts[i])[:, 0].astype(np.float64))
    return np.stack(cols, axis=1)


def _lzf_decompress(src: bytes, size: int) -> bytes:
    """Decompress LZF (liblzf's format, used by PCD ``binary_compressed``) to ``size`` bytes.

    Raises:
        ValueError: the stream is corrupt or does not give ``size`` bytes.
    """
    out = bytearray()
    i, n = 0, len(src)
    while i < n:
        ctrl = src[i]
        i += 1
        if ctrl < 32:  # literal run of ctrl + 1 bytes
            run = ctrl + 1
            if i + run > n:
                raise ValueError("literal run past the end of the data")
            out += src[i : i + run]
            i += run
            continue
        length = ctrl >> 5
        if length == 7:
            if i >= n:
                raise ValueError("back reference past the end of the data")
            length += src[i]
            i += 1
        if i >= n:
            raise ValueError("back reference past the end of the data")
        offset = ((ctrl & 0x1F) << 8) + src[i] + 1
        i += 1
        length += 2
        start = len(out) - offset
        if start < 0:
            raise ValueError("back reference before the start of the data")
        if offset >= length:
            out += out[start : start + length]
        else:  # overlapping copy repeats the last `offset` bytes
            for k in range(length):
                out.append(out[start + k])
        if len(out) > size:
            break
    if len(out) != size:
        raise ValueError(f"decompressed to {len(out)} bytes, expected {size}")
    return bytes(out)

"""converters.points: every point format read back, meshes sampled, bad input named."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import abc_file

from converters.points import (
    PointCloud,
    load_mesh,
    load_points,
    read_file,
    save_points,
    supported_suffixes,
)
from nerve_cad.errors import NerveInputError


@pytest.fixture
def pts() -> np.ndarray:
    return np.random.default_rng(7).normal(size=(257, 3)) * [10.0, 2.0, 0.5] + [5, -3, 1]


@pytest.mark.parametrize("suffix", [".ply", ".xyz", ".npy"])
def test_save_then_load_round_trip(tmp_path, pts, suffix):
    path = save_points(pts, tmp_path / f"cloud{suffix}")
    pc = load_points(path)
    assert isinstance(pc, PointCloud)
    assert pc.source_kind == "points" and pc.n_raw == len(pts)
    assert pc.points.dtype == np.float64 and pc.points.shape == pts.shape
    tol = 1e-5 * np.abs(pts).max() if suffix == ".ply" else 1e-7  # PLY stores float32
    np.testing.assert_allclose(pc.points, pts, atol=tol)
    assert [p.name for p in tmp_path.iterdir()] == [f"cloud{suffix}"]  # no temp files left
    mask = os.umask(0)
    os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~mask  # not mkstemp's 0600


def test_ply_is_binary_and_small(tmp_path, pts):
    path = save_points(pts, tmp_path / "c.ply")
    head = path.read_bytes()[:200]
    assert b"binary_little_endian" in head
    header_len = path.read_bytes().index(b"end_header\n") + len(b"end_header\n")
    assert path.stat().st_size == header_len + 12 * len(pts)


def test_xyz_extra_columns_and_comments(tmp_path, pts):
    lines = ["# scanner export", "# x y z r g b"]
    lines += [f"{x:.17g}  {y:.17g}\t{z:.17g} 255 0 12" for x, y, z in pts]
    (tmp_path / "s.xyz").write_text("\n".join(lines) + "\n")
    np.testing.assert_allclose(load_points(tmp_path / "s.xyz").points, pts)


def _pcd_header(fields, sizes, types, counts, n, data):
    return (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
        f"FIELDS {' '.join(fields)}\nSIZE {' '.join(map(str, sizes))}\n"
        f"TYPE {' '.join(types)}\nCOUNT {' '.join(map(str, counts))}\n"
        f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n"
    ).encode("ascii")


def test_pcd_ascii(tmp_path, pts):
    body = "".join(f"{x:.17g} {y:.17g} {z:.17g} 4.5e-1\n" for x, y, z in pts)
    path = tmp_path / "a.pcd"
    head = _pcd_header(["x", "y", "z", "intensity"], [4] * 4, "FFFF", [1] * 4, len(pts), "ascii")
    path.write_bytes(head + body.encode())
    np.testing.assert_allclose(load_points(path).points, pts)


def test_pcd_binary_with_other_fields_first(tmp_path, pts):
    # A uint8 label and a 2-wide normal field before x y z, written by struct (not numpy).
    fields = ["label", "n", "x", "y", "z"]
    rec = b"".join(struct.pack("<B2dfff", 3, 0.1, 0.2, x, y, z) for x, y, z in pts)
    head = _pcd_header(fields, [1, 8, 4, 4, 4], "UFFFF", [1, 2, 1, 1, 1], len(pts), "binary")
    path = tmp_path / "b.pcd"
    path.write_bytes(head + rec)
    got = load_points(path).points
    np.testing.assert_allclose(got, pts.astype(np.float32).astype(np.float64))

    path.write_bytes(head + rec[: len(rec) // 2])
    with pytest.raises(NerveInputError, match="truncated"):
        load_points(path)


def _lzf_compress(data: bytes) -> bytes:
    """A small greedy LZF encoder (liblzf's format), independent of the package's decoder."""
    out, lit, i, last = bytearray(), bytearray(), 0, {}

    def flush():
        for k in range(0, len(lit), 32):
            chunk = lit[k : k + 32]
            out.append(len(chunk) - 1)
            out.extend(chunk)
        lit.clear()

    while i < len(data):
        key = data[i : i + 3]
        j = last.get(key)
        last[key] = i
        if len(key) == 3 and j is not None and i - j <= 8192:
            length = 3
            while i + length < len(data) and length < 264 and data[j + length] == data[i + length]:
                length += 1
            flush()
            off, n = i - j - 1, length - 2
            if n < 7:
                out.append((n << 5) | (off >> 8))
            else:
                out += bytes([(7 << 5) | (off >> 8), n - 7])
            out.append(off & 0xFF)
            i += length
        else:
            lit.append(data[i])
            i += 1
    flush()
    return bytes(out)


def test_pcd_binary_compressed(tmp_path, pts):
    # Struct of arrays: x column, then y, then z (constant: long overlapping back references),
    # then an rgb field; LZF compressed.
    pts = pts.astype(np.float32).astype(np.float64)
    pts[:, 2] = 1.5
    cols = [pts[:, 0].astype("<f4"), pts[:, 1].astype("<f4"), pts[:, 2].astype("<f4")]
    cols.append(np.full(len(pts), 0x00FF8800, dtype="<u4"))
    raw = b"".join(c.tobytes() for c in cols)
    packed = _lzf_compress(raw)
    assert len(packed) < 0.9 * len(raw)  # back references were used
    head = _pcd_header(
        ["x", "y", "z", "rgb"], [4] * 4, "FFFU", [1] * 4, len(pts), "binary_compressed"
    )
    path = tmp_path / "c.pcd"
    path.write_bytes(head + struct.pack("<II", len(packed), len(raw)) + packed)
    np.testing.assert_array_equal(load_points(path).points, pts)

    broken = bytearray(packed)
    broken[-2:] = b"\xff\xff"
    path.write_bytes(head + struct.pack("<II", len(packed), len(raw)) + bytes(broken))
    with pytest.raises(NerveInputError, match="corrupt"):
        load_points(path)


def test_pcd_unknown_data_mode(tmp_path):
    path = tmp_path / "u.pcd"
    path.write_bytes(_pcd_header("xyz", [4] * 3, "FFF", [1] * 3, 1, "packed") + b"\0" * 12)
    with pytest.raises(NerveInputError, match="ascii.*binary"):
        load_points(path)


def test_npy_wide_array_uses_first_three_columns(tmp_path, pts):
    np.save(tmp_path / "w.npy", np.hstack([pts, np.ones((len(pts), 3))]).astype(np.float32))
    got = load_points(tmp_path / "w.npy").points
    np.testing.assert_allclose(got, pts.astype(np.float32))


def test_abc_obj_sampled_area_uniform_inside_bbox():
    obj = abc_file("00000655", "trimesh")
    v_lines = sum(1 for line in obj.open() if line.startswith("v "))
    f_lines = sum(1 for line in obj.open() if line.startswith("f "))
    vertices, faces = load_mesh(obj)
    assert len(vertices) == v_lines and len(faces) == f_lines  # vertex order as in the file
    pc = load_points(obj, mesh_points=4000, seed=3)
    assert pc.source_kind == "mesh" and pc.n_raw == v_lines and pc.points.shape == (4000, 3)
    lo, hi = vertices.min(0), vertices.max(0)
    assert (pc.points >= lo - 1e-9).all() and (pc.points <= hi + 1e-9).all()
    np.testing.assert_array_equal(pc.points, load_points(obj, mesh_points=4000, seed=3).points)
    assert not np.array_equal(pc.points, load_points(obj, mesh_points=4000, seed=4).points)


def test_mesh_sampling_is_area_uniform(tmp_path):
    # Two triangles, areas 1 : 3 (unit right triangle and one 3x larger), apart in x.
    path = tmp_path / "two.off"
    path.write_text("OFF\n6 2 0\n0 0 0\n1 0 0\n0 2 0\n10 0 0\n13 0 0\n10 2 0\n3 0 1 2\n3 3 4 5\n")
    pc = load_points(path, mesh_points=20000, seed=0)
    share_big = float((pc.points[:, 0] >= 10).mean())
    assert abs(share_big - 0.75) < 0.02
    assert np.allclose(pc.points[:, 2], 0.0)


def test_stl_and_ply_mesh(tmp_path):
    import trimesh

    box = trimesh.creation.box(extents=(2.0, 4.0, 6.0))
    for suffix in (".stl", ".ply"):
        path = tmp_path / f"box{suffix}"
        box.export(path)
        pc = load_points(path, mesh_points=3000)
        assert pc.source_kind == "mesh" and pc.points.shape == (3000, 3)
        # every sample lies on the box surface: one coordinate at its extreme
        on_face = np.isclose(np.abs(pc.points), [1.0, 2.0, 3.0], atol=1e-5).any(axis=1)
        assert on_face.all()
        v, f = load_mesh(path)
        assert f.shape[1] == 3 and len(f) == 12


def test_load_mesh_rejects_point_cloud(tmp_path, pts):
    path = save_points(pts, tmp_path / "p.ply")
    with pytest.raises(NerveInputError, match="no faces"):
        load_mesh(path)
    assert isinstance(read_file(path), np.ndarray)


def test_unknown_suffix_lists_supported(tmp_path):
    (tmp_path / "x.las").write_bytes(b"LASF" + b"\0" * 100)
    with pytest.raises(NerveInputError) as err:
        load_points(tmp_path / "x.las")
    for suffix in supported_suffixes():
        assert suffix in str(err.value)
    assert str(tmp_path / "x.las") in str(err.value)


def _bad(tmp_path, name, content):
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(NerveInputError) as err:
        load_points(path)
    assert str(path) in str(err.value)
    assert "\n" not in str(err.value)
    return str(err.value)


def test_missing_dir_empty(tmp_path):
    assert "no such file" in _bad(tmp_path, "nope.ply", None)
    (tmp_path / "d.xyz").mkdir()
    assert "folder" in _bad(tmp_path, "d.xyz", None)
    assert "empty" in _bad(tmp_path, "e.xyz", b"")


@pytest.mark.parametrize("suffix", supported_suffixes())
def test_garbage_bytes_every_suffix(tmp_path, suffix):
    junk = np.random.default_rng(1).integers(0, 256, 2000, dtype=np.uint8).tobytes()
    msg = _bad(tmp_path, f"junk{suffix}", junk)
    assert "Traceback" not in msg


def test_zero_points_nan_wrong_shape(tmp_path):
    assert "zero points" in _bad(tmp_path, "c.xyz", b"# header only\n\n")
    msg = _bad(tmp_path, "n.xyz", b"1 2 3\nnan 1 2\n1 inf 3\n4 5 6\n")
    assert "2 of 4 points" in msg and "NaN" in msg
    np.save(tmp_path / "s.npy", np.zeros((5, 2)))
    assert "(5, 2)" in _bad(tmp_path, "s.npy", None)
    np.save(tmp_path / "t.npy", np.zeros((2, 3, 4)))
    assert "shape" in _bad(tmp_path, "t.npy", None)
    np.save(tmp_path / "z.npy", np.zeros((0, 3)))
    assert "zero points" in _bad(tmp_path, "z.npy", None)
    head = _pcd_header("xyz", [4] * 3, "FFF", [1] * 3, 0, "ascii")
    assert "zero points" in _bad(tmp_path, "z.pcd", head)


def test_truncated_obj_face_index(tmp_path):
    obj = abc_file("00000655", "trimesh")
    lines = obj.read_text().splitlines()
    kept = [ln for ln in lines if not ln.startswith("v ")][:50]
    kept = [ln for ln in lines if ln.startswith("v ")][:10] + kept
    (tmp_path / "t.obj").write_text("\n".join(kept) + "\n")
    with pytest.raises(NerveInputError):
        load_mesh(tmp_path / "t.obj")


def test_save_points_rejects(tmp_path, pts):
    with pytest.raises(NerveInputError, match=r"\.npy"):
        save_points(pts, tmp_path / "x.pcd")
    with pytest.raises(ValueError, match="not finite"):
        save_points(np.full((3, 3), np.nan), tmp_path / "x.npy")
    assert not os.listdir(tmp_path)


# ----------------------------------------------------------------------------- shipped example

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
EXAMPLE_NOISE_MM = 0.02  # sigma used by examples/make_example.py


def _part_mesh(step_path):
    from converters.step.mesh import mesh_shape
    from converters.step.read import read_step

    return mesh_shape(read_step(step_path), linear_deflection=0.02, angular_deflection=0.2)


def test_shipped_scan_lies_on_shipped_part():
    pc = load_points(EXAMPLES / "scan.ply")
    assert pc.source_kind == "points" and pc.points.shape == (16384, 3)
    mesh = _part_mesh(EXAMPLES / "part.step")
    lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
    margin = 6 * EXAMPLE_NOISE_MM
    assert (pc.points >= lo - margin).all() and (pc.points <= hi + margin).all()
    # The scan covers the whole part, in the part's own mm coordinates (no frame applied).
    np.testing.assert_allclose(pc.points.min(0), lo, atol=0.5)
    np.testing.assert_allclose(pc.points.max(0), hi, atol=0.5)
    # Every point is near the surface: nearest of a dense sample of the part's surface.
    from scipy.spatial import cKDTree

    from nerve_cad.data.sampling import sample_surface

    dense = sample_surface(mesh.vertices, mesh.faces, 400_000, seed=1)
    d, _ = cKDTree(dense).query(pc.points)
    assert np.quantile(d, 0.99) < 0.35 and d.max() < 0.6  # sample spacing ~0.1 mm
    assert (EXAMPLES / "scan.ply").stat().st_size < 250_000


@pytest.mark.slow
def test_make_example_rebuilds_the_shipped_files(tmp_path):
    res = subprocess.run(
        [sys.executable, str(EXAMPLES / "make_example.py"), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["part.step", "scan.ply"]
    from converters.step.read import summarize_step

    assert summarize_step(tmp_path / "part.step") == summarize_step(EXAMPLES / "part.step")
    new, old = load_points(tmp_path / "scan.ply").points, load_points(EXAMPLES / "scan.ply").points
    assert new.shape == old.shape
    np.testing.assert_allclose(new.min(0), old.min(0), atol=0.2)
    np.testing.assert_allclose(new.max(0), old.max(0), atol=0.2)

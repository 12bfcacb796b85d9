"""``nerve-cad inspect`` on every kind of file, checked against counts made independently from
the file's text (STEP entities, OBJ lines) or from the points the test wrote; and bad input as
one line on stderr with exit code 2.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from conftest import abc_file

from converters.points import save_points
from nerve_cad import cli
from nerve_cad.commands.inspect import sibling_obj

REPO = Path(cli.__file__).resolve().parents[1]

# STEP curve entities as the ABC type names.
STEP_TYPES = {
    "LINE": "Line",
    "CIRCLE": "Circle",
    "ELLIPSE": "Ellipse",
    "B_SPLINE_CURVE_WITH_KNOTS": "BSpline",
    "BOUNDED_CURVE": "BSpline",  # complex (rational) B-spline entities start with this
}


def nerve(*args):
    return subprocess.run(
        [sys.executable, "-m", "nerve_cad", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=180,
        cwd=REPO,
    )


def inspect_json(path, capfd) -> dict:
    """In-process ``inspect PATH --json``; stdout (fd level, OCC chatter included) is one object."""
    assert cli.main(["inspect", str(path), "--json"]) == 0
    out, err = capfd.readouterr()
    assert out.count("\n") == 1, out
    return json.loads(out)


def step_text_counts(path: Path) -> tuple[int, Counter]:
    """(EDGE_CURVE count, Counter of their curve entities as ABC names) from the STEP text."""
    text = re.sub(r"\s+", "", path.read_text(errors="replace"))
    entities = {
        k: (name, args) for k, name, args in re.findall(r"#(\d+)=\(?([A-Z_0-9]+)\(([^;]*);", text)
    }

    def kind(ref: str) -> str:
        name, args = entities.get(ref, ("", ""))
        if name in ("SURFACE_CURVE", "SEAM_CURVE"):  # (name, #3d-curve, (pcurves), ...)
            return kind(re.search(r"#(\d+)", args).group(1))
        return STEP_TYPES.get(name, "Other")

    edge_geom = re.findall(r"=EDGE_CURVE\('[^']*',#\d+,#\d+,#(\d+),", text)
    kinds = Counter(kind(g) for g in edge_geom)
    return len(edge_geom), kinds


# ----------------------------------------------------------------------------- STEP


@pytest.mark.parametrize("model", ["00000050", "00009999", "00256166", "00775127"])
def test_step_json(model, capfd):
    path = abc_file(model, "step")
    got = inspect_json(path, capfd)
    assert set(got) == {"kind", "edges", "sharp"} and got["kind"] == "step"
    n_edge_curve, text_kinds = step_text_counts(path)
    assert set(got["edges"]) == set(text_kinds)  # same curve types as the file's entities
    assert all(isinstance(n, int) and n > 0 for n in got["edges"].values())
    for kind, n in got["sharp"].items():
        assert 0 <= n <= got["edges"][kind]
    assert sum(got["sharp"].values()) >= 1
    # Seams and degenerate edges are left out, circles OCC's reader split count once: one
    # edge per EDGE_CURVE, of the entity's curve type.
    assert sum(got["edges"].values()) == n_edge_curve
    assert got["edges"] == dict(text_kinds)


def test_step_text_summary_subprocess():
    path = abc_file("00256166", "step")
    res = nerve("inspect", path)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith(f"{path}: step")
    assert re.search(r"edges\s+\d+ \(", res.stdout) and re.search(r"sharp\s+\d+", res.stdout)
    assert res.stderr == ""


# ----------------------------------------------------------------------------- features YAML


def yaml_text_counts(path: Path) -> tuple[Counter, Counter, Counter]:
    """(curve types, sharp curve types, surface types) read from the YAML's lines.

    A record starts with ``- `` at column 0; its own keys are at indent 2 (or after ``- ``).
    """
    text = path.read_text()
    head, _, tail = text.partition("\nsurfaces:")
    assert head.startswith("curves:") or "\ncurves:" in head

    def records(section: str) -> list[dict]:
        out = []
        for chunk in re.split(r"^- ", section, flags=re.M)[1:]:
            keys = dict(re.findall(r"^(?:  )?(type|sharp): (\S+)$", "  " + chunk, flags=re.M))
            out.append(keys)
        return out

    curves = records(head)
    surfaces = records(tail)
    return (
        Counter(r["type"] for r in curves),
        Counter(r["type"] for r in curves if r.get("sharp") == "true"),
        Counter(r["type"] for r in surfaces),
    )


@pytest.mark.parametrize("model", ["00000655", "00000050", "00000002", "00000206"])
def test_features_json(model, capfd):
    path = abc_file(model, "features")
    got = inspect_json(path, capfd)
    assert set(got) == {"kind", "curves", "sharp", "surfaces"} and got["kind"] == "abc-features"
    curves, sharp, surfaces = yaml_text_counts(path)
    assert got["curves"] == dict(curves)
    assert {k: n for k, n in got["sharp"].items() if n} == dict(sharp)
    assert got["surfaces"] == dict(surfaces)


def test_features_beside_matching_obj_passes_and_text_summary():
    path = abc_file("00000655", "features")
    assert sibling_obj(path) == abc_file("00000655", "trimesh")
    res = nerve("inspect", path)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith(f"{path}: abc-features")
    assert re.search(r"surfaces\s+\d+", res.stdout)


def test_features_beside_truncated_obj_is_bad_input(tmp_path):
    feats, obj = abc_file("00000655", "features"), abc_file("00000655", "trimesh")
    lines = obj.read_text().splitlines()
    verts = [ln for ln in lines if ln.startswith("v ")]
    keep = len(verts) // 2
    faces = [
        ln
        for ln in lines
        if ln.startswith("f ") and all(int(tok.split("/")[0]) <= keep for tok in ln.split()[1:])
    ]
    assert faces  # the cut mesh still has triangles: only the index check can catch it
    (tmp_path / feats.name).write_bytes(feats.read_bytes())
    cut = tmp_path / obj.name
    cut.write_text("\n".join(verts[:keep] + faces) + "\n")
    res = nerve("inspect", tmp_path / feats.name, "--json")
    # the curves fit the first half; the surfaces name faces the cut OBJ lost
    assert_one_line_error(res, tmp_path / feats.name, "faces", "cut")
    assert cut.name in res.stderr and f"has {len(faces)} faces" in res.stderr


def _index_tops(features_path: Path) -> tuple[int, int]:
    """(largest curve vertex index, largest surface vertex index) read with PyYAML."""
    import yaml

    with open(features_path) as fh:
        doc = yaml.load(fh, Loader=yaml.CSafeLoader)

    def top(records) -> int:
        return max((max(r["vert_indices"]) for r in records if r.get("vert_indices")),
                   default=-1)

    return top(doc["curves"]), top(doc["surfaces"])


def _obj_vertex_count(obj: Path) -> int:
    return sum(1 for ln in obj.read_text().splitlines() if ln.startswith("v "))


@pytest.mark.parametrize("model", ["00000026", "00002300"])
def test_features_surfaces_beyond_obj_warn(model, capfd):
    """Real ABC pairs whose surfaces index vertices past the OBJ while the curves fit."""
    path, obj = abc_file(model, "features"), abc_file(model, "trimesh")
    top_curve, top_surface = _index_tops(path)
    n_obj = _obj_vertex_count(obj)
    assert top_curve < n_obj <= top_surface  # what the files hold
    assert cli.main(["inspect", str(path), "--json"]) == 0
    out, err = capfd.readouterr()
    assert out.count("\n") == 1
    got = json.loads(out)
    curves, sharp, surfaces = yaml_text_counts(path)
    assert got == {"kind": "abc-features", "curves": dict(curves),
                   "sharp": {k: got["sharp"][k] for k in got["sharp"]},
                   "surfaces": dict(surfaces)}
    assert {k: n for k, n in got["sharp"].items() if n} == dict(sharp)
    lines = [ln for ln in err.splitlines() if ln.startswith("warning: ")]
    assert len(lines) == 1, err
    line = lines[0]
    assert str(path) in line and obj.name in line and "curves are fine" in line
    assert f"surfaces index vertices up to {top_surface}" in line
    assert f"the OBJ has {n_obj}" in line
    # the text summary warns the same way and still exits 0
    assert cli.main(["inspect", str(path)]) == 0
    out, err = capfd.readouterr()
    assert out.startswith(f"{path}: abc-features") and line in err


def test_features_curves_beyond_cut_obj_is_bad_input(tmp_path):
    """00002300 beside a copy of its OBJ cut below the curves' largest index: exit 2."""
    feats, obj = abc_file("00002300", "features"), abc_file("00002300", "trimesh")
    top_curve, _ = _index_tops(feats)
    lines = obj.read_text().splitlines()
    verts = [ln for ln in lines if ln.startswith("v ")]
    keep = top_curve  # vertices 0 .. top_curve - 1: the last curve vertex is missing
    faces = [
        ln
        for ln in lines
        if ln.startswith("f ") and all(int(tok.split("/")[0]) <= keep for tok in ln.split()[1:])
    ]
    assert faces
    (tmp_path / feats.name).write_bytes(feats.read_bytes())
    cut = tmp_path / obj.name
    cut.write_text("\n".join(verts[:keep] + faces) + "\n")
    res = nerve("inspect", tmp_path / feats.name, "--json")
    assert_one_line_error(res, tmp_path / feats.name, "curve", "vertices")
    assert cut.name in res.stderr and str(keep) in res.stderr
    assert "warning" not in res.stderr


def test_yaml_that_is_not_features(tmp_path):
    stats = abc_file("00000050", "stats")
    assert_one_line_error(nerve("inspect", stats, "--json"), stats)
    other = tmp_path / "config.yml"
    other.write_text("name: bracket\nsize: [1, 2, 3]\n")
    assert_one_line_error(nerve("inspect", other), other)


# ----------------------------------------------------------------------------- meshes, points


def test_obj_mesh_json(capfd):
    obj = abc_file("00000655", "trimesh")
    v = np.array(
        [line.split()[1:4] for line in obj.open() if line.startswith("v ")], dtype=np.float64
    )
    n_faces = sum(1 for line in obj.open() if line.startswith("f "))
    got = inspect_json(obj, capfd)
    assert got == {
        "kind": "mesh",
        "vertices": len(v),
        "faces": n_faces,
        "bbox": [v.min(0).tolist(), v.max(0).tolist()],
    }


def test_stl_mesh_json(tmp_path, capfd):
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=2, radius=3.0)
    mesh.export(tmp_path / "ball.stl")
    got = inspect_json(tmp_path / "ball.stl", capfd)
    assert got["kind"] == "mesh" and got["faces"] == len(mesh.faces)
    np.testing.assert_allclose(got["bbox"], [mesh.bounds[0], mesh.bounds[1]], atol=1e-5)


def test_ply_with_faces_is_a_mesh(tmp_path, capfd):
    import trimesh

    box = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
    box.export(tmp_path / "box.ply")
    got = inspect_json(tmp_path / "box.ply", capfd)
    assert got["kind"] == "mesh" and got["faces"] == 12 and got["vertices"] == 8
    np.testing.assert_allclose(got["bbox"], [[-0.5, -1, -1.5], [0.5, 1, 1.5]])


def test_shipped_example(capfd):
    examples = REPO / "examples"
    step = inspect_json(examples / "part.step", capfd)
    n_edge_curve, text_kinds = step_text_counts(examples / "part.step")
    assert set(step["edges"]) == set(text_kinds) == {"Line", "Circle"}
    # OCC wrote this file: its seams are SEAM_CURVE entities, and seams are not curves; the
    # countersinks' cone-to-cylinder circles are written as two half circles each, which
    # count as one (full) circle.
    from converters.step.read import step_edges

    n_seams = len(re.findall(r"=\s*SEAM_CURVE\(", (examples / "part.step").read_text()))
    joined = [e for e in step_edges(examples / "part.step") if len(e.pieces) > 1]
    assert joined and all(e.kind == "Circle" and e.curve.is_full for e in joined)
    n_pieces = sum(len(e.pieces) - 1 for e in joined)
    assert n_seams > 0 and sum(step["edges"].values()) == n_edge_curve - n_seams - n_pieces
    assert sum(step["sharp"].values()) >= 1
    scan = inspect_json(examples / "scan.ply", capfd)
    assert scan["kind"] == "points" and scan["points"] == 16384


@pytest.mark.parametrize("suffix", [".ply", ".xyz", ".npy", ".pcd"])
def test_points_json(tmp_path, suffix, capfd):
    rng = np.random.default_rng(11)
    pts = rng.uniform(-20, 40, size=(333, 3))
    path = tmp_path / f"scan{suffix}"
    if suffix == ".pcd":  # written here by hand, not by the package
        head = (
            "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
            f"WIDTH {len(pts)}\nHEIGHT 1\nPOINTS {len(pts)}\nDATA ascii\n"
        )
        path.write_text(head + "".join(f"{x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in pts))
    else:
        save_points(pts, path)
    got = inspect_json(path, capfd)
    assert set(got) == {"kind", "points", "bbox"}
    assert got["kind"] == "points" and got["points"] == len(pts)
    np.testing.assert_allclose(got["bbox"], [pts.min(0), pts.max(0)], rtol=1e-6)


def test_points_text_summary(tmp_path):
    pts = np.array([[0.0, 0.0, 0.0], [10.0, 20.0, 30.0], [5.0, 5.0, 5.0]])
    path = save_points(pts, tmp_path / "three.xyz")
    res = nerve("inspect", path)
    assert res.returncode == 0, res.stderr
    assert "points   3" in res.stdout and "10 x 20 x 30" in res.stdout


# ----------------------------------------------------------------------------- bad input


def assert_one_line_error(res, path, *words):
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    assert "Traceback" not in res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("nerve-cad inspect: ")
    assert str(path) in lines[0]
    for w in words:
        assert w in lines[0].lower(), lines[0]
    assert res.stdout == ""


@pytest.mark.parametrize("suffix", [".step", ".yml", ".ply", ".obj"])
def test_missing_file(tmp_path, suffix):
    path = tmp_path / f"nothing{suffix}"
    assert_one_line_error(nerve("inspect", path, "--json"), path, "no such file")


def test_directory_given(tmp_path):
    assert_one_line_error(nerve("inspect", tmp_path), tmp_path, "folder")


@pytest.mark.parametrize("suffix", [".step", ".yml", ".xyz"])
def test_empty_file(tmp_path, suffix):
    path = tmp_path / f"empty{suffix}"
    path.write_bytes(b"")
    assert_one_line_error(nerve("inspect", path), path, "empty")


@pytest.mark.parametrize("suffix", [".step", ".yml", ".ply", ".pcd"])
def test_garbage_bytes(tmp_path, suffix):
    path = tmp_path / f"junk{suffix}"
    path.write_bytes(np.random.default_rng(5).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    assert_one_line_error(nerve("inspect", path, "--json"), path)


def test_truncated_step(tmp_path):
    src = abc_file("00000050", "step").read_bytes()
    path = tmp_path / "cut.step"
    path.write_bytes(src[: len(src) // 2])
    assert_one_line_error(nerve("inspect", path, "--json"), path)


def test_unknown_suffix(tmp_path):
    path = tmp_path / "part.iges"
    path.write_text("not supported")
    res = nerve("inspect", path)
    assert_one_line_error(res, path, "unknown")
    assert ".step" in res.stderr and ".ply" in res.stderr

"""Simulated scans (converters.scansim, ``nerve-cad scan``, ``build-dataset --scan-views``) of
parts built with cadquery and of a shared ABC STEP model."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from conftest import abc_file

from converters.part_mesh import load_part_mesh
from converters.points import load_points
from converters.scansim import ScanOptions, simulate_scan, view_directions
from nerve_cad.cli import main


@pytest.fixture(scope="module")
def bracket(tmp_path_factory):
    import cadquery as cq

    part = (cq.Workplane().box(40.0, 30.0, 10.0).faces(">Z").workplane().hole(8.0)
            .edges("|Z").fillet(3.0))
    path = tmp_path_factory.mktemp("part") / "bracket.step"
    cq.exporters.export(part, str(path))
    return path


def test_points_lie_on_the_surface_within_the_noise(bracket):
    v, f = load_part_mesh(bracket)
    opts = ScanOptions(views=3, pixels=160, noise=5e-4, outliers=0.01)
    scan = simulate_scan(v, f, opts, seed=1)
    diag = float(np.linalg.norm(v.max(0) - v.min(0)))
    assert len(scan.points) > 5000 and set(scan.view) == {0, 1, 2}
    mesh = trimesh.Trimesh(v, f)
    good = np.abs(trimesh.proximity.signed_distance(mesh, scan.points[~scan.outlier][::5]))
    assert np.percentile(good, 99) < 6 * opts.noise * diag
    assert 0.004 < scan.outlier.mean() < 0.02
    # the same seed, the same scan; another seed, other viewpoints
    again = simulate_scan(v, f, opts, seed=1)
    np.testing.assert_array_equal(again.points, scan.points)
    assert not np.allclose(simulate_scan(v, f, opts, seed=2).origins, scan.origins)


def test_one_view_sees_one_side_only(bracket):
    v, f = load_part_mesh(bracket)
    scan = simulate_scan(v, f, ScanOptions(views=1, pixels=160, noise=0.0, outliers=0.0),
                         seed=3)
    centre = (v.min(0) + v.max(0)) / 2
    towards = scan.origins[0] - centre
    towards /= np.linalg.norm(towards)
    mesh = trimesh.Trimesh(v, f)
    _, _, tri = trimesh.proximity.closest_point(mesh, scan.points[::7])
    # every point is on a face turned towards the camera (back faces are never seen)
    facing = mesh.face_normals[tri] @ towards
    assert (facing > -1e-6).mean() > 0.99
    full = simulate_scan(v, f, ScanOptions(views=6, pixels=160), seed=3)
    assert len(scan.points) < 0.5 * len(full.points)


def test_view_directions_are_spread_unit_vectors():
    d = view_directions(6, np.random.default_rng(0))
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    cos = d @ d.T - 2 * np.eye(6)
    assert cos.max() < 0.8  # no two cameras nearly together


def test_scan_command_writes_a_cloud_that_extract_reads(bracket, tmp_path, capsys):
    out = tmp_path / "cloud.ply"
    assert main(["scan", str(bracket), "-o", str(out), "--views", "2", "--pixels", "128",
                 "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    cloud = load_points(out)
    assert len(cloud.points) == report["points"] == sum(report["per_view"])
    assert report["views"] == 2 and report["options"]["pixels"] == 128
    # in the part's own units: within its box (40 x 30 x 10) up to the noise and outliers
    inside = np.all(np.abs(cloud.points) < [20.5, 15.5, 5.5], axis=1).mean()
    assert inside > 0.98


@pytest.mark.parametrize("flags, needle", [
    (["--views", "0"], "views"), (["--noise", "nan"], "noise"), (["--pixels", "3"], "pixels"),
    (["--max-angle", "120"], "max_angle"), (["--dropout", "1"], "dropout"),
])
def test_scan_command_refuses_bad_options(bracket, tmp_path, capsys, flags, needle):
    assert main(["scan", str(bracket), "-o", str(tmp_path / "c.ply"), *flags]) == 2
    err = capsys.readouterr().err
    assert err.strip().count("\n") == 0 and needle in err
    assert not (tmp_path / "c.ply").exists()


def test_build_dataset_scan_views_on_a_real_abc_model(abc_dir, tmp_path):
    step = abc_file("00256166", "step")
    out = tmp_path / "ds"
    assert main(["build-dataset", str(step), "-o", str(out), "--resolution", "16",
                 "--points", "4096", "--scan-views", "1"]) == 0
    m = json.loads((out / "manifest.json").read_text())
    assert m["parameters"]["scan_views"] == 1
    with np.load(out / "00256166.npz") as z:
        assert str(z["cloud"]) == "scan:1"
        one_view = z["points"].copy()
    assert 100 < len(one_view) <= 4096
    surface = tmp_path / "surface"
    assert main(["build-dataset", str(step), "-o", str(surface), "--resolution", "16",
                 "--points", "4096"]) == 0
    with np.load(surface / "00256166.npz") as z:
        assert str(z["cloud"]) == "surface" and len(z["points"]) == 4096
        assert "scan_views" not in json.loads((surface / "manifest.json").read_text())[
            "parameters"]
    # a one-sided scan leaves part of the surface unseen: surface samples far from any scan
    # point (2 cubes at r = 16) exist, and the scan's points all lie near the surface
    from scipy.spatial import cKDTree

    with np.load(surface / "00256166.npz") as z:
        samples = z["points"]
    far = cKDTree(one_view).query(samples)[0] > 2 * (2 / 16)
    assert 0.03 < far.mean() < 0.9
    assert np.percentile(cKDTree(samples).query(one_view)[0], 95) < 2 / 16
    # training asks a scan for the GT cubes it saw (as evaluate scores it), a surface
    # cloud for all of them
    from nerve_cad.model.data import NerveDataset

    def gt_cubes(folder):
        return len(NerveDataset(folder, split=None, resolution=16).load(0)[2])

    with np.load(out / "00256166.npz") as z:
        assert len(z["r16_cubes"]) == gt_cubes(surface)
    assert 0 < gt_cubes(out) < gt_cubes(surface)


def test_evaluate_scores_a_one_view_scan_against_the_gt_it_saw(abc_dir, tmp_path, capsys):
    """A one-sided scan: evaluate keeps the GT within one cube of the cloud's cubes (none of
    the kept cubes farther), so the shipped model's curve recall is higher than against all
    of the GT; --full-gt scores it against everything."""
    step = abc_file("00256166", "step")
    out = tmp_path / "ds"
    assert main(["build-dataset", str(step), "-o", str(out), "--resolution", "32",
                 "--scan-views", "1", "--split", "0", "0", "1"]) == 0
    capsys.readouterr()

    def run(*flags):
        assert main(["evaluate", str(out), "--json", "--passes", "1", *flags]) == 0
        return json.loads(capsys.readouterr().out)["items"][0]

    seen, full = run(), run("--full-gt")
    hidden = seen["counts"]["hidden_gt_cubes"]
    assert hidden > 0 and "hidden_gt_cubes" not in full["counts"]
    assert seen["counts"]["gt_cubes"] + hidden == full["counts"]["gt_cubes"]
    assert seen["fitted"]["recall"] > full["fitted"]["recall"]
    assert seen["grid"]["recall"] > full["grid"]["recall"]
    # the precision can only fall when GT is taken away
    assert seen["fitted"]["precision"] <= full["fitted"]["precision"]


def test_visible_grid_keeps_the_cubes_next_to_a_point():
    from nerve_cad.data.views import seen_cubes, visible_grid
    from nerve_cad.values.grid import NerveGrid

    r = 8  # cube edge 0.25; the point (0.1, 0.1, 0.1) lies in cube (4, 4, 4)

    def grid(cubes):
        n = len(cubes)
        faces = np.arange(3 * n).reshape(n, 3) % 2 == 0
        return NerveGrid(r, cubes, faces, np.linspace(-1, 1, 3 * n).reshape(n, 3))

    pts = np.array([[0.1, 0.1, 0.1]])
    assert len(seen_cubes(pts, r)) == 27 and len(seen_cubes(pts, r, 0)) == 1
    full = grid(np.array([[4, 4, 4], [5, 5, 5], [3, 4, 5], [6, 4, 4], [2, 2, 2], [4, 4, 7]]))
    seen = visible_grid(full, pts)
    assert seen.cubes.tolist() == [[4, 4, 4], [5, 5, 5], [3, 4, 5]]
    assert (seen.faces == full.faces[:3]).all() and (seen.points == full.points[:3]).all()
    # a point outside the grid counts in the border cube it is clipped to
    assert len(visible_grid(grid(np.array([[7, 7, 7], [6, 6, 6]])), np.array([[5.0, 5, 5]]))) == 2

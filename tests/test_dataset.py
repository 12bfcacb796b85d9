"""build-dataset on real models: a shared STEP file, an ABC features + OBJ model, bad files."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, abc_file

from converters.cad_model import READER, build_cad_dataset, find_sources
from nerve_cad.cli import main
from nerve_cad.data.dataset import BuildOptions, assign_split, build_item, load_item, model_seed
from nerve_cad.values.grid import NerveGrid

STEP_MODEL = "00256166"  # small STEP part
ABC_MODEL = "00004494"  # features + OBJ, small
RES = (16, 32)  # small grids keep the tests fast
NPTS = 2048


@pytest.fixture(scope="module")
def models(abc_dir, tmp_path_factory):
    """A folder in ABC layout: one STEP model, one features+OBJ model, two bad models."""
    d = tmp_path_factory.mktemp("models")
    for model, kind in ((STEP_MODEL, "step"), (ABC_MODEL, "features"), (ABC_MODEL, "trimesh")):
        src = abc_file(model, kind)
        (d / src.name).symlink_to(src)
    (d / "broken.step").write_text("ISO-10303-21;\nHEADER;\nthis is not a STEP file\n")
    feat = abc_file("00000002", "features")  # features without a mesh: no surface
    (d / feat.name).symlink_to(feat)
    return d


def _cli(models, out, *extra):
    return main(["build-dataset", str(models), "-o", str(out), "--resolution",
                 *map(str, RES), "--points", str(NPTS), *extra])


@pytest.fixture(scope="module")
def built(models, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    rc = _cli(models, out)
    return out, rc


def test_sources(models):
    src = {s.id: s for s in find_sources([models])}
    assert src[STEP_MODEL].kind == "step"
    assert src[ABC_MODEL].kind == "abc" and src[ABC_MODEL].file("trimesh")
    assert src["broken"].kind == "step"
    assert src["00000002"].kind == "abc" and src["00000002"].file("trimesh") is None


def test_manifest_and_failures(built):
    out, rc = built
    assert rc == 1  # two bad models
    m = json.loads((out / "manifest.json").read_text())
    assert m["parameters"]["resolutions"] == list(RES)
    assert m["parameters"]["points"] == NPTS
    by_id = {i["id"]: i for i in m["items"]}
    assert by_id[STEP_MODEL]["status"] == "ok" and by_id[ABC_MODEL]["status"] == "ok"
    assert by_id["broken"]["status"] == "failed" and "broken.step" in by_id["broken"]["reason"]
    assert by_id["00000002"]["status"] == "failed"
    assert "surface" in by_id["00000002"]["reason"]
    for i in m["items"]:
        assert set(i) == {"id", "source", "status", "reason", "split", "source_sha256"}
        assert i["split"] == assign_split(i["id"], (0.8, 0.1, 0.1))
        assert len(i["source_sha256"]) == 64  # the bad models' files were read too
    assert not (out / "broken.npz").exists()
    assert not list(out.glob("*.tmp")) and not list(out.glob(".*.tmp"))


@pytest.mark.parametrize("model", [STEP_MODEL, ABC_MODEL])
def test_item_keys_and_values(built, model):
    out, _ = built
    d = load_item(out / f"{model}.npz")
    assert d["points"].shape == (NPTS, 3) and d["points"].dtype == np.float32
    assert np.abs(d["points"]).max() <= 0.9 + 1e-5
    np.testing.assert_allclose(np.abs(d["points"]).max(axis=0).max(), 0.9, atol=0.02)
    assert d["frame_center"].shape == (3,) and d["frame_scale"].shape == ()
    assert d["gt_points"].ndim == 2 and d["gt_points"].shape[1] == 3
    assert d["gt_edges"].dtype == np.int64 and d["gt_edges"].max() < len(d["gt_points"])
    assert d["id"] == model
    for r in RES:
        g = NerveGrid.from_arrays(d, r)
        assert len(g) > 0 and g.faces.any()
        # the grid's points lie on the GT polyline's cubes, near the sampled surface
        from scipy.spatial import cKDTree

        dist, _ = cKDTree(d["points"]).query(g.global_points())
        assert np.median(dist) < 2.0 / r
    # GT curves lie on the sampled surface (model coordinates and frame agree)
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(d["points"]).query(d["gt_points"])
    assert np.percentile(dist, 95) < 0.05


def test_resume_skips_and_leaves_files(built, models):
    out, _ = built
    items = sorted(out.glob("*.npz"))
    mtimes = {p: p.stat().st_mtime_ns for p in items}
    rc = _cli(models, out)
    assert rc == 1
    m = json.loads((out / "manifest.json").read_text())
    st = {i["id"]: i["status"] for i in m["items"]}
    assert st[STEP_MODEL] == "skipped" and st[ABC_MODEL] == "skipped"
    assert st["broken"] == "failed"  # failures are retried, and fail again
    assert all(p.stat().st_mtime_ns == mtimes[p] for p in items)


def test_broken_item_file_is_rebuilt(models, tmp_path):
    opts = BuildOptions(out_dir=str(tmp_path), resolutions=RES, points=NPTS)
    src = next(s for s in find_sources([models]) if s.id == STEP_MODEL)
    (tmp_path / f"{STEP_MODEL}.npz").write_bytes(b"PK\x03\x04 truncated")
    r = build_item(src, opts, READER)
    assert r.status == "ok"
    first = load_item(r.path)["points"]
    assert first.shape == (NPTS, 3)
    assert build_item(src, opts, READER).status == "skipped"
    # other parameters: rebuilt, not skipped
    r2 = build_item(src, BuildOptions(out_dir=str(tmp_path), resolutions=RES, points=NPTS,
                                      seed=5), READER)
    assert r2.status == "ok"
    assert not np.array_equal(first, load_item(r2.path)["points"])
    assert not list(tmp_path.glob(".*.tmp"))


def test_deterministic_across_runs_and_workers(built, models, tmp_path):
    out, _ = built
    m = build_cad_dataset([models], tmp_path, BuildOptions(out_dir=str(tmp_path), resolutions=RES,
                                                       points=NPTS), workers=2, progress=False)
    assert m.count("ok") == 2 and m.count("failed") == 2
    for model in (STEP_MODEL, ABC_MODEL):
        a, b = load_item(out / f"{model}.npz"), load_item(tmp_path / f"{model}.npz")
        assert a.keys() == b.keys()
        for k in a:
            if k != "source":
                np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_seed_and_noise_change_points(models, tmp_path):
    src = next(s for s in find_sources([models]) if s.id == STEP_MODEL)
    base = dict(resolutions=RES, points=NPTS)
    a = build_item(src, BuildOptions(out_dir=str(tmp_path / "a"), **base), READER)
    b = build_item(src, BuildOptions(out_dir=str(tmp_path / "b"), seed=1, **base), READER)
    c = build_item(src, BuildOptions(out_dir=str(tmp_path / "c"), noise=0.5, **base), READER)
    pa, pb, pc = (load_item(x.path) for x in (a, b, c))
    assert not np.allclose(pa["points"], pb["points"])
    np.testing.assert_array_equal(pa["r16_cubes"], pb["r16_cubes"])  # labels do not depend
    # same seed: the same clean points plus noise of sigma 0.5 l (l of r=16) per axis
    diff = (pc["points"] - pa["points"]).astype(np.float64)
    l0 = 2.0 / RES[0]
    assert abs(diff.std() - 0.5 * l0) < 0.05 * l0


def test_seed_and_split_helpers():
    assert model_seed(0, "a") == model_seed(0, "a") != model_seed(1, "a")
    ids = [f"{i:08d}" for i in range(3000)]
    splits = [assign_split(i, (0.8, 0.1, 0.1)) for i in ids]
    frac = {s: splits.count(s) / len(ids) for s in ("train", "val", "test")}
    assert abs(frac["train"] - 0.8) < 0.03 and abs(frac["val"] - 0.1) < 0.02
    assert assign_split("x", (0, 0, 1)) == "test"


def test_bad_usage(tmp_path, capsys):
    assert main(["build-dataset", str(tmp_path / "nope"), "-o", str(tmp_path / "o")]) == 2
    assert "nope" in capsys.readouterr().err
    assert main(["build-dataset", str(tmp_path), "-o", str(tmp_path / "o"),
                 "--split", "0.5", "0.1", "0.1"]) == 2
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["build-dataset", str(empty), "-o", str(tmp_path / "o")]) == 2


def test_cli_json_subprocess(models, tmp_path):
    only_step = tmp_path / "in"
    only_step.mkdir()
    src = abc_file(STEP_MODEL, "step")
    (only_step / src.name).symlink_to(src)
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "nerve_cad", "build-dataset", str(only_step),
                        "-o", str(out), "--resolution", "16", "--points", "512", "--json"],
                       capture_output=True, text=True, cwd=REPO, timeout=120,
                       env={**os.environ, "PYTHONPATH": str(REPO)})
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    assert summary["ok"] == 1 and summary["failed"] == 0
    assert Path(summary["manifest"]).is_file()


# ---------------------------------------------------------------- official NerVE pickles


def _segments(points, edges):
    """Edges as a set of unordered pairs of rounded coordinates (vertex order ignored)."""
    p = np.round(np.asarray(points, np.float64), 6)
    return {tuple(sorted((tuple(p[a]), tuple(p[b])))) for a, b in edges}


@pytest.mark.parametrize("model", [STEP_MODEL, ABC_MODEL])
def test_official_round_trip(built, model, tmp_path):
    import pickle

    from converters.nerve_official import export_official, import_official

    out, _ = built
    item_path = out / f"{model}.npz"
    d = load_item(item_path)
    r = RES[1]
    written = export_official(item_path, tmp_path / model, r)
    assert {p.name for p in written} == {f"nerve_reso{r}.pkl", f"nerve_reso{r}_curve.pkl",
                                         "pc_obj.pkl", f"step_edge_reso{r}.pkl"}
    with open(tmp_path / model / f"nerve_reso{r}.pkl", "rb") as fh:
        off = pickle.load(fh)
    # the official loader's cube-local transform gives our points back
    step = 2.0 / r
    centers = step * off["cube_idx"] + (step / 2.0 - 1.0)
    np.testing.assert_allclose((off["cube_points"] - centers) * r, d[f"r{r}_points"], atol=1e-5)
    assert off["cube_faces"].shape == (len(off["cube_idx"]), 3)
    np.testing.assert_allclose(np.linalg.norm(off["cube_tan"], axis=1), 1.0, atol=1e-6)
    back = import_official(tmp_path / model)
    for k in (f"r{r}_cubes", f"r{r}_faces"):
        np.testing.assert_array_equal(back[k], d[k], err_msg=k)
    np.testing.assert_allclose(back[f"r{r}_points"], d[f"r{r}_points"], atol=1e-5)
    np.testing.assert_array_equal(back["points"], d["points"])
    assert f"r{RES[0]}_cubes" not in back  # only the exported resolution
    assert len(back["gt_points"]) == len(d["gt_points"])
    assert len(back["gt_edges"]) == len(d["gt_edges"])
    assert _segments(back["gt_points"], back["gt_edges"]) == _segments(d["gt_points"],
                                                                       d["gt_edges"])
    np.testing.assert_array_equal(back["frame_center"], np.zeros(3))


def test_official_import_applies_stable_offset(built, tmp_path):
    import pickle

    from converters.nerve_official import export_official, import_official

    out, _ = built
    r = RES[1]
    folder = tmp_path / "m"
    export_official(out / f"{STEP_MODEL}.npz", folder, r)
    off = np.array([0.003, -0.002, 0.001])
    for name in (f"nerve_reso{r}.pkl", "pc_obj.pkl"):
        with open(folder / name, "rb") as fh:
            obj = pickle.load(fh)
        obj["stable_offset"] = off
        with open(folder / name, "wb") as fh:
            pickle.dump(obj, fh)
    back = import_official(folder)
    np.testing.assert_allclose(back["frame_center"], -off)
    # pickles that run code are refused
    with open(folder / "pc_obj.pkl", "wb") as fh:
        pickle.dump({"pc": np.zeros((3, 3)), "x": os.getcwd}, fh)
    from nerve_cad.errors import NerveInputError

    with pytest.raises(NerveInputError, match="refusing"):
        import_official(folder)


def test_killed_run_leaves_no_broken_item(models, tmp_path):
    import signal
    import time

    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "nerve_cad", "build-dataset", str(models), "-o", str(out),
           "--resolution", *map(str, RES), "--points", str(NPTS)]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    p = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 60 and not list(out.glob("*.npz")):
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)  # mid-run: after the first item, during the next
    p.wait(timeout=30)
    for f in out.glob("*.npz"):
        assert load_item(f)["points"].shape == (NPTS, 3)  # complete or absent
    (out / f".{STEP_MODEL}.npz.999999.tmp").write_bytes(b"PK partial")  # as if killed mid-write
    # a re-run cleans up after the killed process and finishes the job
    rc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, timeout=120).returncode
    assert rc == 1  # the two bad models
    assert not list(out.glob(".*.tmp"))
    m = json.loads((out / "manifest.json").read_text())
    st = {i["id"]: i["status"] for i in m["items"]}
    assert st[STEP_MODEL] in ("ok", "skipped") and st[ABC_MODEL] in ("ok", "skipped")

"""`nerve-cad extract` with the shipped model: the README's main job, end to end."""

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO

from converters.points import load_points, save_points
from converters.step.read import step_edges
from nerve_cad.cli import main

SCAN = REPO / "examples" / "scan.ply"


def _run(*args):
    return subprocess.run([sys.executable, "-m", "nerve_cad", "extract", *map(str, args)],
                          capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def example_run(tmp_path_factory):
    out_dir = tmp_path_factory.mktemp("extract")
    out = out_dir / "edges.step"
    proc = _run(SCAN, "-o", out, "--json", "--save-grid", out_dir / "grid.npz",
                "--png", out_dir / "preview.png")
    assert proc.returncode == 0, proc.stderr
    return out_dir, json.loads(proc.stdout)


def test_example_scan_gives_curves_in_the_scans_own_coordinates(example_run):
    out_dir, report = example_run
    edges = step_edges(out_dir / "edges.step")
    assert len(edges) == sum(report["curves"].values()) >= 10
    pts = load_points(SCAN).points
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    size = float(np.max(hi - lo))
    samples = np.vstack([e.curve.sample(size / 200) for e in edges])
    # Curves lie on the part (mm, where the part is), not in the normalised frame.
    assert np.all(samples >= lo - 0.05 * size) and np.all(samples <= hi + 0.05 * size)
    assert float(np.max(samples.max(axis=0) - samples.min(axis=0))) > 0.5 * size
    assert report["points"]["read"] == 16384
    for stage in ("read", "prepare", "knn", "network", "pwl", "refine", "fit", "step_write"):
        assert report["seconds"][stage] >= 0
    # the STEP file came from the forked writer process, which had OpenCascade loaded
    assert report["peak_mib"]["main"] > 100 and report["peak_mib"]["writer"] > 50
    # a clean cloud: face flags at the plain threshold
    assert report["noise"]["face_logit"] == 0 and report["noise"]["level"] < 0.05


def test_noisy_scan_is_said_so_and_linked_at_a_lower_face_threshold(tmp_path):
    """The example with Gaussian noise of sigma l/4 (l: a 32^3 cube of its frame): extract
    says the cloud is noisy, and its grid has the cubes of the plain face threshold with
    more face flags (above logit -1)."""
    from nerve_cad.model import load_inference_model
    from nerve_cad.model.predict import face_logit, predict_occupancy
    from nerve_cad.pipeline.extract import extract_curves

    pts = load_points(SCAN).points
    size = float(np.max(pts.max(axis=0) - pts.min(axis=0)))
    sigma = 0.25 * (2 / 32) * size / 1.8  # the frame maps the largest side onto 1.8
    noisy = pts + np.random.default_rng(0).normal(0.0, sigma, pts.shape)
    save_points(noisy, tmp_path / "noisy.xyz")
    proc = _run(tmp_path / "noisy.xyz", "-o", tmp_path / "n.step")
    assert proc.returncode == 0, proc.stderr
    assert "noisy (level" in proc.stdout and "face flags above logit -1.00" in proc.stdout
    assert "32^3 model (noisy cloud" in proc.stdout  # auto: the noisy-cloud 32^3 model
    assert "the 32^3 model for noisy clouds" in proc.stdout
    model = load_inference_model()
    result = extract_curves(noisy, model)
    assert result.noise > 0.1 and face_logit(result.noise) == -1.0
    occ = predict_occupancy(model, result.scan.points.astype(np.float32))
    plain = occ._replace(noise=0.0).grid(model.threshold, model.low_threshold)
    assert np.array_equal(result.grid.cubes, plain.cubes)
    assert result.grid.faces.sum() > plain.faces.sum()


def test_scaled_and_moved_scan_gives_scaled_and_moved_curves(tmp_path):
    pts = load_points(SCAN).points
    moved = pts * 2.0 + np.array([500.0, -200.0, 40.0])
    save_points(moved, tmp_path / "moved.xyz")
    assert main(["extract", str(tmp_path / "moved.xyz"), "-o", str(tmp_path / "m.step")]) == 0
    samples = np.vstack([e.curve.sample(1.0) for e in step_edges(tmp_path / "m.step")])
    lo, hi = moved.min(axis=0), moved.max(axis=0)
    assert np.all(samples >= lo - 5.0) and np.all(samples <= hi + 5.0)


def test_mesh_input_is_sampled(tmp_path):
    import cadquery as cq

    box = cq.Workplane().box(40, 30, 20).faces(">Z").hole(10)
    cq.exporters.export(box, str(tmp_path / "part.stl"))
    assert main(["extract", str(tmp_path / "part.stl"), "-o", str(tmp_path / "e.step")]) == 0
    assert len(step_edges(tmp_path / "e.step")) >= 4


def test_dense_clouds_are_read_at_each_models_own_count(tmp_path):
    """A cloud larger than any model reads: auto picks on 16384 points of it, the 64^3 model
    then reads 32768 (MODEL_POINTS) and the 32^3 one 16384, each pass its own subsample of
    that many where the cloud holds several (up to one per pass); --points sets the count
    per pass (and auto picks on that many); a mesh is sampled for every pass."""
    import cadquery as cq

    from nerve_cad.constants import MODEL_POINTS
    from nerve_cad.model import ModelChoice, load_inference_model
    from nerve_cad.pipeline.extract import extract_curves
    from nerve_cad.pipeline.scan import clean_scan, frame_scan

    part = cq.Workplane().box(40, 30, 20).faces(">Z").hole(10).edges("|Z").fillet(3)
    cq.exporters.export(part, str(tmp_path / "part.stl"))
    dense = load_points(tmp_path / "part.stl", mesh_points=50000).points
    coarse, fine = load_inference_model(resolution=32), load_inference_model(resolution=64)
    auto = extract_curves(dense, ModelChoice(coarse, fine))
    assert auto.model is fine and auto.scan.n_used == MODEL_POINTS[64] == 32768
    assert auto.scan.pass_points == 32768  # 50000 points hold one subsample of 32768
    assert auto.choice.startswith("clean cloud") and len(auto.curves) >= 10
    own = extract_curves(dense, coarse)
    assert (own.scan.pass_points, own.scan.n_used) == (MODEL_POINTS[32], 3 * 16384)
    assert len(own.curves) >= 10
    # three disjoint subsamples, the first the one a single subsample is
    blocks = own.scan.points.reshape(3, 16384, 3)
    assert len(np.unique(own.scan.points, axis=0)) == 3 * 16384
    single = frame_scan(clean_scan(dense), max_points=16384)
    assert np.allclose(single.frame.from_frame(single.points),
                       own.scan.frame.from_frame(blocks[0]))
    given = extract_curves(dense, fine, max_points=20000).scan
    assert (given.pass_points, given.n_used) == (20000, 40000)
    sparse = extract_curves(dense, ModelChoice(coarse, fine), max_points=4096)
    assert sparse.model is coarse and (sparse.scan.pass_points, sparse.scan.n_used) == (
        4096, 4 * 4096)
    assert extract_curves(dense, coarse, passes=1).scan.n_used == 16384
    noisy = dense + np.random.default_rng(0).normal(0.0, 0.25 * (2 / 32) * 40 / 1.8,
                                                   dense.shape)
    picked = extract_curves(noisy, ModelChoice(coarse, fine))
    assert picked.model is coarse and picked.scan.pass_points == 16384
    proc = _run(tmp_path / "part.stl", "-o", tmp_path / "e.step", "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["points"] == {"read": 4 * 32768, "outliers": 0, "used": 4 * 32768,
                                "per_pass": 32768}
    assert report["resolution"] == 64


def _write_xyz(path, pts):
    np.savetxt(path, pts)
    return path


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda p: p.write_text(""), "empty"),
        (lambda p: _write_xyz(p, np.random.default_rng(0).normal(size=(5, 3))), "only 5 points"),
        (lambda p: p.write_text("0 0 0\n1 nan 0\n" + "1 2 3\n" * 20), "NaN or infinite"),
        (lambda p: _write_xyz(p, np.outer(np.linspace(0, 1, 500), [1, 2, 3])), "one line"),
        (lambda p: _write_xyz(p, np.c_[np.random.default_rng(1).uniform(size=(500, 2)),
                                       np.zeros(500)]), "one plane"),
        (lambda p: p.write_bytes(b"\x00\xff garbage \x13" * 50), ""),
    ],
)
def test_bad_scans_exit_2_with_one_line_and_no_file(tmp_path, make, message):
    scan = tmp_path / "scan.xyz"
    make(scan)
    out = tmp_path / "edges.step"
    proc = _run(scan, "-o", out)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert "scan.xyz" in lines[0] and message in lines[0]
    assert not out.exists() and list(tmp_path.iterdir()) == [scan]


def test_missing_scan_and_unwritable_output(tmp_path):
    proc = _run(tmp_path / "nope.ply", "-o", tmp_path / "e.step")
    assert proc.returncode == 2 and "nope.ply" in proc.stderr
    proc = _run(SCAN, "-o", tmp_path / "no_such_dir" / "e.step")
    assert proc.returncode == 2 and "does not exist" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_resolution_picks_the_shipped_model(example_run, tmp_path):
    """By default (auto) the clean example goes to the 64^3 model and a 4096-point cloud of
    it to the 32^3 one, and extract says which and why; --resolution 32 runs the 32^3 model;
    a resolution none ships, a model file of another one, auto with --model, or a word
    that is not one is a one-line error and no file."""
    from nerve_cad.model import DEFAULT_WEIGHTS

    _, report = example_run
    assert report["resolution"] == 64
    assert report["model_choice"] == "clean cloud, 6.3 points per 32^3 cube"
    proc = _run(SCAN, "-o", tmp_path / "e32.step", "--resolution", "32", "--json")
    assert proc.returncode == 0, proc.stderr
    coarse = json.loads(proc.stdout)
    assert coarse["resolution"] == 32 and coarse["model_choice"] is None
    assert coarse["cubes"] < report["cubes"]
    assert len(step_edges(tmp_path / "e32.step")) >= 10
    proc = _run(SCAN, "-o", tmp_path / "sparse.step", "--points", "4096")
    assert proc.returncode == 0, proc.stderr
    assert "32^3 model (sparse cloud (2.0 points per 32^3 cube, fewer than the 3 that 64^3 " \
        "needs)" in proc.stdout
    for flags, message in ((["--resolution", "48"], "no shipped model at resolution 48"),
                           (["--model", DEFAULT_WEIGHTS, "--resolution", "64"],
                            "trained at resolution 32"),
                           (["--model", DEFAULT_WEIGHTS, "--resolution", "auto"],
                            "--resolution auto picks one of the shipped models"),
                           (["--resolution", "fine"], "'auto' or a whole number")):
        proc = _run(SCAN, "-o", tmp_path / "e.step", *flags)
        assert proc.returncode == 2 and message in proc.stderr, proc.stderr
        assert len(proc.stderr.strip().splitlines()) <= 2  # argparse adds its usage line
        assert not (tmp_path / "e.step").exists()


def test_model_choice_reads_noise_and_density():
    """ModelChoice's rule on the example's prepared cloud: clean, 16384 points (6.3 per
    occupied 32^3 cube) or 12000 -> the fine model; 4096 points (2.0 per cube), or one side
    of the part only, as dense as the whole -> as the whole; Gaussian noise of sigma l/4
    -> the coarse one, whatever k the models read; it refuses a pair that is not coarse
    then finer."""
    from nerve_cad.model import ModelChoice, load_inference_model
    from nerve_cad.model.choice import points_per_cube
    from nerve_cad.model.config import NOISE_LEVELS, NerveConfig
    from nerve_cad.model.infer import knn_offsets
    from nerve_cad.model.predict import noise_level
    from nerve_cad.pipeline.scan import prepare_scan

    coarse, fine = load_inference_model(resolution=32), load_inference_model(resolution=64)
    choice = ModelChoice(coarse, fine)
    pts = prepare_scan(load_points(SCAN).points, k=8).points
    rng = np.random.default_rng(0)
    assert choice.pick(pts).model is fine and choice.pick(pts).noise < NOISE_LEVELS[0]
    assert points_per_cube(pts, 32) == pytest.approx(6.3, abs=0.05)
    assert choice.pick(pts[rng.permutation(len(pts))[:12000]]).model is fine
    few = choice.pick(pts[rng.permutation(len(pts))[:4096]])
    assert few.model is coarse and few.reason.startswith("sparse cloud (2.0 points per")
    for side in (pts[pts[:, 0] > 0], pts[pts[:, 0] < 0]):  # fewer points, as dense
        assert len(side) < 12000 and choice.pick(side).model is fine
    cloud = pts + rng.normal(0.0, 0.25 * 2 / 32, pts.shape)
    noisy = choice.pick(cloud)
    assert noisy.model is coarse and noisy.noise > NOISE_LEVELS[1]
    # the noise read from the sampled points' own search is predict_occupancy's reading
    full = noise_level(knn_offsets(cloud.astype(np.float32), 8, 32), 32)
    assert noisy.noise == pytest.approx(full, abs=1e-6)
    assert noisy.reason.startswith("noisy cloud")
    with pytest.raises(ValueError, match="must be finer"):
        ModelChoice(fine, coarse)

    class Other:  # a finer model that reads other neighbours: the same noise reading
        config = NerveConfig(resolution=64, k=16)

    other = ModelChoice(coarse, Other())
    assert other.k == 16 and other.pick(cloud).noise == pytest.approx(noisy.noise, abs=1e-9)


def test_auto_gives_a_noisy_cloud_to_the_noisy_model_and_a_sparse_one_to_the_coarse():
    """The shipped choice holds three models: the example's clean cloud goes to 64^3, a
    4096-point subsample to the 32^3 model of 8 neighbours, the cloud with sigma l/4 noise
    to the 32^3 model for noisy clouds (which reads more neighbours), and the reasons say
    so."""
    from nerve_cad.model import ModelChoice, load_inference_model
    from nerve_cad.model.files import NOISY_WEIGHTS, shipped_weights
    from nerve_cad.pipeline.scan import prepare_scan

    choice = ModelChoice.shipped(load_inference_model)
    assert choice.paths == (shipped_weights(32), shipped_weights(64), NOISY_WEIGHTS)
    coarse, fine, noisy = choice.models
    assert coarse.config.k == fine.config.k == 8 < noisy.config.k == choice.k
    assert noisy.config.resolution == coarse.config.resolution == 32
    pts = prepare_scan(load_points(SCAN).points, k=8).points
    rng = np.random.default_rng(0)
    assert choice.pick(pts).model is fine
    assert choice.pick(pts[rng.permutation(len(pts))[:4096]]).model is coarse
    picked = choice.pick(pts + rng.normal(0.0, 0.25 * 2 / 32, pts.shape))
    assert picked.model is noisy and picked.reason.endswith("the 32^3 model for noisy clouds")
    with pytest.raises(ValueError, match="coarse one's resolution"):
        ModelChoice(coarse, fine, noisy=fine)


def test_passes_default_is_the_models_and_one_pass_differs(example_run, tmp_path):
    from nerve_cad.model import load_model

    _, report = example_run
    shipped = load_model()
    assert report["passes"] == shipped.passes and report["threshold"] == shipped.threshold
    proc = _run(SCAN, "-o", tmp_path / "one.step", "--json", "--passes", "1")
    assert proc.returncode == 0, proc.stderr
    one = json.loads(proc.stdout)
    assert one["passes"] == 1 and len(step_edges(tmp_path / "one.step")) >= 10
    if shipped.passes > 1:
        assert one["cubes"] != report["cubes"]  # the averaged occupancy changes the grid
    bad = _run(SCAN, "-o", tmp_path / "bad.step", "--passes", "5")
    assert bad.returncode == 2 and not (tmp_path / "bad.step").exists()


def test_hysteresis_keeps_more_cubes_and_bad_thresholds_are_one_line(example_run, tmp_path):
    """The default grid (hysteresis at 0.4) holds the plain grid (--low-threshold equal to
    --threshold) and more; a low threshold above the threshold, or one outside [0, 1], is a
    one-line error and no file."""
    _, report = example_run
    assert report["low_threshold"] == pytest.approx(0.4) and report["threshold"] > 0.4
    proc = _run(SCAN, "-o", tmp_path / "plain.step", "--json", "--save-grid",
                tmp_path / "plain.npz", "--low-threshold", str(report["threshold"]))
    assert proc.returncode == 0, proc.stderr
    plain = json.loads(proc.stdout)
    assert plain["low_threshold"] == plain["threshold"] == report["threshold"]
    assert plain["cubes"] < report["cubes"]
    for flags in (["--low-threshold", "0.9"], ["--threshold", "0.5", "--low-threshold", "0.6"],
                  ["--low-threshold", "-0.1"]):
        proc = _run(SCAN, "-o", tmp_path / "e.step", *flags)
        assert proc.returncode == 2 and "low threshold" in proc.stderr, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "e.step").exists()

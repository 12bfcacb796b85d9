"""`nerve-cad evaluate` and nerve_cad.evaluation.evaluate: grid metrics, curve CD/HD, oracle,
failures."""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys

import cadquery as cq
import numpy as np
import pytest

from converters.cad_model import build_cad_dataset
from nerve_cad.cli import main
from nerve_cad.data.dataset import BuildOptions, load_item
from nerve_cad.evaluation.evaluate import (
    curve_figures,
    evaluate_dataset,
    gt_curveset,
    polyline_samples,
    summarize,
)
from nerve_cad.model import load_model, predict_grid
from nerve_cad.model.metrics import grid_metrics
from nerve_cad.model.network import NerveConfig
from nerve_cad.model.train import TrainOptions, train
from nerve_cad.pipeline.backend import grid_to_curves
from nerve_cad.values.grid import NerveGrid

R = 16


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    d = tmp_path_factory.mktemp("evaluate")
    parts = {
        "plate": cq.Workplane("XY").box(60, 40, 10).faces(">Z").workplane().hole(12).val(),
        "block": cq.Workplane("XY").box(30, 30, 30).edges("|Z").chamfer(3).val(),
        "disc": (cq.Workplane("XY").circle(20).extrude(6).faces(">Z").workplane()
                 .rect(10, 10).cutThruAll().val()),
    }
    steps = []
    for name, shape in parts.items():
        p = d / f"{name}.step"
        shape.exportStep(str(p))
        steps.append(p)
    ds = d / "ds"
    opts = BuildOptions(out_dir=str(ds), resolutions=(R,), points=2000, split=(1.0, 0.0, 0.0))
    m = build_cad_dataset(steps, ds, opts, progress=False)
    assert m.count("ok") == 3, [i.reason for i in m.items]
    return ds


@pytest.fixture(scope="module")
def tiny_model(dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("model") / "tiny.pt"
    train(dataset, out, config=NerveConfig(resolution=R, width=8),
          options=TrainOptions(epochs=2, lr=1e-2, batch_size=3, min_points=1000,
                               max_points=2000, progress=False, rotations="none"))
    return out


def _run_json(argv):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(argv)
    return rc, json.loads(buf.getvalue())


def _brute(a, b):
    d = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1))
    dab, dba = d.min(axis=1), d.min(axis=0)
    return (np.mean(dab**2) + np.mean(dba**2), (dab.max() + dba.max()) / 2,
            (dab.mean() + dba.mean()) / 2, max(dab.max(), dba.max()))


def test_oracle_only_figures_match_an_independent_computation(dataset):
    rc, rep = _run_json(["evaluate", str(dataset), "--oracle-only", "-r", str(R),
                         "--split", "train", "--json"])
    assert rc == 0
    assert rep["resolution"] == R and rep["model"] is None
    assert [it["status"] for it in rep["items"]] == ["ok"] * 3
    l = 2.0 / R
    step = 0.1 * l
    for it in rep["items"]:
        assert it["grid"] is None and it["pwl"] is None and it["fitted"] is None
        # the GT grid's back end recovers the part's curves well
        assert it["oracle_fitted"]["hd_nerve"] < l, it
        assert it["oracle_fitted"]["hd"] >= it["oracle_fitted"]["hd_nerve"]
        # recompute from scratch, with brute-force distances
        arrays = load_item(dataset / f"{it['id']}.npz")
        be = grid_to_curves(NerveGrid.from_arrays(arrays, R), exact=True)  # as the oracle
        gt = polyline_samples(arrays["gt_points"], arrays["gt_edges"], step)
        fit = np.vstack([c.sample(step) for c in be.curves.curves])
        pwl = polyline_samples(be.refined.vertices, be.refined.edges, step)
        for key, pts in (("oracle_fitted", fit), ("oracle_pwl", pwl)):
            want = _brute(pts, gt)
            got = it[key]
            assert [got["cd_nerve"], got["hd_nerve"], got["cd_mean"], got["hd"]] == \
                pytest.approx(list(want), rel=1e-9, abs=1e-12)
    s = rep["summary"]
    assert s["items"] == 3 and s["ok"] == 3 and s["failed"] == 0
    hds = [it["oracle_fitted"]["hd_nerve"] for it in rep["items"]]
    assert s["median"]["oracle_fitted"]["hd_nerve"] == pytest.approx(np.median(hds))
    assert s["mean"]["oracle_fitted"]["hd_nerve"] == pytest.approx(np.mean(hds))


def test_tiny_trained_model_grid_metrics(dataset, tiny_model):
    """With a model: R_o/P_o/C_e/D_p equal grid_metrics of predict_grid; every item listed."""
    rc, rep = _run_json(["evaluate", str(dataset), "--model", str(tiny_model), "--split",
                         "train", "--threshold", "0.3", "--json", "--limit", "2"])
    assert rc == 0
    assert rep["resolution"] == R and len(rep["items"]) == 2
    model = load_model(tiny_model)
    for it in rep["items"]:
        assert it["status"] in ("ok", "partial")
        if it["status"] == "partial":
            assert it["reason"].startswith("prediction: ")
        arrays = load_item(dataset / f"{it['id']}.npz")
        pred = predict_grid(model, arrays["points"], threshold=0.3)
        want = grid_metrics(pred, NerveGrid.from_arrays(arrays, R)).to_json()
        assert it["grid"] == pytest.approx(want, nan_ok=True)
        assert it["counts"]["pred_cubes"] == len(pred)
        assert it["oracle_fitted"] is not None  # the oracle column is there too
        assert "network" in it["seconds"]


def test_model_resolution_mismatch_and_flags(dataset, tiny_model):
    assert main(["evaluate", str(dataset), "--model", str(tiny_model), "-r", "32"]) == 2
    assert main(["evaluate", str(dataset), "--model", str(tiny_model), "--oracle-only"]) == 2
    assert main(["evaluate", str(dataset), "--oracle-only", "--split", "nope"]) == 2


def test_no_shipped_model_at_a_resolution_is_a_clear_error(dataset):
    p = subprocess.run([sys.executable, "-m", "nerve_cad", "evaluate", str(dataset), "-r", "48"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "no shipped model at resolution 48" in lines[0], p.stderr
    assert "shipped resolutions: 32" in lines[0], p.stderr
    assert "Traceback" not in p.stderr


def test_bad_inputs_and_failed_items(dataset, tmp_path):
    assert main(["evaluate", str(tmp_path / "missing"), "--oracle-only"]) == 2
    # the build put every item in train: the default test split is empty -> a clear error
    assert main(["evaluate", str(dataset), "--oracle-only", "-r", str(R)]) == 2
    # no grid at the asked resolution: listed as failed, exit 1
    rc, rep = _run_json(["evaluate", str(dataset), "--oracle-only", "-r", "32", "--split",
                         "train", "--json"])
    assert rc == 1
    assert all(it["status"] == "failed" and "resolution 32" in it["reason"]
               for it in rep["items"])
    # a broken item next to good ones: listed with its reason, the others evaluated
    bad = tmp_path / "ds"
    bad.mkdir()
    man = json.loads((dataset / "manifest.json").read_text())
    for it in man["items"]:
        (bad / f"{it['id']}.npz").write_bytes((dataset / f"{it['id']}.npz").read_bytes())
    (bad / "plate.npz").write_bytes(b"not a zip")
    (bad / "manifest.json").write_text(json.dumps(man))
    ev = evaluate_dataset(bad, resolution=R, split="train", progress=False)
    status = {it.id: it.status for it in ev.items}
    assert status == {"plate": "failed", "block": "ok", "disc": "ok"}
    assert "plate.npz" in ev.failed()[0].reason
    assert ev.summary["failed"] == 1 and ev.summary["ok"] == 2
    assert ev.summary == summarize(ev.items)


def test_png_previews(dataset, tmp_path):
    out = tmp_path / "png"
    rc = main(["evaluate", str(dataset), "--oracle-only", "-r", str(R), "--split", "train",
               "--limit", "1", "--png-dir", str(out)])
    assert rc == 0
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) == 1 and pngs[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_curve_figures_hand_case_and_gt_curveset():
    a = np.array([[0.0, 0, 0], [1, 0, 0]])
    b = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0]])
    f = curve_figures(a, b, 0.5)
    assert f.cd_nerve == pytest.approx(0 + 1 / 3)
    assert f.hd_nerve == pytest.approx(0.5)
    assert f.cd_mean == pytest.approx(1 / 6)
    assert f.hd == pytest.approx(1.0)
    # b's third point is 1 away from a: two of three found; every point of a is on b
    assert (f.recall, f.precision) == (pytest.approx(2 / 3), 1.0)
    assert curve_figures(a, b, 1.0).recall == 1.0
    s = polyline_samples(b, np.array([[0, 1], [1, 2]]), 0.25)
    assert len(s) == 10 and np.allclose(s[:5, 0], np.linspace(0, 1, 5))
    # a square loop and a dangling segment: two curves, the loop closed
    pts = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0]])
    cs = gt_curveset(pts, np.array([[0, 1], [1, 2], [2, 3], [3, 0], [1, 4]]))
    lengths = sorted(round(c.length(), 9) for c in cs.curves)
    assert sum(lengths) == pytest.approx(5.0)
    # a long chain whose cumulative length rounds above its total, with a repeated point:
    # drawn, not dropped (issue 16: 8 of 31 chains of one item were missing in previews)
    d = np.random.default_rng(0).random((11, 40)).tolist()[10]
    assert (np.cumsum(d) / np.sum(d))[-1] > 1.0
    xs = np.concatenate([[0.0], np.cumsum(d)])
    chain = np.stack([xs, np.zeros_like(xs), np.zeros_like(xs)], axis=1)
    chain = np.insert(chain, 5, chain[5], axis=0)  # a repeated vertex
    edges = np.stack([np.arange(len(chain) - 1), np.arange(1, len(chain))], axis=1)
    (one,) = gt_curveset(chain, edges).curves
    assert one.length() == pytest.approx(xs[-1])


def test_grid_figures_are_the_networks_and_curves_come_from_the_hysteresis_grid(tmp_path,
                                                                                capsys):
    """On a real ABC part with the shipped model: R_o/P_o score the cubes above the
    threshold whatever the low threshold, the back end gets the larger hysteresis grid, and
    --low-threshold equal to the threshold makes the two one grid."""
    from conftest import abc_file

    out = tmp_path / "ds"
    assert main(["build-dataset", str(abc_file("00256166", "step")), "-o", str(out),
                 "--resolution", "32", "--split", "0", "0", "1"]) == 0
    capsys.readouterr()

    def run(*flags):
        assert main(["evaluate", str(out), "--json", "--passes", "1", "--no-oracle",
                     *flags]) == 0
        return json.loads(capsys.readouterr().out)["items"][0]

    default, plain = run(), run("--low-threshold", "0.7", "--threshold", "0.7")
    assert default["grid"] == plain["grid"]
    assert default["counts"]["network_cubes"] == plain["counts"]["network_cubes"]
    assert plain["counts"]["pred_cubes"] == plain["counts"]["network_cubes"]
    assert default["counts"]["pred_cubes"] > default["counts"]["network_cubes"]
    assert main(["evaluate", str(out), "--low-threshold", "0.8"]) == 2
    assert "low threshold 0.8 is above" in capsys.readouterr().err


def test_resolution_auto_scores_each_item_with_the_model_extract_picks(tmp_path, capsys):
    """--resolution auto: a clean item is scored with the 64^3 model and the same part with
    noise of sigma l/4 with the 32^3 model for noisy clouds, each with the figures of that
    model's own run; auto with --model, or with --oracle-only, is a one-line error."""
    from conftest import REPO, abc_file

    from nerve_cad.model.files import NOISY_WEIGHTS, shipped_weights

    src = abc_file("00256166", "step")
    for name, noise, want, path in (("clean", 0.0, 64, shipped_weights(64)),
                                    ("noisy", 0.25, 32, NOISY_WEIGHTS)):
        ds = tmp_path / name
        opts = BuildOptions(out_dir=str(ds), resolutions=(32, 64), noise=noise,
                            split=(0.0, 0.0, 1.0))
        assert build_cad_dataset([src], ds, opts, progress=False).count("ok") == 1
        flags = ["--json", "--passes", "1", "--no-oracle"]
        assert main(["evaluate", str(ds), "--resolution", "auto", *flags]) == 0
        rep = json.loads(capsys.readouterr().out)
        item = rep["items"][0]
        assert rep["resolution"] == "auto" and item["counts"]["resolution"] == want
        assert main(["evaluate", str(ds), "--model", str(path), *flags]) == 0
        alone = json.loads(capsys.readouterr().out)["items"][0]
        assert item["fitted"] == alone["fitted"] and item["grid"] == alone["grid"]
    for flags in (["--model", str(REPO / "nerve_cad/model/weights/nerve32.pt")],
                  ["--oracle-only"]):
        assert main(["evaluate", str(tmp_path / "clean"), "--resolution", "auto",
                     *flags]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "auto" in err[0], err


def test_paired_comparison_of_two_evaluations(dataset, tiny_model, tmp_path):
    """benchmarks/paired.py on two real evaluations (1 and 2 test-time passes): every
    figure's mean difference is B's mean minus A's over the paired items, inside its
    bootstrap interval, and the items split into better / worse / same; an evaluation
    against itself differs by exactly 0; no common item is a clear error."""
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import paired as bench

    from nerve_cad.evaluation.paired import paired_figures

    files = []
    for passes in (1, 2):
        rc, data = _run_json(["evaluate", str(dataset), "--model", str(tiny_model),
                              "--split", "train", "--no-oracle", "--passes", str(passes),
                              "--json"])
        assert rc == 0
        files.append(tmp_path / f"p{passes}.json")
        files[-1].write_text(json.dumps(data))
    out = tmp_path / "rows.json"
    assert bench.main([str(files[0]), str(files[1]), "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    a = {i["id"]: i for i in json.loads(files[0].read_text())["items"]}
    assert {r["group"] for r in rows} == {"grid"} | ({"fitted"} if any(
        i.get("fitted") for i in a.values()) else set())
    for r in rows:
        assert r["n"] >= 1 and r["better"] + r["worse"] + r["same"] == r["n"]
        assert r["diff"] == pytest.approx(r["mean_b"] - r["mean_a"], abs=1e-12)
        assert r["low"] - 1e-12 <= r["diff"] <= r["high"] + 1e-12
    items = list(a.values())
    for r in paired_figures(items, items):
        assert (r.diff, r.low, r.high, r.same) == (0.0, 0.0, 0.0, r.n)
    # a known shift: each point distance 0.01 lower, better on every item, interval -0.01
    shifted = [dict(i, grid=dict(i["grid"], point_distance=i["grid"]["point_distance"]
                                 - 0.01)) for i in items]
    (row,) = paired_figures(items, shifted, [("grid", "point_distance")])
    assert row.better == row.n == len(items)
    assert row.low == pytest.approx(-0.01) and row.high == pytest.approx(-0.01)
    other = [dict(i, id=f"x{i['id']}") for i in items]
    with pytest.raises(ValueError, match="no item in common"):
        paired_figures(items, other)
    assert bench.main([str(files[0]), str(tmp_path / "missing.json")]) == 2


def test_points_gives_each_pass_its_own_subsample(tmp_path, capsys):
    """--points N: each pass reads N points of an item's cloud, the passes disjoint
    subsamples in turn (as extract reads a dense scan); one pass reads the first, which
    is the subsample extract's scan preparation keeps."""
    from conftest import abc_file

    from nerve_cad.data.item import load_item
    from nerve_cad.evaluation.evaluate import evaluate_item
    from nerve_cad.model.checkpoint import load_model
    from nerve_cad.pipeline.scan import subsample

    out = tmp_path / "ds"
    assert main(["build-dataset", str(abc_file("00256166", "step")), "-o", str(out),
                 "--resolution", "32", "--points", "8192", "--split", "0", "0", "1"]) == 0
    capsys.readouterr()

    def run(*flags):
        assert main(["evaluate", str(out), "--json", "--no-oracle", *flags]) == 0
        return json.loads(capsys.readouterr().out)["items"][0]

    full, turns = run("--passes", "2"), run("--passes", "2", "--points", "4096")
    assert full["status"] == turns["status"] == "ok" and full["grid"] != turns["grid"]
    one = run("--passes", "1", "--points", "4096")
    arrays = load_item(next(out.glob("*.npz")))
    model = load_model(resolution=32)
    model.passes = 1
    first = evaluate_item({**arrays, "points": subsample(arrays["points"], 4096)},
                          resolution=32, model=model, oracle=False)
    assert one["grid"] == first.to_json()["grid"]
    assert main(["evaluate", str(out), "--points", "0"]) == 2
    assert "--points must be >= 1" in capsys.readouterr().err

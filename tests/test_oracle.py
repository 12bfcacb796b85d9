"""The oracle round trip (nerve_cad.evaluation.roundtrip): STEP -> GT grid -> back end -> STEP
-> figures.

Models: three cadquery parts built here and one shared ABC STEP, the fast ones of
benchmarks/oracle_roundtrip.py, where they measured recall = precision = 1 and
HD <= 0.4 l at r = 32 and 64 (docs/benchmarks.md, "Oracle round trip"); asserted with a
margin: recall, precision >= 0.98 and HD <= l / 2 (issue 4's target). The plate (filleted
outline: corners under a few cubes) met it at r = 32 only once corners on a fillet kept
their cube point. The slow test asserts issue 4's target in the median over the
benchmark's 20 models at r = 64 (met), and the paper's refinement falling short there.
"""

from __future__ import annotations

import cadquery as cq
import numpy as np
import pytest

from converters.step.read import step_edges
from converters.step.roundtrip import oracle_roundtrip
from nerve_cad.evaluation.roundtrip import compare_curves
from nerve_cad.values.curves import Circle, Line
from nerve_cad.values.frame import Frame


def _flange():
    return (
        cq.Workplane("XY").circle(40).extrude(8)
        .faces(">Z").workplane().circle(18).extrude(20)
        .faces(">Z").workplane().hole(16)
        .faces("<Z").workplane().polarArray(30, 0, 360, 6).hole(5)
        .edges(">Z").chamfer(1.5)
    ).val()


def _plate():
    return (
        cq.Workplane("XY").box(80, 50, 10).edges("|Z").fillet(6)
        .faces(">Z").workplane().rect(56, 30, forConstruction=True).vertices().hole(6)
        .faces(">Z").workplane().slot2D(30, 10).cutBlind(-4)
    ).val()


def _ellipse_block():
    return (
        cq.Workplane("XY").box(60, 40, 12)
        .faces(">Z").workplane().ellipse(18, 9).cutBlind(-6)
        .faces(">Z").workplane().center(22, 12).circle(4).cutThruAll()
    ).val()


@pytest.fixture(scope="module")
def models(tmp_path_factory, abc_dir):
    d = tmp_path_factory.mktemp("oracle")
    out = {}
    for name, shape in (("flange", _flange()), ("ellipse", _ellipse_block()),
                        ("plate", _plate())):
        p = d / f"{name}.step"
        shape.exportStep(str(p))
        out[name] = p
    hits = sorted((abc_dir / "00256166").glob("*.step"))
    assert hits, "shared ABC model 00256166 has no STEP file"
    out["00256166"] = hits[0]
    return d, out


@pytest.mark.parametrize("name", ["flange", "ellipse", "plate", "00256166"])
def test_oracle_roundtrip_meets_target(models, name):
    d, paths = models
    results = oracle_roundtrip(paths[name], d, resolutions=(32, 64))
    assert [r.resolution for r in results] == [32, 64]
    for res in results:
        rep = res.report
        l = 2.0 / res.resolution
        assert rep["recall"] >= 0.98, (name, res.resolution, rep["recall"])
        assert rep["precision"] >= 0.98, (name, res.resolution, rep["precision"])
        assert rep["hd"] <= 0.5 * l, (name, res.resolution, rep["hd"] / l)
        assert rep["hd_nerve"] <= rep["hd"] + 1e-12
        # every source curve found, every written curve on the source
        assert rep["curves_found"]["source"][0] == rep["curves_found"]["source"][1]
        assert rep["curves_found"]["output"][0] == rep["curves_found"]["output"][1]
        # the written file is a real STEP holding the fitted curves
        assert res.output.is_file()
        assert len(step_edges(res.output)) == len(res.curves.curves)
        assert set(res.seconds) >= {"refine", "fit", "backend", "write"}
        assert res.seconds["backend"] == pytest.approx(res.seconds["refine"]
                                                       + res.seconds["fit"])


def test_oracle_reports_a_removed_curve(models):
    """A curve the back end cannot keep shows as a miss: a free segment under N_p cubes."""
    d, paths = models
    res = oracle_roundtrip(paths["flange"], d, resolutions=(32,))[0]
    # the same figures, with a far-away extra source curve the output lacks
    extra = Line(np.array([500.0, 500.0, 500.0]), np.array([501.0, 500.0, 500.0]))
    lo = np.min([c.sample(1.0).min(axis=0) for c in res.source_curves], axis=0)
    hi = np.max([c.sample(1.0).max(axis=0) for c in res.source_curves], axis=0)
    frame = Frame.from_bounds(lo, hi, half_extent=1.0)
    rep = compare_curves([*res.source_curves, extra], res.curves.curves, frame,
                         resolution=32, details=True)
    n = len(res.source_curves)
    assert rep["curves_found"]["source"] == [n, n + 1]
    assert rep["per_curve"]["source"][-1] > 1.0  # far away in frame units
    assert rep["recall"] < 1.0


def test_compare_curves_hand_case():
    """A unit circle against itself and against a copy shifted by 0.01 along its normal."""
    c = Circle(np.zeros(3), np.array([0.0, 0, 1]), np.array([1.0, 0, 0]), 1.0)
    c2 = Circle(np.array([0, 0, 0.01]), np.array([0.0, 0, 1]), np.array([1.0, 0, 0]), 1.0)
    frame = Frame(np.zeros(3), 1.0)
    same = compare_curves([c], [c], frame, resolution=32)
    assert same["hd"] == pytest.approx(0.0, abs=1e-9)
    assert same["recall"] == same["precision"] == 1.0
    shifted = compare_curves([c], [c2], frame, resolution=32, step=0.001)
    assert shifted["hd"] == pytest.approx(0.01, rel=1e-3)
    assert shifted["cd_nerve"] == pytest.approx(2 * 0.01**2, rel=1e-2)
    far = compare_curves([c], [c2], frame, resolution=32, tolerance=0.005)
    assert far["recall"] == far["precision"] == 0.0


@pytest.mark.slow
def test_oracle_median_target_at_r64(tmp_path, abc_dir):
    """Issue 4 over benchmarks/oracle_roundtrip.py's models at r = 64: median HD <= l / 2,
    median recall and precision >= 0.98; with the paper's refinement and the earlier fit
    tolerances (its --paper) the median HD is above l / 2."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import oracle_roundtrip as bench

    out = tmp_path / "figures.json"
    assert bench.main(["--resolutions", "64", "--abc-dir", str(abc_dir), "--json", str(out)]) == 0
    import json

    reps = json.loads(out.read_text())
    assert len(reps) == 20, [r["model"] for r in reps]
    l = 2.0 / 64
    assert np.median([r["hd"] for r in reps]) <= 0.5 * l
    assert np.median([r["recall"] for r in reps]) >= 0.98
    assert np.median([r["precision"] for r in reps]) >= 0.98
    paper = tmp_path / "paper.json"
    assert bench.main(
        ["--resolutions", "64", "--abc-dir", str(abc_dir), "--paper", "--json", str(paper)]
    ) == 0
    assert np.median([r["hd"] for r in json.loads(paper.read_text())]) > 0.5 * l

"""`nerve-cad roundtrip`: a cadquery part's STEP against STEPs of (some of) its sharp edges."""

from __future__ import annotations

import json
import subprocess
import sys

import cadquery as cq
import numpy as np
import pytest

from converters.step.read import step_edges
from converters.step.roundtrip import step_roundtrip as roundtrip
from converters.step.write import write_step
from nerve_cad.cli import main
from nerve_cad.values.curves import Circle, Line, transform_curve
from nerve_cad.values.grid import CurveSet


@pytest.fixture(scope="module")
def parts(tmp_path_factory):
    d = tmp_path_factory.mktemp("roundtrip")
    box = d / "box.step"
    cq.exporters.export(cq.Workplane().box(30, 20, 10), str(box))
    holed = d / "holed.step"
    cq.exporters.export(cq.Workplane().box(30, 20, 10).faces(">Z").workplane().hole(8), str(holed))
    out = {"dir": d, "box": box, "holed": holed}
    for name in ("box", "holed"):
        sharp = [e.curve for e in step_edges(out[name]) if e.sharp]
        out[f"{name}_sharp"] = sharp
        out[f"{name}_edges"] = write_step(CurveSet(tuple(sharp)), d / f"{name}_edges.step")
    return out


def _json(argv, capsys):
    assert main(["roundtrip", *map(str, argv), "--json"]) == 0
    text = capsys.readouterr().out
    assert text.count("\n") == 1
    return json.loads(text)


def test_all_sharp_edges_give_full_recall_and_zero_distance(parts, capsys):
    r = _json([parts["box"], parts["box_edges"]], capsys)
    assert r["source_sharp"] == {"Line": 12}
    assert r["output_curves"] == {"Line": 12}
    assert r["recall"] == 1.0 and r["precision"] == 1.0
    assert r["hd"] < 1e-9 and r["hd_nerve"] < 1e-9 and r["cd_nerve"] < 1e-15
    assert r["curves_found"] == {"source": [12, 12], "output": [12, 12]}
    assert r["frame"]["half_extent"] == 1.0
    assert r["frame"]["scale"] == pytest.approx(15.0, rel=1e-6)  # largest side 30 -> [-1, 1]
    assert r["tolerance"] == pytest.approx(1 / 32) and r["step"] == pytest.approx(0.2 / 32)


def test_circles_kept(parts, capsys):
    r = _json([parts["holed"], parts["holed_edges"], "--resolution", "64"], capsys)
    assert r["source_sharp"] == r["output_curves"]
    assert r["source_sharp"]["Line"] == 12 and r["source_sharp"].get("Circle", 0) >= 2
    assert r["recall"] == 1.0 and r["precision"] == 1.0 and r["hd"] < 1e-7
    assert r["tolerance"] == pytest.approx(1 / 64)


def test_missing_edges_lower_recall_not_precision(parts, capsys):
    kept = parts["box_sharp"][:9]
    path = write_step(CurveSet(tuple(kept)), parts["dir"] / "box9.step")
    r = _json([parts["box"], path], capsys)
    assert r["recall"] < 1.0
    assert r["precision"] == 1.0
    assert r["curves_found"] == {"source": [9, 12], "output": [9, 9]}
    # the three missing edges' samples are all that is missed (up to their end points)
    total = sum(c.length() for c in parts["box_sharp"])
    missing = sum(c.length() for c in parts["box_sharp"][9:])
    assert r["recall"] == pytest.approx(1 - missing / total, abs=0.02)
    assert r["hd"] > 0.1 and r["hd_nerve"] == pytest.approx(r["hd"] / 2)


def test_shifted_output_distances_in_frame_units(parts):
    # every output curve moved by 0.3 model units along z: 0.02 frame units (scale 15)
    moved = [transform_curve(c, 1.0, [0, 0, 0.3]) for c in parts["box_sharp"]]
    path = write_step(CurveSet(tuple(moved)), parts["dir"] / "moved.step")
    r = roundtrip(parts["box"], path, tolerance=0.01)
    # edges parallel to the shift: distance to the moved copy is <= 0.02; others exactly 0.02
    assert r["hd"] == pytest.approx(0.02, rel=1e-6)
    assert 0 < r["cd_mean"] <= 0.02 + 1e-12
    assert r["recall"] < 1.0 and r["precision"] < 1.0
    r2 = roundtrip(parts["box"], path, tolerance=0.021)
    assert r2["recall"] == 1.0 and r2["precision"] == 1.0
    np.testing.assert_allclose(r2["frame"]["center"], [0, 0, 0], atol=1e-6)


def test_text_output(parts, capsys):
    assert main(["roundtrip", str(parts["box"]), str(parts["box_edges"])]) == 0
    out = capsys.readouterr().out
    assert "recall  1.0000" in out and "CD" in out and "HD" in out
    assert "types   agreement 1.000 (source Line as Line 1.00)" in out
    assert "pieces  1.00 output curves per source curve, 100% of the 12 that came back" in out


def test_types_say_what_each_source_curve_came_back_as(parts, capsys):
    # the holed box's edges back as written: every type agrees
    r = _json([parts["holed"], parts["holed_edges"]], capsys)
    t = r["types"]
    assert t["agreement"] == 1.0 and t["output_agreement"] == 1.0
    assert t["by_source"]["Circle"]["Circle"] == pytest.approx(1.0)
    assert t["by_source"]["Line"]["share"] + t["by_source"]["Circle"]["share"] == pytest.approx(1)
    # the hole's circles as B-splines through the same points: the same geometry, but not
    # a circle for a CAD tool
    from nerve_cad.values.curves import BSpline, Circle

    def as_spline(c):  # a degree-1 spline through 13 points of a circle
        if not isinstance(c, Circle):
            return c
        pts = c.sample(c.length() / 12)
        return BSpline(np.r_[0, np.linspace(0, 1, len(pts)), 1], pts, 1)

    splined = [as_spline(c) for c in parts["holed_sharp"]]
    path = write_step(CurveSet(tuple(splined)), parts["dir"] / "holed_splines.step")
    r = _json([parts["holed"], path], capsys)
    t = r["types"]
    circ = t["by_source"]["Circle"]
    assert circ["Circle"] == 0.0 and circ["BSpline"] > 0.95
    assert t["by_source"]["Line"]["Line"] == pytest.approx(1.0)
    assert t["agreement"] == pytest.approx(1 - t["by_source"]["Circle"]["share"], abs=0.01)
    assert r["recall"] > 0.99  # the distances alone do not tell


def _cli(*argv):
    return subprocess.run(
        [sys.executable, "-m", "nerve_cad", "roundtrip", *map(str, argv)],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_bad_inputs_exit_2_with_one_line(parts, tmp_path):
    not_step = tmp_path / "notes.step"
    not_step.write_text("hello\n")
    edges_only = parts["box_edges"]
    cases = [
        ([tmp_path / "missing.step", edges_only], "missing.step"),
        ([parts["box"], tmp_path / "missing.step"], "missing.step"),
        ([not_step, edges_only], "notes.step"),
        ([parts["box"], edges_only, "--resolution", "0"], "--resolution"),
        ([parts["box"], edges_only, "--tolerance", "-1"], "--tolerance"),
        ([parts["box"], edges_only, "--timeout", "-1"], "--timeout"),
        # the worker is stopped from the parent: reading takes far longer than 10 ms
        ([parts["box"], edges_only, "--timeout", "0.01"], "did not finish in 0.01 s"),
    ]
    for argv, named in cases:
        p = _cli(*argv)
        assert p.returncode == 2, (argv, p.stderr)
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and named in lines[0], (argv, p.stderr)
        assert "Traceback" not in p.stderr and p.stdout == ""


def test_source_without_sharp_edges_is_bad_input(parts, tmp_path, capsys):
    sphere = tmp_path / "sphere.step"
    cq.exporters.export(cq.Workplane().sphere(5), str(sphere))
    assert not any(e.sharp for e in step_edges(sphere))
    assert main(["roundtrip", str(sphere), str(parts["box_edges"])]) == 2
    err = capsys.readouterr().err
    assert "no sharp edges" in err and "sphere.step" in err and err.count("\n") == 1


def test_real_abc_model_sharp_curves_round_trip(tmp_path):
    from conftest import abc_file

    step = abc_file("00144025", "step")
    sharp = [e for e in step_edges(step) if e.sharp]
    out = write_step(CurveSet(tuple(e.curve for e in sharp)), tmp_path / "edges.step")
    r = roundtrip(step, out)
    kinds: dict[str, int] = {}
    for e in sharp:
        kinds[e.kind] = kinds.get(e.kind, 0) + 1
    assert r["source_sharp"] == r["output_curves"] == kinds
    assert "BSpline" in kinds and "Circle" in kinds
    assert r["recall"] == 1.0 and r["precision"] == 1.0
    assert r["hd"] < 1e-9
    assert r["curves_found"] == {"source": [len(sharp)] * 2, "output": [len(sharp)] * 2}


def test_counts_text_says_arcs_are_trimmed_circles_in_step():
    from nerve_cad.evaluation.roundtrip import counts_text

    assert counts_text({"Arc": 4, "Line": 2, "Circle": 2}) == (
        "Line 2, Circle 2, Arc 4; in the STEP file 6 Circle, arcs being trimmed circles")
    assert counts_text({"BSpline": 1, "Line": 3}) == "Line 3, BSpline 1"


def test_pieces_count_the_output_curves_each_source_curve_comes_back_as(parts, capsys):
    whole = {"mean": 1.0, "one_piece": 1.0, "curves": 12}
    r = _json([parts["box"], parts["box_edges"]], capsys)
    assert r["pieces"] == {**whole, "by_source": {"Line": whole}}
    # every edge cut into three lines: the same samples, three pieces each
    cut = []
    for c in parts["box_sharp"]:
        a, b = c.evaluate([0.0])[0], c.evaluate([1.0])[0]
        knots = [a + (b - a) * t for t in (0.0, 0.2, 0.7, 1.0)]
        cut += [Line(p, q) for p, q in zip(knots[:-1], knots[1:], strict=True)]
    path = write_step(CurveSet(tuple(cut)), parts["dir"] / "box_cut.step")
    r = _json([parts["box"], path], capsys)
    assert r["recall"] == 1.0 and r["precision"] == 1.0
    cut3 = {"mean": 3.0, "one_piece": 0.0, "curves": 12}
    assert r["pieces"] == {**cut3, "by_source": {"Line": cut3}}
    # the holed box's circles cut in two where its lines stay whole: by source type
    circles = [c for c in parts["holed_sharp"] if type(c).__name__ == "Circle"]
    halves = [Circle(c.center, c.normal, c.x_axis, c.radius, t0, t1)
              for c in circles for t0, t1 in ((0.0, np.pi), (np.pi, 2 * np.pi))]
    rest = [c for c in parts["holed_sharp"] if type(c).__name__ != "Circle"]
    path = write_step(CurveSet(tuple(rest + halves)), parts["dir"] / "holed_cut.step")
    p = _json([parts["holed"], path], capsys)["pieces"]["by_source"]
    assert p["Line"] == {"mean": 1.0, "one_piece": 1.0, "curves": 12}
    assert p["Circle"] == {"mean": 2.0, "one_piece": 0.0, "curves": len(circles)}
    # a missing edge is not a piece: 9 covered curves in one piece each
    r = _json([parts["box"], write_step(CurveSet(tuple(parts["box_sharp"][:9])),
                                         parts["dir"] / "box9p.step")], capsys)
    assert {k: r["pieces"][k] for k in ("mean", "one_piece", "curves")} == {
        "mean": 1.0, "one_piece": 1.0, "curves": 9}


def test_pieces_of_nothing_covered_are_none():
    from nerve_cad.evaluation.roundtrip import piece_figures

    owner = np.zeros(5, dtype=np.int64)
    assert piece_figures(owner, owner, np.zeros(5, bool), 10) == {
        "mean": None, "one_piece": None, "curves": 0}
    # a curve whose covered samples are spread thinly over many outputs still counts one
    assert piece_figures(np.zeros(40, np.int64), np.arange(40) // 2, np.ones(40, bool),
                         10)["mean"] == 1.0
    # the samples next to a curve's ends make no piece: an output curve that runs on into
    # the first 10 samples (a tangent join) does not cut it
    near = np.where(np.arange(100) < 8, 1, 0)
    assert piece_figures(np.zeros(100, np.int64), near, np.ones(100, bool), 10)["mean"] == 1.0
    assert piece_figures(np.zeros(100, np.int64), np.where(np.arange(100) < 30, 1, 0),
                         np.ones(100, bool), 10)["mean"] == 2.0
    near = np.arange(5)
    # one of two covered: came back (half), in one piece; one of three: did not come back
    assert piece_figures(owner[:2], near[:2], np.array([True, False]), 10)["curves"] == 1
    assert piece_figures(owner[:3], near[:3], np.array([True, False, False]), 10)["curves"] == 0

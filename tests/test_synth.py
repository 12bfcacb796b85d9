"""Synthetic corpus: part generators, ABC-layout writer, read-back and sharpness agreement."""

from __future__ import annotations

import numpy as np
import pytest

from nerve_cad.data.synth import (
    BASE_KINDS,
    MISS_BASE_KINDS,
    MISS_FEATURE_KINDS,
    SIZE_RANGE_MM,
    PartSpec,
    make_part,
)

SEED = 7
N_PARTS = 20


@pytest.fixture(scope="module")
def parts():
    return [make_part(SEED, i) for i in range(N_PARTS)]


def test_parts_are_single_valid_solids_at_varied_scales(parts):
    from OCP.BRepCheck import BRepCheck_Analyzer

    sizes = []
    for solid, spec in parts:
        assert isinstance(spec, PartSpec)
        assert BRepCheck_Analyzer(solid.wrapped).IsValid(), spec.name
        assert len(solid.Solids()) == 1, spec.name
        assert solid.Volume() > 0, spec.name
        bb = solid.BoundingBox()
        side = max(bb.xlen, bb.ylen, bb.zlen)
        assert side == pytest.approx(spec.size_mm, rel=1e-3), spec.name
        assert SIZE_RANGE_MM[0] * 0.999 <= side <= SIZE_RANGE_MM[1] * 1.001
        sizes.append(side)
    assert max(sizes) / min(sizes) > 20, "sizes should span orders of magnitude"


def test_parts_vary_in_base_and_features(parts):
    bases = {spec.base for _, spec in parts}
    assert bases <= set(BASE_KINDS)
    assert len(bases) >= 5
    assert sum(len(spec.features) for _, spec in parts) >= N_PARTS
    assert len({spec.name for _, spec in parts}) == N_PARTS


def test_make_part_is_deterministic(parts):
    for i in (0, 3, 11):
        solid, spec = make_part(SEED, i)
        ref_solid, ref_spec = parts[i]
        assert spec == ref_spec
        assert len(solid.Edges()) == len(ref_solid.Edges())
        assert solid.Volume() == pytest.approx(ref_solid.Volume(), rel=1e-9)
    other = [make_part(SEED + 1, i)[1] for i in range(4)]
    assert [s.name for s in other] != [s.name for _, s in parts[:4]]


def test_generator_seed_accepted():
    a = make_part(np.random.default_rng(5), 2)[1]
    b = make_part(np.random.default_rng(5), 2)[1]
    assert a == b


def test_negative_index_rejected():
    with pytest.raises(ValueError, match="index"):
        make_part(1, -1)


# ----------------------------------------------------------------------------- mixes

# PartSpec names of parts 0-19 of seed 7, recorded before the "real-misses" mix was added:
# the default mix must keep drawing exactly these (the historic corpus, byte for byte).
DEFAULT_MIX_NAMES = [
    "revolve_spline+spline_cut+rib+fillet@138mm",
    "polygon_prism+spline_cut@7.58mm",
    "shaft+ellipse_cut+blind_hole+cross_hole@99.1mm",
    "spline_prism+pocket+bevel_cut+ellipse_cut+slot+spline_cut@50.9mm",
    "disc+ellipse_cut+boss@47.2mm",
    "plate+chamfer+fillet+rib@382mm",
    "housing+through_hole+cbore_hole+fillet@1.68mm",
    "disc+spline_cut+spline_cut@215mm",
    "loft+bevel_cut+cross_hole+angled_hole+fillet@46.4mm",
    "polygon_prism+cbore_hole+fillet@24.2mm",
    "loft+through_hole@169mm",
    "disc+spline_boss+spline_cut@9.6mm",
    "disc+cross_hole+step+blind_hole@5.62mm",
    "shaft+through_hole+slot+pocket+spline_cut+chamfer+spline_boss+blind_hole+ellipse_cut@9.58mm",
    "revolve_spline+cross_hole+spline_boss+slot+blind_hole+spline_cut+spline_cut+spline_boss+angled_hole+angled_hole@370mm",
    "revolve_spline+through_hole+slot@112mm",
    "revolve_spline+chamfer+spline_cut+angled_hole+fillet@4.18mm",
    "loft+blind_hole+step+csk_hole+bevel_cut+cross_hole+csk_hole+fillet+spline_cut+cross_hole+spline_cut+chamfer+csk_hole@4.65mm",
    "spline_prism+blind_hole+rib+fillet+cross_hole+cross_hole+cross_hole@50mm",
    "spline_prism@3.12mm",
]


def test_default_mix_is_unchanged(parts):
    assert [spec.name for _, spec in parts] == DEFAULT_MIX_NAMES
    assert all(spec.attempt == 0 and spec.mix == "default" for _, spec in parts)
    _, spec = make_part(SEED, 3, mix="default")
    assert spec == parts[3][1]


def test_unknown_mix_rejected():
    with pytest.raises(ValueError, match="unknown mix 'bogus'"):
        make_part(SEED, 0, mix="bogus")


MISS_N = 16


@pytest.fixture(scope="module")
def miss_parts():
    return [make_part(SEED, i, mix="real-misses") for i in range(MISS_N)]


def _has_miss_pattern(spec) -> bool:
    return spec.base in MISS_BASE_KINDS or any(f in MISS_FEATURE_KINDS for f in spec.features)


def test_miss_mix_parts_are_valid_and_mostly_carry_a_miss_pattern(miss_parts):
    from OCP.BRepCheck import BRepCheck_Analyzer

    for solid, spec in miss_parts:
        assert spec.mix == "real-misses"
        assert BRepCheck_Analyzer(solid.wrapped).IsValid(), spec.name
        assert len(solid.Solids()) == 1 and solid.Volume() > 0, spec.name
        bb = solid.BoundingBox()
        assert max(bb.xlen, bb.ylen, bb.zlen) == pytest.approx(spec.size_mm, rel=1e-3)
    assert sum(_has_miss_pattern(spec) for _, spec in miss_parts) >= 0.6 * MISS_N
    again = make_part(SEED, 5, mix="real-misses")[1]
    assert again == miss_parts[5][1]
    assert [s.name for _, s in miss_parts[:4]] != DEFAULT_MIX_NAMES[:4]


def test_every_miss_kind_is_reachable(miss_parts):
    want = set(MISS_BASE_KINDS) | set(MISS_FEATURE_KINDS)
    seen: set[str] = set()
    for i in range(120):  # the rarest kind comes in about 1 part of 8
        spec = miss_parts[i][1] if i < MISS_N else make_part(SEED, i, mix="real-misses")[1]
        seen |= {spec.base, *spec.features}
        if want <= seen:
            break
    assert want <= seen, sorted(want - seen)


def test_miss_mix_parts_write_and_read_back_in_abc_layout(tmp_path, miss_parts):
    from converters.abc import load as abc
    from converters.abc.write import model_hash, write_abc_model

    picked = [i for i, (_, s) in enumerate(miss_parts) if s.base in MISS_BASE_KINDS][:4]
    assert picked
    for i in picked:
        m = write_abc_model(miss_parts[i][0].wrapped, tmp_path, i, model_hash(SEED, i))
        assert m.n_sharp > 0, miss_parts[i][1].name
    found = abc.find_abc_models(tmp_path)
    assert [f.model_id for f in found] == [f"{i:08d}" for i in picked]
    for f in found:
        feats = abc.load_features(f.files["features"])
        verts, faces = abc.load_obj(f.files["trimesh"])
        abc.check_indices(feats, len(verts), f.files["trimesh"], n_faces=len(faces))
        assert f.files["step"].read_bytes().startswith(b"ISO-10303-21")


# ----------------------------------------------------------------------------- ABC layout


def _yaml_load(path):
    import yaml

    with open(path, encoding="utf-8") as fh:
        return yaml.load(fh, Loader=yaml.CSafeLoader)


def _obj_vertices(path) -> np.ndarray:
    rows = [ln.split()[1:4] for ln in open(path, encoding="utf-8") if ln.startswith("v ")]
    return np.array(rows, dtype=np.float64)


def _obj_faces(path) -> np.ndarray:
    rows = [
        [int(t.split("/")[0]) for t in ln.split()[1:4]]
        for ln in open(path, encoding="utf-8")
        if ln.startswith("f ")
    ]
    return np.array(rows, dtype=np.int64)


@pytest.fixture(scope="module")
def corpus(tmp_path_factory, parts):
    from converters.abc.write import model_hash, write_abc_model

    out = tmp_path_factory.mktemp("corpus")
    models = [
        write_abc_model(solid.wrapped, out, i, model_hash(SEED, i))
        for i, (solid, _spec) in enumerate(parts)
    ]
    return out, models


def test_layout_names_like_abc(corpus):
    import re

    out, models = corpus
    for m in models:
        folder = out / f"{m.model_id:08d}"
        names = sorted(p.name for p in folder.iterdir())
        assert len(names) == 3, names  # no temp files left behind
        for kind, ext in (("features", "yml"), ("step", "step"), ("trimesh", "obj")):
            pat = rf"{m.model_id:08d}_[0-9a-f]{{24}}_{kind}_000\.{ext}"
            assert any(re.fullmatch(pat, n) for n in names), (pat, names)
        assert m.paths["step"].read_bytes().startswith(b"ISO-10303-21")


def _curve_points(c: dict, t: np.ndarray) -> np.ndarray:
    """Evaluate a features-YAML curve at its own parameters t (K,) -> (K, 3)."""
    from scipy.interpolate import BSpline as SciBSpline

    if c["type"] == "Line":
        return np.array(c["location"]) + t[:, None] * np.array(c["direction"])
    if c["type"] in ("Circle", "Ellipse"):
        rx = c.get("radius", c.get("maj_radius"))
        ry = c.get("radius", c.get("min_radius"))
        if c["type"] == "Ellipse":
            rx, ry = c["maj_radius"], c["min_radius"]
        loc = np.array(c["location"])
        return (
            loc
            + rx * np.cos(t)[:, None] * np.array(c["x_axis"])
            + ry * np.sin(t)[:, None] * np.array(c["y_axis"])
        )
    if c["type"] == "BSpline":
        poles = np.array(c["poles"])
        w = np.array(c["weights"]) if c["rational"] else np.ones(len(poles))
        hom = np.hstack([poles * w[:, None], w[:, None]])
        v = SciBSpline(np.array(c["knots"]), hom, c["degree"])(t)
        return v[:, :3] / v[:, 3:]
    raise AssertionError(f"no evaluator for {c['type']}")


def _read_model(m):
    """(features YAML dict, OBJ vertices (V, 3), bounding-box diagonal) of a written model."""
    feats = _yaml_load(m.paths["features"])
    verts = _obj_vertices(m.paths["trimesh"])
    return feats, verts, np.linalg.norm(verts.max(0) - verts.min(0))


def test_vert_indices_lie_on_their_curves(corpus):
    out, models = corpus
    checked = 0
    for m in models:
        feats, verts, size = _read_model(m)
        faces = _obj_faces(m.paths["trimesh"])
        assert faces.min() >= 1 and faces.max() <= len(verts)
        for c in feats["curves"]:
            idx = np.array(c["vert_indices"])
            assert len(idx) >= 2 and idx.min() >= 0 and idx.max() < len(verts)
            if c["type"] == "Other":
                continue
            pts = _curve_points(c, np.array(c["vert_parameters"]))
            err = np.linalg.norm(pts - verts[idx], axis=1).max()
            assert err < 1e-6 * size, (m.model_id, c["type"], err)
            checked += 1
        for s in feats["surfaces"]:
            fi = np.array(s["face_indices"])
            assert len(fi) and fi.max() < len(faces)
            assert set(faces[fi].ravel() - 1) <= set(s["vert_indices"])
    assert checked > 100


def _match_step_edge(curve_pts, step_samples, tol):
    """Index of the STEP edge whose samples pass within tol of all curve points."""
    from scipy.spatial import cKDTree

    hits = []
    for k, (samples, ends) in enumerate(step_samples):
        d_ends = min(
            np.linalg.norm(ends - curve_pts[[0, -1]], axis=1).max(),
            np.linalg.norm(ends - curve_pts[[-1, 0]], axis=1).max(),
        )
        if d_ends > tol:
            continue
        if cKDTree(samples).query(curve_pts)[0].max() < tol:
            hits.append(k)
    return hits


def test_yaml_sharp_flags_agree_with_step_edges(corpus):
    from converters.step.read import step_edges

    out, models = corpus
    n_sharp = 0
    for m in models:
        feats, verts, size = _read_model(m)
        edges = step_edges(m.paths["step"])  # read back from the written file
        assert len(edges) == len(feats["curves"]), m.model_id
        samples = []
        for e in edges:
            n = int(min(20000, max(50, e.curve.length() / (5e-4 * size))))
            t = np.linspace(e.curve.t0, e.curve.t1, n)
            p = e.curve.evaluate(t)
            samples.append((p, p[[0, -1]]))
        used = set()
        for c in feats["curves"]:
            pts = verts[np.array(c["vert_indices"])]
            hits = [
                k
                for k in _match_step_edge(pts, samples, 2e-3 * size)
                if k not in used and edges[k].kind == c["type"]
            ]
            assert hits, (m.model_id, c["type"], "no STEP edge at this curve")
            k = hits[0]
            used.add(k)
            assert edges[k].sharp == c["sharp"], (m.model_id, c["type"], edges[k].dihedral_deg)
            n_sharp += c["sharp"]
        assert len(used) == len(edges)
    assert n_sharp > 50


def test_fillet_tangent_edges_are_not_sharp(tmp_path):
    import cadquery as cq

    from converters.abc.write import write_abc_model

    solid = cq.Workplane("XY").box(40, 30, 20).edges("|Z").fillet(5).val()
    m = write_abc_model(solid.wrapped, tmp_path, 1, "0" * 24)
    feats = _yaml_load(m.paths["features"])
    lines = [c for c in feats["curves"] if c["type"] == "Line"]
    circles = [c for c in feats["curves"] if c["type"] == "Circle"]
    # 4 fillets: 8 tangent vertical lines (smooth), 8 arcs + 8 box lines (sharp).
    assert len(lines) == 16 and len(circles) == 8
    vertical = [c for c in lines if abs(c["direction"][2]) > 0.99]
    assert len(vertical) == 8 and not any(c["sharp"] for c in vertical)
    assert all(c["sharp"] for c in circles)
    assert sum(c["sharp"] for c in lines) == 8
    assert {s["type"] for s in feats["surfaces"]} == {"Plane", "Cylinder"}


def test_written_files_are_deterministic(tmp_path):
    import hashlib

    from converters.abc.write import model_hash, write_abc_model

    digests = []
    for run in ("a", "b"):
        solid, _ = make_part(SEED, 5)
        m = write_abc_model(solid.wrapped, tmp_path / run, 5, model_hash(SEED, 5))
        digests.append(
            [hashlib.sha256(m.paths[k].read_bytes()).hexdigest() for k in ("features", "trimesh")]
        )
    assert digests[0] == digests[1]
    assert model_hash(SEED, 5) == model_hash(SEED, 5) != model_hash(SEED, 6)


def test_corpus_reads_with_converters_abc(corpus):
    from converters.abc import load as abc

    out, models = corpus
    found = abc.find_abc_models(out)
    assert [f.model_id for f in found] == [f"{m.model_id:08d}" for m in models]
    n_values = 0
    for f, m in zip(found, models, strict=True):
        assert set(f.files) == {"step", "features", "trimesh"}
        feats = abc.load_features(f.files["features"])
        verts, faces = abc.load_obj(f.files["trimesh"])
        assert len(verts) == m.n_vertices and len(faces) == m.n_faces
        abc.check_indices(feats, len(verts), f.files["trimesh"], n_faces=len(faces))
        assert feats.index_base == 0
        assert sum(c.sharp for c in feats.curves) == m.n_sharp
        size = np.linalg.norm(verts.max(0) - verts.min(0))
        for c in feats.curves:
            value = c.to_curve()
            if c.type == "Other":
                continue
            assert value is not None, (m.model_id, c.type)
            t = abc.curve_value_parameters(c, value)
            err = np.linalg.norm(value.evaluate(t) - verts[c.vert_indices], axis=1).max()
            assert err < 1e-6 * size, (m.model_id, c.type, err)
            n_values += 1
    assert n_values > 100


# ----------------------------------------------------------------------------- CLI


def _cli(*args):
    import subprocess
    import sys

    return subprocess.run(
        [sys.executable, "-m", "nerve_cad", "synth", *args],
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_cli_builds_resumes_and_reports_json(tmp_path):
    import json

    from converters.abc.load import find_abc_models

    out = tmp_path / "corpus"
    r = _cli("-n", "2", "-o", str(out), "--seed", "3", "--workers", "2", "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["written"] == 2 and s["skipped"] == 0 and s["failed"] == []
    assert sum(s["sharp_count_bins"].values()) == 2
    assert sum(s["sharp_curve_types"].values()) > 0
    assert len(find_abc_models(out)) == 2
    manifest = (out / "synth_manifest.jsonl").read_text().splitlines()
    assert [json.loads(x)["index"] for x in manifest] == [0, 1]
    # Resume: the 2 existing parts are skipped, their counts still reported.
    r2 = _cli("-n", "3", "-o", str(out), "--seed", "3", "--json")
    assert r2.returncode == 0, r2.stderr
    s2 = json.loads(r2.stdout)
    assert s2["written"] == 1 and s2["skipped"] == 2
    for k, v in s["sharp_curve_types"].items():
        assert s2["sharp_curve_types"][k] >= v
    # Text mode prints both histograms.
    r3 = _cli("-n", "3", "-o", str(out), "--seed", "3")
    assert r3.returncode == 0 and "sharp curves by type" in r3.stdout
    assert "parts by sharp-curve count" in r3.stdout


def test_cli_bad_input_is_one_line_exit_2(tmp_path):
    f = tmp_path / "file.txt"
    f.write_text("x")
    r = _cli("-n", "2", "-o", str(f))
    assert r.returncode == 2 and "not a folder" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = _cli("-n", "0", "-o", str(tmp_path / "c"))
    assert r.returncode == 2 and "-n" in r.stderr


def test_cli_mix_flag(tmp_path):
    import json

    out = tmp_path / "miss"
    # no time limit: a try that times out on a loaded machine is redrawn as another part
    r = _cli("-n", "2", "-o", str(out), "--seed", "3", "--mix", "real-misses", "--json",
             "--part-timeout", "0")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["mix"] == "real-misses" and s["written"] == 2 and s["failed"] == []
    lines = [json.loads(x) for x in (out / "synth_manifest.jsonl").read_text().splitlines()]
    assert [x["mix"] for x in lines] == ["real-misses"] * 2
    names = [make_part(3, i, mix="real-misses")[1].name for i in range(2)]
    assert [x["name"] for x in lines] == names
    r = _cli("-n", "2", "-o", str(out), "--seed", "3")  # the folder holds another mix
    assert r.returncode == 2 and "mix 'real-misses'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = _cli("-n", "2", "-o", str(tmp_path / "c"), "--mix", "bogus")
    assert r.returncode == 2 and "invalid choice: 'bogus'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "c").exists()


# ----------------------------------------------------------------------------- time limit


def _sleepy_try(seed, index, out, attempt, mix="default"):
    """A try that never ends in time for index 1 attempt 0 and for every try of index 2."""
    import time

    if (index == 1 and attempt == 0) or index == 2:
        time.sleep(60)
    return {
        "index": index,
        "id": f"{index:08d}",
        "hash": "0" * 24,
        "name": f"fake-{index}-{attempt}",
        "attempt": attempt,
        "status": "written",
        "curve_types": {"Line": 1},
        "sharp_types": {"Line": 1},
        "error": None,
    }


def _raising_try(seed, index, out, attempt, mix="default"):
    if attempt < 2:
        raise ValueError(f"draw {attempt} refused")
    return _sleepy_try(seed, 0, out, attempt, mix)


def test_part_timeout_kills_and_redraws_from_next_attempt(tmp_path):
    import json
    import multiprocessing as mp
    import time

    from converters.synth_corpus import MANIFEST_NAME, MAX_TIMEOUTS, build_corpus

    seen = []
    t0 = time.monotonic()
    recs = build_corpus(
        SEED, 3, tmp_path, workers=2, part_timeout=1.0, build=_sleepy_try, on_record=seen.append
    )
    elapsed = time.monotonic() - t0
    assert elapsed < 20, elapsed  # 4 timeouts of 1 s on 2 workers, not 60 s sleeps
    assert [r["index"] for r in recs] == [0, 1, 2]
    assert sorted(r["index"] for r in seen) == [0, 1, 2]
    assert recs[0]["status"] == "written" and recs[0]["timed_out"] == [] and recs[0]["tries"] == 1
    assert recs[1]["status"] == "written" and recs[1]["attempt"] == 1
    assert recs[1]["timed_out"] == [0] and recs[1]["tries"] == 2
    assert recs[2]["status"] == "failed"
    assert recs[2]["timed_out"] == list(range(MAX_TIMEOUTS))
    assert "timed out" in recs[2]["error"]
    lines = [json.loads(x) for x in (tmp_path / MANIFEST_NAME).read_text().splitlines()]
    assert lines == recs
    assert mp.active_children() == []  # killed workers reaped, the rest stopped


def test_failed_tries_redraw_and_are_counted(tmp_path):
    from converters.synth_corpus import build_corpus

    (rec,) = build_corpus(SEED, 1, tmp_path, workers=1, part_timeout=5.0, build=_raising_try)
    assert rec["status"] == "written" and rec["attempt"] == 2 and rec["tries"] == 3
    assert rec["timed_out"] == []


def _killed_run(out, ready):
    import os

    from converters.synth_corpus import build_corpus

    os.setsid()  # one process group: the test ends it and its workers together
    ready.set()
    build_corpus(SEED, 3, out, workers=1, part_timeout=0, build=_sleepy_try)


def test_killed_run_keeps_manifest_lines(tmp_path):
    import json
    import multiprocessing as mp
    import os
    import signal
    import time

    from converters.synth_corpus import MANIFEST_NAME

    ctx = mp.get_context("fork")
    ready = ctx.Event()
    proc = ctx.Process(target=_killed_run, args=(tmp_path, ready))
    proc.start()
    try:
        assert ready.wait(30)
        manifest = tmp_path / MANIFEST_NAME
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:  # part 0 done, part 1 sleeps (no time limit)
            if manifest.is_file() and manifest.read_text().count("\n") >= 1:
                break
            time.sleep(0.1)
        time.sleep(0.5)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.join(10)
    lines = [json.loads(x) for x in manifest.read_text().splitlines()]
    assert [r["index"] for r in lines] == [0]
    assert lines[0]["status"] == "written" and lines[0]["name"] == "fake-0-0"


def _real_try_slow_first(seed, index, out, attempt, mix="default"):
    import time

    from converters.synth_corpus import build_try

    if attempt == 0:
        time.sleep(60)
    return build_try(seed, index, out, attempt, mix)


def test_timed_out_real_part_is_the_next_draw(tmp_path):
    from converters.abc.load import find_abc_models
    from converters.synth_corpus import build_corpus

    (rec,) = build_corpus(
        SEED, 1, tmp_path, workers=1, part_timeout=15.0, build=_real_try_slow_first
    )
    assert rec["status"] == "written" and rec["timed_out"] == [0], rec["error"]
    _, spec = make_part(SEED, 0, first_attempt=1)
    assert rec["attempt"] == spec.attempt and rec["name"] == spec.name
    (found,) = find_abc_models(tmp_path)
    assert found.model_id == "00000000"
    assert sorted(p.name for p in (tmp_path / "00000000").iterdir()) == sorted(
        p.name for p in found.files.values()
    )  # nothing left of the killed try

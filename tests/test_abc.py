"""converters/abc/load.py and its parts on the shared ABC files: features YAML, OBJ, names, quirks.

Expected figures come from the files themselves, counted here by code independent of the
loader (regular expressions over the raw text, the stats files, ``v `` line counts).
"""

from __future__ import annotations

import re
from collections import Counter
from functools import cache
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import ABC_DIR

from converters.abc import load as abc
from converters.abc.curves import _trim_bspline
from nerve_cad.errors import NerveInputError
from nerve_cad.values.curves import BSpline, Circle, Ellipse, Line

if ABC_DIR is None:  # pragma: no cover - conftest's abc_dir fixture fails the same way
    pytest.fail("shared ABC samples not found: set NERVE_CAD_ABC_DIR", allow_module_level=True)

FEATURE_FILES = sorted(ABC_DIR.glob("*/*_features_*.yml")) + sorted(
    ABC_DIR.glob("_variants/*/*_features_*.yml")
)
WEB_50 = next(p for p in FEATURE_FILES if "_variants" in p.parts)
CHUNK_50 = next(p for p in FEATURE_FILES if p.parent.name == "00000050")
WITH_OBJ = [
    p
    for p in FEATURE_FILES
    if p.parent.name != "_variants" and list(p.parent.glob("*_trimesh_*.obj"))
]

# Analytic curves hit their mesh vertices to float precision. Some high-degree B-splines
# approximating arcs (00000058, 00000655) list the exact arc's parameters and miss their
# vertices by up to ~1e-4 of the diagonal, so allow more there (relative to the bbox diagonal).
ANALYTIC_REL_TOL = 1e-6
BSPLINE_REL_TOL = 1e-3
# B-spline ends (clamped: the end poles) do hit their end vertices: measured <= 1.4e-6 of the
# diagonal on the shared models (00000026), so a miss of a knot span would show.
BSPLINE_END_REL_TOL = 1e-5


def _id(p: Path) -> str:
    return ("web-" if "_variants" in p.parts else "") + p.name[:8]


@cache
def loaded(path: Path) -> abc.Features:
    return abc.load_features(path)


@cache
def obj(path: Path):
    o = next(path.parent.glob("*_trimesh_*.obj"))
    v, f = abc.load_obj(o)
    return o, v, f


@cache
def raw_records(path: Path) -> dict[str, list[dict]]:
    """Each top-level record's type, sharp flag and vert_indices, by regex over the text."""
    text = path.read_text()
    head, _, tail = text.partition("\nsurfaces:")
    out = {}
    for section, body in (("curves", head), ("surfaces", tail)):
        recs = []
        for chunk in re.split(r"^- ", body, flags=re.M)[1:]:
            chunk = "  " + chunk  # the first key sat after "- "
            t = re.search(r"^  type: (\w+)\s*$", chunk, flags=re.M)
            s = re.search(r"^  sharp: (true|false)\s*$", chunk, flags=re.M)
            vi = re.search(r"^  vert_indices: \[([^\]]*)\]", chunk, flags=re.M)
            idx = [int(x) for x in vi.group(1).replace("\n", " ").split(",") if x.strip()]
            recs.append({"type": t.group(1), "sharp": s and s.group(1) == "true", "vi": idx})
        out[section] = recs
    return out


# --------------------------------------------------------------------------- counts


@pytest.mark.parametrize("path", FEATURE_FILES, ids=_id)
def test_counts_match_raw_text(path):
    f = loaded(path)
    raw = raw_records(path)
    s = abc.summarize_features(f)
    assert set(s) == {"kind", "curves", "sharp", "surfaces"} and s["kind"] == "abc-features"
    assert s["curves"] == dict(Counter(r["type"] for r in raw["curves"]))
    assert s["surfaces"] == dict(Counter(r["type"] for r in raw["surfaces"]))
    sharp = Counter(r["type"] for r in raw["curves"] if r["sharp"])
    assert s["sharp"] == {t: sharp.get(t, 0) for t in s["curves"]}
    assert [c.type for c in f.curves] == [r["type"] for r in raw["curves"]]


@pytest.mark.parametrize("model", ["00000050", "00009999"])
def test_counts_match_stats_file(model):
    stats_path = next((ABC_DIR / model).glob("*_stats_*.yml"))
    stats = yaml.load(stats_path.read_text(), Loader=yaml.CSafeLoader)
    f = loaded(next((ABC_DIR / model).glob("*_features_*.yml")))
    s = abc.summarize_features(f)
    assert len(f.curves) == stats["#edges"]
    assert sum(s["sharp"].values()) == stats["#sharp"]
    assert s["curves"] == dict(Counter(stats["curves"]))
    assert s["surfaces"] == dict(Counter(stats["surfs"]))
    assert [c.type for c in f.curves] == stats["curves"]
    assert f.max_vertex_index() == stats["#verts"] - 1


@pytest.mark.parametrize("path", FEATURE_FILES, ids=_id)
def test_record_types_and_dtypes(path):
    f = loaded(path)
    for c in f.curves:
        assert isinstance(c, abc.FeatureCurve)
        assert c.vert_indices.dtype == np.int64 and c.vert_parameters.dtype == np.float64
        assert c.vert_indices.shape == c.vert_parameters.shape == c.parameters.shape
        assert np.all(c.vert_indices >= 0)
        expected = {
            "Line": abc.AbcLine,
            "Circle": abc.AbcCircle,
            "Ellipse": abc.AbcEllipse,
            "BSpline": abc.AbcBSplineCurve,
        }.get(c.type, abc.AbcOtherCurve)
        assert type(c) is expected
    for s in f.surfaces:
        assert s.vert_indices.dtype == np.int64 and s.face_indices.dtype == np.int64
        assert s.vert_parameters.shape == (len(s.vert_indices), 2)
        assert np.all(s.vert_indices >= 0) and np.all(s.face_indices >= 0)
    with pytest.raises(AttributeError):
        f.curves[0].sharp = not f.curves[0].sharp  # frozen


def test_optional_fields_sphere_and_other():
    spheres = [s for p in FEATURE_FILES for s in loaded(p).surfaces if s.type == "Sphere"]
    assert spheres, "no Sphere surface in the shared files"
    for s in spheres:
        assert isinstance(s, abc.AbcSphere)
        assert s.z_axis is None and s.radius > 0 and s.location.shape == (3,)
    path_206 = next((ABC_DIR / "00000206").glob("*_features_*.yml"))
    others = [s for s in loaded(path_206).surfaces if s.type == "Other"]
    assert others
    for s in others:
        assert isinstance(s, abc.AbcOtherSurface) and len(s.vert_indices) > 0
    tori = [s for p in FEATURE_FILES for s in loaded(p).surfaces if s.type == "Torus"]
    assert tori and all(t.max_radius > 0 and t.min_radius > 0 for t in tori)
    bs = [s for p in FEATURE_FILES for s in loaded(p).surfaces if s.type == "BSpline"]
    assert bs
    for s in bs:
        nu, nv = s.poles.shape[:2]
        assert len(s.u_knots) == nu + s.u_degree + 1 and len(s.v_knots) == nv + s.v_degree + 1


def test_ellipses_read_major_minor_radii():
    ellipses = [c for p in FEATURE_FILES for c in loaded(p).curves if c.type == "Ellipse"]
    assert {
        p.name[:8] for p in FEATURE_FILES if any(c.type == "Ellipse" for c in loaded(p).curves)
    } >= {"00000206", "00001744", "00002300", "00000026"}
    for c in ellipses:
        assert c.x_radius >= c.y_radius > 0
        assert np.allclose(c.center, 0.5 * (c.focus1 + c.focus2))
        ecc = np.linalg.norm(c.focus1 - c.focus2) / 2
        assert ecc == pytest.approx(np.sqrt(c.x_radius**2 - c.y_radius**2), rel=1e-6, abs=1e-9)


# --------------------------------------------------------------------------- quirks


def test_web_copy_is_one_based_and_normalised():
    web, chunk = loaded(WEB_50), loaded(CHUNK_50)
    assert web.index_base == 1 and chunk.index_base == 0
    raw_web, raw_chunk = raw_records(WEB_50), raw_records(CHUNK_50)
    assert min(min(r["vi"]) for r in raw_web["surfaces"]) == 1
    assert min(min(r["vi"]) for r in raw_chunk["surfaces"]) == 0
    for a, b, r in zip(web.curves, chunk.curves, raw_web["curves"], strict=True):
        assert np.array_equal(a.vert_indices, b.vert_indices)
        assert np.array_equal(a.vert_indices, np.asarray(r["vi"]) - 1)
        assert np.array_equal(a.vert_parameters, b.vert_parameters)
    for a, b in zip(web.surfaces, chunk.surfaces, strict=True):
        assert np.array_equal(a.vert_indices, b.vert_indices)
        assert np.array_equal(a.face_indices, b.face_indices)  # faces 0-based in both


def test_index_base_override_and_rule(tmp_path):
    web = abc.load_features(WEB_50, index_base=0)
    assert web.index_base == 0
    assert web.curves[0].vert_indices[0] == loaded(WEB_50).curves[0].vert_indices[0] + 1
    assert abc.detect_index_base([{"vert_indices": [1, 2]}], [{"vert_indices": [3, 1]}]) == 1
    assert abc.detect_index_base([{"vert_indices": [1, 2]}], [{"vert_indices": [0, 3]}]) == 0
    assert abc.detect_index_base([{"vert_indices": [-1, 2]}], [{"vert_indices": [1]}]) == 1
    assert abc.detect_index_base([], []) == 0


def test_minus_one_indices_removed_00000002():
    path = next((ABC_DIR / "00000002").glob("*_features_*.yml"))
    f, raw = loaded(path), raw_records(path)
    n_raw = sum(r["vi"].count(-1) for sec in raw.values() for r in sec)
    assert n_raw > 0 and f.n_invalid == n_raw
    for c, r in zip(f.curves, raw["curves"], strict=True):
        assert c.n_invalid == r["vi"].count(-1)
        assert list(c.vert_indices) == [i for i in r["vi"] if i != -1]
    # a curve whose last index is -1 keeps the file's last parameter as its range end
    hit = [c for c in f.curves if c.n_invalid and c.type == "Circle"]
    assert hit
    for c in hit:
        value = c.to_curve()
        assert (value.t0, value.t1) == pytest.approx(c.t_range) or value.is_full


def test_circle_interior_parameters_scaled():
    circles = [
        c
        for p in FEATURE_FILES
        for c in loaded(p).curves
        if c.type in ("Circle", "Ellipse") and len(c.vert_parameters) > 2
    ]
    assert circles
    n_scaled = 0
    for c in circles:
        lo, hi = min(c.t_range), max(c.t_range)
        inner_raw = c.vert_parameters[1:-1] if c.n_invalid == 0 else None
        if c.interior_scaled:
            n_scaled += 1
            p = c.parameters
            assert np.all((p >= lo - 1e-6) & (p <= hi + 1e-6))
            if inner_raw is not None:
                assert np.allclose(inner_raw, 1000 * p[1:-1])
        value = c.to_curve()
        if c.closed_loop:
            assert value.is_full
        else:
            assert (value.t0, value.t1) == pytest.approx(c.t_range)
    assert n_scaled > 0.9 * len(circles)


def test_closed_circle_repeats_first_index_and_is_full():
    full = [
        c for p in FEATURE_FILES for c in loaded(p).curves if c.type == "Circle" and c.closed_loop
    ]
    assert full
    for c in full:
        assert c.vert_indices[0] == c.vert_indices[-1]
        v = c.to_curve()
        assert isinstance(v, Circle) and v.is_full


@pytest.mark.parametrize("path", FEATURE_FILES, ids=_id)
def test_every_curve_converts(path):
    for c in loaded(path).curves:
        v = c.to_curve()
        if c.type == "Other":
            assert v is None
            continue
        assert (
            type(v)
            is {"Line": Line, "Circle": Circle, "Ellipse": Ellipse, "BSpline": BSpline}[c.type]
        )
        if isinstance(v, BSpline):
            lo, hi = sorted(c.t_range)
            assert v.t0 == pytest.approx(max(lo, c.knots[c.degree]), abs=1e-12)
            assert v.t1 == pytest.approx(min(hi, c.knots[-c.degree - 1]), abs=1e-12)
            v = c.to_curve(trim=False)
            assert np.array_equal(v.knots, c.knots) and np.array_equal(v.control_points, c.poles)
            assert v.rational == bool(c.rational and not np.allclose(c.weights, c.weights[0]))


def test_bspline_trim_keeps_points():
    trimmed = 0
    for p in FEATURE_FILES:
        for c in loaded(p).curves:
            if c.type != "BSpline":
                continue
            whole, part = c.to_curve(trim=False), c.to_curve()
            if (part.t0, part.t1) == (whole.t0, whole.t1):
                continue
            trimmed += 1
            assert whole.t0 <= part.t0 < part.t1 <= whole.t1
            assert part.length() < whole.length()
            t = np.linspace(part.t0, part.t1, 101)
            scale = np.ptp(whole.control_points, axis=0).max()
            assert np.abs(part.evaluate(t) - whole.evaluate(t)).max() <= 1e-9 * scale
    assert trimmed >= 2  # 00000002's closed spline is listed as two half curves
    # rational, unclamped knots, cuts inside spans and on an existing double knot
    rng = np.random.default_rng(7)
    knots = np.array([-0.3, -0.2, -0.1, 0.0, 0.2, 0.5, 0.5, 1.0, 1.1, 1.2, 1.3])
    b = BSpline(knots, rng.normal(size=(7, 3)), 3, rng.uniform(0.5, 2.0, 7))
    for lo, hi in [(0.1, 0.5), (0.2, 0.9), (0.0, 0.5), (0.05, 0.06)]:
        part = _trim_bspline(b, lo, hi)
        t = np.linspace(lo, hi, 33)
        assert (part.t0, part.t1) == (lo, hi) and part.rational
        assert np.abs(part.evaluate(t) - b.evaluate(t)).max() < 1e-12


# --------------------------------------------------------------------------- OBJ


@pytest.mark.parametrize("path", WITH_OBJ, ids=_id)
def test_obj_counts_match_v_lines(path):
    o, v, f = obj(path)
    text = o.read_text()
    assert v.shape == (len(re.findall(r"^v ", text, flags=re.M)), 3)
    assert f.shape == (len(re.findall(r"^f ", text, flags=re.M)), 3)
    assert v.dtype == np.float64 and f.dtype == np.int64
    first = re.search(r"^v (\S+) (\S+) (\S+)", text, flags=re.M)
    assert np.allclose(v[0], [float(x) for x in first.groups()])  # file order kept
    m = re.search(r"^f (\d+)//\d+ (\d+)//\d+ (\d+)//\d+", text, flags=re.M)
    assert list(f[0]) == [int(x) - 1 for x in m.groups()]


@pytest.mark.parametrize("path", WITH_OBJ, ids=_id)
def test_curve_values_lie_on_obj_vertices(path):
    f = loaded(path)
    _, v, _ = obj(path)
    diag = float(np.linalg.norm(v.max(0) - v.min(0)))
    checked = 0
    for c in f.curves:
        value = c.to_curve()
        if value is None:
            continue
        ok = c.vert_indices < len(v)
        t = abc.curve_value_parameters(c, value)[ok]
        err = np.linalg.norm(value.evaluate(t) - v[c.vert_indices[ok]], axis=1).max() / diag
        tol = BSPLINE_REL_TOL if isinstance(value, BSpline) else ANALYTIC_REL_TOL
        assert err <= tol, f"curve {c.index} ({c.type}) off its vertices by {err:.2e} diag"
        if ok[0] and ok[-1]:
            # the ground-truth polyline (sampled, ends included) ends on the end vertices
            line = value.sample(max(value.length(), 1e-9) / 16)
            ends = np.array([line[0], line[-1]])
            end_tol = BSPLINE_END_REL_TOL if isinstance(value, BSpline) else tol
            gap = np.linalg.norm(ends - v[c.vert_indices[[0, -1]]], axis=1).max() / diag
            assert gap <= end_tol, f"curve {c.index} ({c.type}) ends {gap:.2e} diag off"
        checked += 1
    assert checked == sum(c.type != "Other" for c in f.curves)


def test_dataset_gt_bsplines_trimmed_and_end_on_obj_vertices():
    """build-dataset's ABC path (converters.cad_model) gives trimmed B-splines ending on the OBJ.

    00000026 has 341 sharp B-splines, some with end parameters inside their knots.
    """
    from converters.cad_model import find_sources, load_model

    path = next(p for p in WITH_OBJ if p.parent.name == "00000026")
    (source,) = find_sources([path.parent])
    assert source.kind == "abc"
    curves, vertices, _ = load_model(source)
    sharp = [c for c in loaded(path).curves if c.sharp and c.type != "Other"]
    assert len(curves) == len(sharp)
    diag = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    n_trimmed = 0
    for c, value in zip(sharp, curves, strict=True):
        if c.type != "BSpline":
            continue
        whole = c.to_curve(trim=False)
        assert (value.t0, value.t1) == (c.to_curve().t0, c.to_curve().t1)
        n_trimmed += (value.t0, value.t1) != (whole.t0, whole.t1)
        line = value.sample(max(value.length(), 1e-9) / 16)
        ends = vertices[c.vert_indices[[0, -1]]]
        assert np.linalg.norm(line[[0, -1]] - ends, axis=1).max() <= BSPLINE_END_REL_TOL * diag
    assert n_trimmed >= 1


@pytest.mark.parametrize("path", WITH_OBJ, ids=_id)
def test_check_indices_matches_raw_maximum(path):
    f = loaded(path)
    o, v, faces = obj(path)
    raw = raw_records(path)
    raw_max = max(max(r["vi"]) for sec in raw.values() for r in sec)
    raw_curve_max = max((max(r["vi"]) for r in raw["curves"] if r["vi"]), default=-1)
    if raw_max >= len(v):  # 00000026 and 00002300: surfaces name vertices the OBJ lacks
        with pytest.raises(NerveInputError) as e:
            abc.check_indices(f, len(v), o)
        assert str(path) in str(e.value) and str(o) in str(e.value)
    else:
        abc.check_indices(f, len(v), o, n_faces=len(faces))
    if raw_curve_max < len(v):
        abc.check_indices(f, len(v), o, scope="curves")


def test_check_indices_wrong_mesh():
    f = loaded(CHUNK_50)
    o, v, _ = obj(next((ABC_DIR / "00004494").glob("*_features_*.yml")))
    assert f.max_vertex_index() >= len(v)
    with pytest.raises(NerveInputError) as e:
        abc.check_indices(f, len(v), o)
    msg = str(e.value)
    assert str(CHUNK_50) in msg and str(o) in msg and str(len(v)) in msg


# --------------------------------------------------------------------------- names


def test_parse_abc_name():
    n = abc.parse_abc_name("x/00000026_ad34a3f60c4a4caa99646600_features_006.yml")
    assert n == abc.AbcName("00000026", "ad34a3f60c4a4caa99646600", "features", "006")
    assert abc.parse_abc_name("00000026_ad34a3f60c4a4caa99646600_trimesh_006.obj").kind == (
        "trimesh"
    )
    for bad in [
        "00000026_ad34a3f60c4a4caa99646600_features_006.obj",  # wrong extension
        "0000026_ad34a3f60c4a4caa99646600_step_000.step",  # 7-digit id
        "00000026_ad34a3f60c4a4caa9964660_step_000.step",  # 23 hex
        "00000026_ad34a3f60c4a4caa99646600_step_00.step",  # 2-digit index
        "00000026_ad34a3f60c4a4caa99646600_mesh_000.obj",  # unknown kind
        "README.md",
    ]:
        assert abc.parse_abc_name(bad) is None, bad


def test_find_abc_models_on_shared_folder():
    models = abc.find_abc_models(ABC_DIR)
    by_id = {m.model_id: m for m in models}
    dirs = sorted(p.name for p in ABC_DIR.iterdir() if p.is_dir() and p.name.isdigit())
    assert sorted(by_id) == dirs and len(models) == len(dirs)
    for m in models:
        on_disk = {
            abc.parse_abc_name(p).kind: p
            for p in (ABC_DIR / m.model_id).iterdir()
            if abc.parse_abc_name(p)
        }
        assert m.files == on_disk
    assert set(by_id["00000050"].files) == {
        "step",
        "features",
        "stats",
        "metadata",
        "featurescript",
    }
    assert by_id["00000050"].duplicates == (WEB_50,)
    assert by_id["00000026"].index == "006"


def test_find_abc_models_nested_and_mixed(tmp_path):
    h = "0123456789abcdef01234567"
    (tmp_path / "feat" / "a").mkdir(parents=True)
    (tmp_path / "obj").mkdir()
    (tmp_path / "feat" / "a" / f"00000001_{h}_features_017.yml").write_text("curves: []\n")
    (tmp_path / "obj" / f"00000001_{h}_trimesh_017.obj").write_text("")
    (tmp_path / f"00000002_{h}_step_000.step").write_text("")
    (tmp_path / f"00000002_{h}_step_000.stp").write_text("")  # not an ABC name
    (tmp_path / "notes.txt").write_text("")
    models = abc.find_abc_models(tmp_path)
    assert [(m.model_id, m.index, sorted(m.files)) for m in models] == [
        ("00000001", "017", ["features", "trimesh"]),
        ("00000002", "000", ["step"]),
    ]
    with pytest.raises(NerveInputError):
        abc.find_abc_models(tmp_path / "missing")


# --------------------------------------------------------------------------- bad inputs


def _bad(path, *words):
    with pytest.raises(NerveInputError) as e:
        abc.load_features(path)
    msg = str(e.value)
    assert msg.startswith(str(path)) and ";" in msg
    for w in words:
        assert w in msg
    return msg


def test_bad_inputs(tmp_path):
    _bad(tmp_path / "missing.yml", "no such file")
    _bad(tmp_path, "folder")
    (tmp_path / "empty.yml").write_bytes(b"")
    _bad(tmp_path / "empty.yml", "empty")
    (tmp_path / "blank.yml").write_bytes(b"  \n\n")
    _bad(tmp_path / "blank.yml", "empty")
    (tmp_path / "garbage.yml").write_bytes(bytes(range(256)) * 8)
    _bad(tmp_path / "garbage.yml", "YAML")
    (tmp_path / "list.yml").write_text("- 1\n- 2\n")
    _bad(tmp_path / "list.yml", "not an ABC features file")
    (tmp_path / "other.yml").write_text("name: part\nversion: 3\n")
    _bad(tmp_path / "other.yml", "not an ABC features file")
    (tmp_path / "bad_curves.yml").write_text("curves: 3\n")
    _bad(tmp_path / "bad_curves.yml", "not a list")
    _bad(next((ABC_DIR / "00000050").glob("*_stats_*.yml")), "stats")
    _bad(next((ABC_DIR / "00000050").glob("*_featurescript_*.yml")), "not an ABC features")
    (tmp_path / "short.yml").write_text(
        "curves:\n- type: Line\n  sharp: true\n  vert_indices: [0, 1]\n  vert_parameters: [0]\n"
    )
    _bad(tmp_path / "short.yml", "curves[0]", "vert_parameters")


def test_load_obj_bad_inputs(tmp_path):
    for p in (tmp_path / "missing.obj", tmp_path):
        with pytest.raises(NerveInputError):
            abc.load_obj(p)
    (tmp_path / "empty.obj").write_text("")
    with pytest.raises(NerveInputError) as e:
        abc.load_obj(tmp_path / "empty.obj")
    assert str(tmp_path / "empty.obj") in str(e.value)


def test_schema_types_without_real_sample(tmp_path):
    """Revolution / Extrusion / missing fields: no shared file has them; the seed's schema."""
    (tmp_path / "f.yml").write_text(
        "curves:\n"
        "- type: Circle\n  sharp: false\n  vert_indices: [0, 1]\n  vert_parameters: [0.0, 1.0]\n"
        "- type: Other\n  sharp: true\n  vert_indices: [1, 2]\n  vert_parameters: [0.0, 1.0]\n"
        "surfaces:\n"
        "- type: Revolution\n  location: [0, 0, 0]\n  z_axis: [0, 0, 1]\n"
        "  curve: {type: Line, location: [1, 0, 0], direction: [0, 0, 1]}\n"
        "  vert_indices: [0, 2]\n  vert_parameters: [[0, 0], [1, 1]]\n  face_indices: [0]\n"
        "- type: Extrusion\n  direction: [0, 0, 1]\n"
        "  vert_indices: [0]\n  vert_parameters: [[0, 0]]\n  face_indices: [0]\n"
        "- type: Cone\n  vert_indices: [0]\n  vert_parameters: [[0, 0]]\n  face_indices: [0]\n"
    )
    f = abc.load_features(tmp_path / "f.yml")
    circle, other = f.curves
    assert circle.radius is None and circle.location is None
    with pytest.raises(NerveInputError, match="radius"):
        circle.to_curve()
    assert other.to_curve() is None and other.sharp
    rev, ext, cone = f.surfaces
    assert isinstance(rev, abc.AbcRevolution) and isinstance(rev.curve, abc.AbcLine)
    assert np.array_equal(rev.curve.direction, [0, 0, 1]) and rev.z_axis[2] == 1
    assert isinstance(ext, abc.AbcExtrusion) and ext.curve is None
    assert isinstance(cone, abc.AbcCone) and cone.apex is None and cone.angle is None
    assert abc.summarize_features(f) == {
        "kind": "abc-features",
        "curves": {"Circle": 1, "Other": 1},
        "sharp": {"Circle": 0, "Other": 1},
        "surfaces": {"Cone": 1, "Extrusion": 1, "Revolution": 1},
    }

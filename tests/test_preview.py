"""PNG previews: image size, curve colours by kind, ground-truth row, atomic writes."""

import matplotlib.image as mpimg
import numpy as np
import pytest

from nerve_cad.errors import NerveInputError
from nerve_cad.evaluation.preview import (
    CURVE_COLORS,
    GRAPH_COLOR,
    GT_COLOR,
    POINT_COLOR,
    curve_kind,
    render_graph_preview,
    render_preview,
)
from nerve_cad.values.curves import BSpline, Circle, Ellipse, Line
from nerve_cad.values.grid import CurveSet, PWLGraph

# Pixels of a kind's colour a drawn curve leaves at least (a 2 px wide polyline, three
# views, each curve tens of pixels long); the legend swatches alone stay far below it.
MIN_PIXELS = 150


def _curves() -> dict[str, object]:
    return {
        "Line": Line([0, 0, 0], [1, 0, 0.5]),
        "Circle": Circle([0.2, 0.5, 0.1], [0, 0, 1], [1, 0, 0], 0.3),
        "Arc": Circle([1, 0.5, 0.5], [0, 1, 0], [1, 0, 0], 0.25, 0.0, np.pi),
        "Ellipse": Ellipse([0.5, 1, 0.3], [1, 1, 1], [1, 0, 0], 0.3, 0.1),
        "BSpline": BSpline(
            np.array([0, 0, 0, 0, 1, 1, 1, 1.0]),
            np.array([[0, 1, 0], [0.3, 1.3, 0.5], [0.7, 0.7, 0.8], [1, 1, 0.2]]),
            3,
        ),
    }


def _points(curves, n_per=800, seed=0) -> np.ndarray:
    """Noisy samples around the curves plus uniform clutter in their box, (N, 3)."""
    rng = np.random.default_rng(seed)
    near = [c.evaluate(rng.uniform(c.t0, c.t1, n_per)) for c in curves]
    near = np.concatenate(near) + rng.normal(0, 0.01, (n_per * len(curves), 3))
    clutter = rng.uniform(near.min(0), near.max(0), (2000, 3))
    return np.concatenate([near, clutter])


def _rgb(hexcolor: str) -> np.ndarray:
    return np.array([int(hexcolor[k : k + 2], 16) for k in (1, 3, 5)], dtype=np.int32)


def _read(path) -> np.ndarray:
    img = mpimg.imread(path)
    assert img.dtype == np.float32 and img.ndim == 3 and img.shape[2] in (3, 4)
    return np.round(img[..., :3] * 255).astype(np.int32)


def _count(img: np.ndarray, hexcolor: str, tol: int = 30) -> int:
    return int((np.abs(img - _rgb(hexcolor)).max(axis=-1) <= tol).sum())


def test_kind_colours_are_distinct():
    cols = [_rgb(c) for c in [*CURVE_COLORS.values(), GRAPH_COLOR, POINT_COLOR]]
    for a in range(len(cols)):
        for b in range(a + 1, len(cols)):
            assert np.abs(cols[a] - cols[b]).max() > 80
    assert [curve_kind(c) for c in _curves().values()] == list(CURVE_COLORS)


def test_every_kind_drawn_in_its_colour(tmp_path):
    curves = _curves()
    cs = CurveSet(tuple(curves.values()), [[0, 0, 0], [1, 1, 0.2]])
    assert set(cs.counts()) == set(CURVE_COLORS)
    out = render_preview(_points(curves.values()), cs, tmp_path / "p.png", title="all kinds")
    assert out == tmp_path / "p.png"
    img = _read(out)
    assert img.shape[:2] == (600, 1800)
    for kind, col in CURVE_COLORS.items():
        assert _count(img, col) > MIN_PIXELS, kind
    assert _count(img, POINT_COLOR, tol=12) > 500  # the cloud is there, in light grey
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.png"]  # no temp left


def test_only_present_kinds_coloured(tmp_path):
    curves = _curves()
    cs = CurveSet((curves["Line"], curves["BSpline"]))
    img = _read(render_preview(_points(cs.curves), cs, tmp_path / "p.png", size=(900, 320)))
    assert img.shape[:2] == (320, 900)
    assert _count(img, CURVE_COLORS["Line"]) > MIN_PIXELS / 3
    assert _count(img, CURVE_COLORS["BSpline"]) > MIN_PIXELS / 3
    for kind in ("Circle", "Arc", "Ellipse"):
        assert _count(img, CURVE_COLORS[kind]) < 5, kind


def test_ground_truth_row(tmp_path):
    curves = _curves()
    gt = CurveSet(tuple(curves.values()), [[0, 0, 0]])
    pred = CurveSet((curves["Line"], curves["BSpline"]))  # the prediction missed three
    pts = _points(curves.values(), n_per=300)
    img = _read(render_preview(pts, pred, tmp_path / "gt.png", gt_curves=gt, max_points=3000))
    assert img.shape[:2] == (1200, 1800)  # a second row by default
    upper, lower = img[:600], img[600:]
    for kind, col in CURVE_COLORS.items():
        assert _count(lower, col) > MIN_PIXELS, kind
    for kind in ("Circle", "Arc", "Ellipse"):
        assert _count(upper, CURVE_COLORS[kind]) < 5, kind
    assert _count(upper, CURVE_COLORS["Line"]) > MIN_PIXELS


def test_untyped_ground_truth_in_one_colour(tmp_path):
    curves = _curves()
    gt = CurveSet(tuple(curves.values()))
    pts = _points(curves.values(), n_per=300)
    img = _read(render_preview(pts, CurveSet((curves["Line"],)), tmp_path / "gt.png",
                               gt_curves=gt, gt_label="GT polyline", max_points=3000))
    lower = img[600:]
    assert _count(lower, GT_COLOR) > MIN_PIXELS
    for kind, col in CURVE_COLORS.items():
        assert _count(lower, col) < 5, kind  # not coloured as if they had kinds


def test_graph_preview(tmp_path):
    curves = _curves()
    verts = curves["Circle"].sample(0.05)[:-1]
    n = len(verts)
    graph = PWLGraph(verts, np.c_[np.arange(n), (np.arange(n) + 1) % n])
    img = _read(
        render_graph_preview(
            _points([curves["Circle"]]), graph, tmp_path / "g.png", size=(900, 300)
        )
    )
    assert img.shape[:2] == (300, 900)
    assert _count(img, GRAPH_COLOR) > MIN_PIXELS / 3
    assert _count(img, CURVE_COLORS["Circle"]) < 5


def test_bad_outputs_raise_and_leave_nothing(tmp_path):
    cs = CurveSet((_curves()["Line"],))
    pts = _points(cs.curves, n_per=100)
    with pytest.raises(NerveInputError, match="does not exist"):
        render_preview(pts, cs, tmp_path / "missing" / "p.png")
    with pytest.raises(NerveInputError, match=r"\.png"):
        render_preview(pts, cs, tmp_path / "p.jpg")
    (tmp_path / "d.png").mkdir()
    with pytest.raises(NerveInputError, match="folder"):
        render_preview(pts, cs, tmp_path / "d.png")
    with pytest.raises(NerveInputError, match=r"\(N, 3\)"):
        render_preview(pts[:, :2], cs, tmp_path / "p.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.png"]


def test_failed_render_keeps_old_file(tmp_path):
    cs = CurveSet((_curves()["Line"],))
    pts = _points(cs.curves, n_per=100)
    out = render_preview(pts, cs, tmp_path / "p.png", size=(600, 200))
    before = out.read_bytes()
    # Broken mathtext in the title fails inside savefig, after the temp file exists.
    with pytest.raises(ValueError):
        render_preview(pts, cs, out, size=(600, 200), title=r"$\frac{$")
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.png"]


def test_each_view_is_fitted_to_its_own_data(tmp_path):
    """A plate 1.8 x 0.6 x 0.06: the side view (Y, Z) spans the plate's 0.6, not the 1.8 of
    its longest side, so the plate fills its width (issue 16: thin parts left views empty)."""
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-0.9, 0.9, 20000), rng.uniform(-0.3, 0.3, 20000),
                rng.uniform(-0.03, 0.03, 20000)]
    img = _read(render_preview(pts, CurveSet(()), tmp_path / "thin.png", max_points=20000))
    grey = (np.abs(img - _rgb(POINT_COLOR)).max(axis=-1) <= 30)
    mid = img.shape[0] // 2  # the rows through the middle of the views
    cols = np.nonzero(grey[mid - 40 : mid + 40].any(axis=0))[0]
    runs = [r for r in np.split(cols, np.nonzero(np.diff(cols) > 20)[0] + 1) if len(r) > 50]
    assert len(runs) == 3  # the three views' clouds
    front, top, side = (int(r.max() - r.min()) for r in runs)
    # the side view's cloud is as wide as the top view's (each fills about 94% of its box)
    assert side > 0.85 * top and front > 0.85 * top

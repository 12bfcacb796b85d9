"""Scan preparation: validation errors, outliers, subsampling, the frame."""

import numpy as np
import pytest

from nerve_cad.errors import NerveInputError
from nerve_cad.pipeline.scan import prepare_scan


def _box_cloud(n, size=(60.0, 40.0, 20.0), seed=0):
    rng = np.random.default_rng(seed)
    p = rng.uniform(0, 1, (n, 3)) * size
    axis = rng.integers(0, 3, n)
    side = rng.integers(0, 2, n)
    p[np.arange(n), axis] = side * np.asarray(size)[axis]
    return p + [100.0, -5.0, 3.0]


def test_frame_maps_bbox_into_cube():
    p = _box_cloud(5000)
    s = prepare_scan(p)
    assert s.n_input == 5000 and s.n_used == 5000 - s.n_outliers
    assert np.abs(s.points).max() == pytest.approx(0.9, abs=1e-9)
    back = s.frame.from_frame(s.points)
    assert np.allclose(back.min(axis=0), p.min(axis=0), atol=1e-9)
    assert np.allclose(back.max(axis=0), p.max(axis=0), atol=1e-9)

def test_outliers_removed_before_framing():
    p = _box_cloud(5000)
    far = np.array([[1e4, 1e4, 1e4], [-3e3, 0, 0], [500, 500, -800]])
    s = prepare_scan(np.vstack([p, far]))
    assert s.n_outliers >= 3
    assert s.frame.scale == pytest.approx(30.0 / 0.9, rel=0.01)


def test_subsampling_is_seeded():
    p = _box_cloud(40000)
    a = prepare_scan(p, max_points=10000, seed=3)
    b = prepare_scan(p, max_points=10000, seed=3)
    assert a.n_used == 10000 and np.array_equal(a.points, b.points)


@pytest.mark.parametrize(
    "points, message",
    [
        (np.zeros((0, 3)), "empty"),
        (np.random.default_rng(0).normal(size=(5, 3)), "only 5 points"),
        (np.vstack([_box_cloud(100), [[np.nan, 0, 0]]]), "NaN or infinite"),
        (np.outer(np.linspace(0, 1, 200), [1.0, 2.0, 3.0]), "one line"),
        (np.c_[np.random.default_rng(1).uniform(size=(300, 2)), np.zeros(300)], "one plane"),
    ],
)
def test_bad_clouds(points, message):
    with pytest.raises(NerveInputError, match=message) as err:
        prepare_scan(points, source="scan.ply")
    assert str(err.value).startswith("scan.ply: ")

"""Area-uniform surface sampling."""

import numpy as np
import pytest

from nerve_cad.data.sampling import sample_surface, triangle_areas

# Two disjoint triangles, areas 1 and 3 (unit right triangles scaled).
V = np.array(
    [[0, 0, 0], [np.sqrt(2), 0, 0], [0, np.sqrt(2), 0],
     [10, 0, 0], [10 + np.sqrt(6), 0, 0], [10, np.sqrt(6), 0]], dtype=float
)
F = np.array([[0, 1, 2], [3, 4, 5]])


def test_areas():
    np.testing.assert_allclose(triangle_areas(V, F), [1.0, 3.0])


def test_uniform_by_area():
    pts = sample_surface(V, F, 40000, seed=1)
    assert pts.shape == (40000, 3) and pts.dtype == np.float64
    in_second = pts[:, 0] >= 10
    frac = in_second.mean()
    # binomial sd = sqrt(0.75 * 0.25 / 40000) ~ 0.0022
    assert abs(frac - 0.75) < 0.01
    # points lie inside their triangles
    a = pts[~in_second]
    assert np.all(a[:, 0] >= -1e-12) and np.all(a[:, 1] >= -1e-12)
    assert np.all(a[:, 0] + a[:, 1] <= np.sqrt(2) + 1e-9)
    # uniform inside a triangle: the mean is the centroid
    np.testing.assert_allclose(a[:, :2].mean(axis=0), [np.sqrt(2) / 3] * 2, atol=0.01)


def test_deterministic_and_seed_dependent():
    a = sample_surface(V, F, 500, seed=7)
    b = sample_surface(V, F, 500, seed=7)
    c = sample_surface(V, F, 500, seed=8)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_noise():
    clean = sample_surface(V, F, 20000, seed=3)
    noisy = sample_surface(V, F, 20000, seed=3, noise=0.05)
    assert np.all(np.abs(clean[:, 2]) < 1e-12)
    assert abs(noisy[:, 2].std() - 0.05) < 0.003


def test_bad_input():
    with pytest.raises(ValueError):
        sample_surface(V, np.zeros((0, 3), int), 10, seed=0)
    with pytest.raises(ValueError):
        sample_surface(V, [[0, 1, 9]], 10, seed=0)
    with pytest.raises(ValueError):
        sample_surface(V, [[0, 0, 1]], 10, seed=0)  # zero area

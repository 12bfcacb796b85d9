"""Metrics against brute-force numpy on small random sets, and hand-worked cases."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nerve_cad.evaluation.metrics import (
    chamfer_mean,
    chamfer_nerve,
    hausdorff,
    hausdorff_nerve,
    nearest_distances,
    recall_precision,
)


def _brute(a, b):
    d = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1))
    return d.min(axis=1), d.min(axis=0)


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 40), st.integers(1, 40), st.integers(0, 2**31 - 1))
def test_against_brute_force(n, m, seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, 3))
    b = rng.normal(size=(m, 3)) + 0.3
    dab, dba = _brute(a, b)
    np.testing.assert_allclose(nearest_distances(a, b), dab, rtol=1e-12, atol=1e-12)

    cd = chamfer_nerve(a, b)
    assert cd.a_to_b == pytest.approx(np.mean(dab**2))
    assert cd.b_to_a == pytest.approx(np.mean(dba**2))
    assert cd.value == pytest.approx(np.mean(dab**2) + np.mean(dba**2))

    cm = chamfer_mean(a, b)
    assert cm.value == pytest.approx((dab.mean() + dba.mean()) / 2)

    hn = hausdorff_nerve(a, b)
    assert hn.value == pytest.approx((dab.max() + dba.max()) / 2)
    h = hausdorff(a, b)
    assert h.value == pytest.approx(max(dab.max(), dba.max()))
    assert h.value >= hn.value - 1e-12

    tol = float(np.median(np.concatenate([dab, dba])))
    rp = recall_precision(a, b, tolerance=tol)
    assert rp.recall == pytest.approx(np.mean(dab <= tol))
    assert rp.precision == pytest.approx(np.mean(dba <= tol))
    assert rp.tolerance == tol


def test_hand_case():
    # a: two points on the x axis; b: one point at the origin and one at (0, 3, 0)
    a = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    b = np.array([[0.0, 0, 0], [0.0, 3, 0]])
    # d_ab = [0, 1]; d_ba = [0, 3] (the nearest point to (0, 3, 0) is the origin)
    assert chamfer_nerve(a, b) == (0.5 + 4.5, 0.5, 4.5)
    assert chamfer_mean(a, b) == ((0.5 + 1.5) / 2, 0.5, 1.5)
    assert hausdorff_nerve(a, b) == (2.0, 1.0, 3.0)
    assert hausdorff(a, b) == (3.0, 1.0, 3.0)
    rp = recall_precision(a, b, tolerance=1.0)  # inclusive
    assert (rp.recall, rp.precision) == (1.0, 0.5)
    rp = recall_precision(a, b, tolerance=0.5)
    assert (rp.recall, rp.precision) == (0.5, 0.5)


def test_identical_sets_are_zero_and_fully_found():
    a = np.random.default_rng(0).uniform(size=(50, 3))
    assert chamfer_nerve(a, a).value == 0.0
    assert hausdorff(a, a.copy()[::-1]).value == 0.0
    assert recall_precision(a, a, tolerance=1e-9)[:2] == (1.0, 1.0)


def test_bad_inputs():
    good = np.zeros((3, 3))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        chamfer_nerve(np.zeros((3, 2)), good)
    with pytest.raises(ValueError, match="no points"):
        hausdorff(good, np.zeros((0, 3)))
    with pytest.raises(ValueError, match="non-finite"):
        chamfer_mean(np.full((2, 3), np.nan), good)
    with pytest.raises(ValueError, match="tolerance"):
        recall_precision(good, good, tolerance=0.0)

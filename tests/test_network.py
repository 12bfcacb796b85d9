"""Sparse convolution and the NerVE network against torch's dense Conv3d."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.nn import functional as F

from nerve_cad.model.network import NerveConfig, NerveNet
from nerve_cad.model.predict import hysteresis, occupancy_thresholds, predict_grid
from nerve_cad.model.sparse import (
    OFFSETS,
    dilate,
    linear_index,
    neighbour_table,
    sparse_conv3d,
    unravel_index,
)
from nerve_cad.values.grid import NerveGrid

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _dense_reference(in_index, feats, background, r, weight, bias, out_index):
    c = feats.shape[1]
    grid = background[:, None].expand(c, r**3).clone()
    grid[:, in_index] = feats.T
    y = F.conv3d(grid.reshape(1, c, r, r, r), weight, bias, padding=1)
    return y.reshape(weight.shape[0], -1)[:, out_index].T


@pytest.mark.parametrize("use_reverse", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sparse_conv_matches_dense_forward_and_backward(seed, use_reverse):
    g = torch.Generator().manual_seed(seed)
    r, c_in, c_out = 7, 3, 5
    occ = torch.rand(r, r, r, generator=g) < 0.25
    in_index = torch.nonzero(occ.reshape(-1)).reshape(-1)
    # output cubes: the dilated set plus some random cubes (also far away / at the border)
    extra = torch.randint(0, r**3, (20,), generator=g)
    out_index = torch.unique(torch.cat((dilate(in_index, r, 1), extra)))
    kw = dict(dtype=torch.float64)
    feats = torch.randn(in_index.numel(), c_in, generator=g, **kw).requires_grad_()
    background = torch.randn(c_in, generator=g, **kw).requires_grad_()
    weight = torch.randn(c_out, c_in, 3, 3, 3, generator=g, **kw).requires_grad_()
    bias = torch.randn(c_out, generator=g, **kw).requires_grad_()

    table = neighbour_table(out_index, in_index, r)
    reverse = neighbour_table(in_index, out_index, r, offsets=-OFFSETS) if use_reverse else None
    y = sparse_conv3d(feats, table, weight, bias, background=background, reverse=reverse)
    y_ref = _dense_reference(in_index, feats, background, r, weight, bias, out_index)
    assert y.shape == y_ref.shape
    torch.testing.assert_close(y, y_ref, rtol=1e-10, atol=1e-10)

    grad = torch.randn(y.shape, generator=g, **kw)
    inputs = (feats, background, weight, bias)
    got = torch.autograd.grad(y, inputs, grad)
    want = torch.autograd.grad(y_ref, inputs, grad)
    for a, b in zip(got, want, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-10)


def test_sparse_conv_gradcheck():
    g = torch.Generator().manual_seed(3)
    r = 4
    in_index = torch.unique(torch.randint(0, r**3, (10,), generator=g))
    out_index = dilate(in_index, r, 1)
    kw = dict(dtype=torch.float64, requires_grad=True)
    feats = torch.randn(in_index.numel(), 2, generator=g, dtype=torch.float64).requires_grad_()
    weight = torch.randn(2, 2, 3, 3, 3, generator=g, dtype=torch.float64).requires_grad_()
    bias = torch.zeros(2, **kw)
    table = neighbour_table(out_index, in_index, r)
    assert torch.autograd.gradcheck(
        lambda f, w, b: sparse_conv3d(f, table, w, b), (feats, weight, bias)
    )


def test_neighbour_table_codes():
    r = 4
    cubes = torch.tensor([[0, 0, 0], [1, 1, 1], [3, 3, 3]])
    index = torch.sort(linear_index(cubes, r)).values
    table = neighbour_table(index, index, r)
    k = index.numel()
    centre = 13  # offset (0, 0, 0)
    assert OFFSETS[centre].tolist() == [0, 0, 0]
    assert table[:, centre].tolist() == [0, 1, 2]
    # (0,0,0) + (-1,-1,-1) is outside the grid -> zero row; + (1,1,1) is cube (1,1,1)
    assert table[0, 0].item() == k
    assert table[0, 26].item() == 1
    # (1,1,1) + (1,0,0) = (2,1,1): inside, not active -> background row
    t = [i for i in range(27) if OFFSETS[i].tolist() == [1, 0, 0]][0]
    assert table[1, t].item() == k + 1
    assert unravel_index(index, r).tolist() == cubes.tolist()


def test_dilate_is_chebyshev_ball():
    r = 9
    index = linear_index(torch.tensor([[4, 4, 4], [0, 8, 0]]), r)
    got = set(dilate(index, r, 2).tolist())
    want = set()
    for c in ([4, 4, 4], [0, 8, 0]):
        for i in range(r):
            for j in range(r):
                for k in range(r):
                    if max(abs(i - c[0]), abs(j - c[1]), abs(k - c[2])) <= 2:
                        want.add((i * r + j) * r + k)
    assert got == want


def test_numpy_dilate_matches_torch_dilate():
    """The inference path's dilation (shifted ORs) is training's (``sparse.dilate``), cubes
    on the grid's faces and corners included."""
    from nerve_cad.model.infer import _dilate

    rng = np.random.default_rng(3)
    for r, steps in ((9, 1), (9, 2), (16, 4), (8, 9)):
        cubes = rng.integers(0, r, (12, 3))
        cubes[:3] = [[0, 0, 0], [r - 1, r - 1, r - 1], [0, r - 1, r // 2]]
        index = linear_index(torch.from_numpy(cubes), r)
        want = dilate(index, r, steps).numpy()
        got = _dilate(index.numpy(), r, steps)
        assert np.array_equal(got, np.sort(want)), (r, steps)


def _box_cloud(n, seed):
    """Points on the faces of a box in the frame, plus a thin plate (hollow interior)."""
    rng = np.random.default_rng(seed)
    lo, hi = np.array([-0.9, -0.5, -0.3]), np.array([0.9, 0.5, 0.3])
    p = rng.uniform(lo, hi, (n, 3))
    axis = rng.integers(0, 3, n)
    side = rng.integers(0, 2, n)
    p[np.arange(n), axis] = np.where(side == 1, hi[axis], lo[axis])
    return torch.from_numpy(p)


@pytest.mark.parametrize("conv_layers", [1, 2, 3])
def test_network_sparse_equals_dense(conv_layers):
    torch.manual_seed(0)
    cfg = NerveConfig(resolution=16, width=12, conv_layers=conv_layers)
    model = NerveNet(cfg).double()
    pts = _box_cloud(600, 0)
    model.mode = "sparse"
    a = model(pts)
    grads_a = torch.autograd.grad(
        a.occupancy_logits.sum() + a.position.square().sum() + a.orientation_logits.sum(),
        list(model.parameters()),
    )
    model.mode = "dense"
    b = model(pts)
    grads_b = torch.autograd.grad(
        b.occupancy_logits.sum() + b.position.square().sum() + b.orientation_logits.sum(),
        list(model.parameters()),
    )
    assert torch.equal(a.cubes, b.cubes)
    for x, y in zip(a[1:], b[1:], strict=True):
        torch.testing.assert_close(x, y, rtol=1e-9, atol=1e-9)
    for x, y in zip(grads_a, grads_b, strict=True):
        torch.testing.assert_close(x, y, rtol=1e-8, atol=1e-9)
    # decoded cubes are the point cubes dilated by one
    cubes = np.floor((pts.numpy() + 1) / (2 / 16)).astype(int)
    occupied = {tuple(c) for c in cubes}
    got = {tuple(c) for c in a.cubes.tolist()}
    assert occupied <= got
    assert all(
        min(max(abs(g[0] - o[0]), abs(g[1] - o[1]), abs(g[2] - o[2])) for o in occupied) <= 1
        for g in list(got)[:200]
    )


def test_network_candidates_far_from_points_match_dense():
    """Cubes far from any point (bias-only region) and at the grid border are exact too."""
    torch.manual_seed(1)
    model = NerveNet(NerveConfig(resolution=16, width=8)).double()
    pts = _box_cloud(300, 1) * 0.3  # a small part in the middle of the grid
    cand = torch.tensor([[0, 0, 0], [15, 15, 15], [8, 8, 8], [2, 8, 13], [0, 7, 15], [8, 8, 9]])
    model.mode = "sparse"
    a = model(pts, cand)
    model.mode = "dense"
    b = model(pts, cand)
    assert a.cubes.shape == (6, 3)
    for x, y in zip(a, b, strict=True):
        torch.testing.assert_close(x.double(), y.double(), rtol=1e-9, atol=1e-9)
    assert float(a.position.detach().abs().max()) < 1.0


def test_predict_grid_shapes_and_ranges():
    torch.manual_seed(2)
    model = NerveNet(NerveConfig(resolution=16, width=8))
    pts = _box_cloud(400, 2).float().numpy()
    grid_all = predict_grid(model, pts, threshold=0.0)
    grid_none = predict_grid(model, pts, threshold=1.0)
    assert isinstance(grid_all, NerveGrid) and grid_all.resolution == 16
    assert len(grid_none) == 0
    assert len(grid_all) > 0
    assert grid_all.faces.dtype == bool and grid_all.faces.shape == (len(grid_all), 3)
    assert np.all(np.abs(grid_all.points) <= 1.0)
    assert not model.training


def test_network_rejects_bad_points():
    model = NerveNet(NerveConfig(resolution=8, width=4))
    with pytest.raises(ValueError, match="N, 3"):
        model(torch.zeros(5, 2))
    with pytest.raises(ValueError, match="mode"):
        NerveNet(mode="fast")


@pytest.mark.parametrize("steps", [1, 2])
def test_lookup_array_and_search_paths_agree(steps, monkeypatch):
    """neighbour_table / dilate give the same answer with the dense lookup array and the
    searchsorted path used for grids too large for one."""
    from nerve_cad.model import sparse

    g = torch.Generator().manual_seed(5)
    r = 11
    in_index = torch.unique(torch.randint(0, r**3, (60,), generator=g))
    out_index = torch.unique(torch.cat((dilate(in_index, r, 1), torch.tensor([0, r**3 - 1]))))
    offsets = torch.cat((OFFSETS, 2 * OFFSETS[:5]))  # offsets of length 2 too
    got = (
        neighbour_table(out_index, in_index, r, offsets=offsets),
        neighbour_table(in_index, out_index, r, offsets=-OFFSETS),
        dilate(in_index, r, steps),
    )
    monkeypatch.setattr(sparse, "_LUT_CELLS", 0)
    want = (
        neighbour_table(out_index, in_index, r, offsets=offsets),
        neighbour_table(in_index, out_index, r, offsets=-OFFSETS),
        dilate(in_index, r, steps),
    )
    for a, b in zip(got, want, strict=True):
        assert torch.equal(a, b)
    assert got[2].numel() > in_index.numel()


@pytest.mark.parametrize("k", [1, 2, 8])
def test_encode_points_equals_mlp_over_all_neighbours(k):
    """The encoder's shortcut (the zero self-offset row computed once) changes nothing,
    duplicated points included."""
    from nerve_cad.model.network import knn_offsets, point_cubes

    torch.manual_seed(4)
    model = NerveNet(NerveConfig(resolution=16, width=10, k=k)).double()
    pts = _box_cloud(300, 4)
    pts = torch.cat((pts, pts[:40]))  # exact duplicates
    index, feats = model.encode_points(pts)
    offsets = knn_offsets(pts, k, 16)
    want_points = model.encoder(offsets).amax(dim=1)
    lin = linear_index(point_cubes(pts, 16), 16)
    assert torch.equal(index, torch.unique(lin))
    rows = torch.searchsorted(index, lin)
    want = torch.zeros(index.numel(), 10, dtype=torch.float64).index_add_(0, rows, want_points)
    want = want / torch.bincount(rows, minlength=index.numel())[:, None]
    torch.testing.assert_close(feats, want, rtol=1e-12, atol=1e-12)


def _tta_cloud(seed=0, n=1500):
    rng = np.random.default_rng(seed)
    return torch.from_numpy(rng.uniform(-0.8, 0.8, (n, 3)).astype(np.float32))


def test_averaged_occupancy_one_pass_is_the_plain_forward():
    from nerve_cad.model.network import knn_offsets
    from nerve_cad.model.predict import averaged_occupancy

    torch.manual_seed(0)
    net = NerveNet(NerveConfig(resolution=16, width=16)).eval()
    pts = _tta_cloud()
    with torch.no_grad():
        plain = net(pts)
        base, prob = averaged_occupancy(net, pts, knn_offsets(pts, 8, 16), 1)
    assert np.array_equal(base.cubes, plain.cubes.numpy())  # numpy out (predict is torch-free)
    np.testing.assert_allclose(prob, torch.sigmoid(plain.occupancy_logits).numpy(), atol=1e-6)
    with pytest.raises(ValueError, match="passes"):
        averaged_occupancy(net, pts, knn_offsets(pts, 8, 16), 5)


@pytest.mark.parametrize("passes", [2, 3, 4])
def test_averaged_occupancy_is_the_mean_of_the_transformed_passes(passes):
    """Pass i's probability at a cube equals a plain forward on the transformed cloud, read
    at the transformed cube (computed here independently, by dictionary lookup)."""
    from nerve_cad.model.network import knn_offsets
    from nerve_cad.model.predict import TTA_TRANSFORMS, averaged_occupancy

    torch.manual_seed(1)
    r = 16
    net = NerveNet(NerveConfig(resolution=r, width=16)).eval()
    pts = _tta_cloud(1)
    with torch.no_grad():
        base, prob = averaged_occupancy(net, pts, knn_offsets(pts, 8, r), passes)
        sums = {tuple(c): [float(p)] for c, p in
                zip(base.cubes.tolist(), 1 / (1 + np.exp(-base.occupancy_logits)), strict=True)}
        for perm, signs in TTA_TRANSFORMS[1:passes]:
            moved = pts[:, list(perm)] * torch.tensor(signs, dtype=pts.dtype)
            out = net(moved)
            for c, p in zip(out.cubes.tolist(), torch.sigmoid(out.occupancy_logits), strict=True):
                orig = [0, 0, 0]
                for b in range(3):
                    orig[perm[b]] = c[b] if signs[b] > 0 else r - 1 - c[b]
                if tuple(orig) in sums:
                    sums[tuple(orig)].append(float(p))
    want = np.array([np.mean(sums[tuple(c)]) for c in base.cubes.tolist()])
    np.testing.assert_allclose(prob, want, atol=1e-5)
    assert float(prob.min()) >= 0 and float(prob.max()) <= 1
    # predict_grid uses the model's passes unless told otherwise
    net.passes = passes
    g_model = predict_grid(net, pts.numpy(), threshold=0.5)
    g_arg = predict_grid(net, pts.numpy(), threshold=0.5, passes=passes)
    g_one = predict_grid(net, pts.numpy(), threshold=0.5, passes=1)
    assert np.array_equal(g_model.cubes, g_arg.cubes)
    assert np.array_equal(g_arg.cubes, base.cubes[prob > 0.5])
    assert len(g_one) == int((base.occupancy_logits > 0).sum())


@pytest.mark.parametrize("passes", [2, 4])
def test_averaged_positions_and_faces_are_the_means_of_the_passes(passes, monkeypatch):
    """Positions and face logits of the cubes above DETAIL_PROBABILITY are the means of
    the passes' values mapped back by dictionary lookup: a position's components follow
    the axis permutation and signs, a face flag of a mirrored axis comes from the cube on
    the other side (the flag (q, a) joins q and q - e_a); the other cubes keep the
    identity's."""
    from nerve_cad.model import predict
    from nerve_cad.model.network import knn_offsets
    from nerve_cad.model.predict import TTA_TRANSFORMS, averaged_occupancy

    torch.manual_seed(2)
    r = 16
    net = NerveNet(NerveConfig(resolution=r, width=16)).eval()
    pts = _tta_cloud(2)
    with torch.no_grad():
        plain = net(pts)
        prob = torch.sigmoid(plain.occupancy_logits.double()).numpy()
        # an untrained net's probabilities are all near 0.5: put the floor between two
        # of them, half way up
        lo, hi = np.sort(prob)[len(prob) // 2 - 1 : len(prob) // 2 + 1]
        monkeypatch.setattr(predict, "DETAIL_PROBABILITY", float((lo + hi) / 2))
        avg, _ = averaged_occupancy(net, pts, knn_offsets(pts, 8, r), passes)
        cubes = [tuple(c) for c in plain.cubes.tolist()]
        pos = {c: [p] for c, p in zip(cubes, plain.position.numpy(), strict=True)}
        face = {(c, a): [float(v[a])] for c, v in
                zip(cubes, plain.orientation_logits.numpy(), strict=True) for a in range(3)}
        for perm, signs in TTA_TRANSFORMS[1:passes]:
            out = net(pts[:, list(perm)] * torch.tensor(signs, dtype=pts.dtype))
            for c, p, v in zip(out.cubes.tolist(), out.position.numpy(),
                               out.orientation_logits.numpy(), strict=True):
                q, back = [0, 0, 0], np.zeros(3)
                for b in range(3):
                    q[perm[b]] = c[b] if signs[b] > 0 else r - 1 - c[b]
                    back[perm[b]] = signs[b] * p[b]
                if tuple(q) in pos:
                    pos[tuple(q)].append(back)
                for b in range(3):
                    a, t = perm[b], list(q)
                    t[a] += signs[b] < 0
                    if (tuple(t), a) in face:
                        face[(tuple(t), a)].append(float(v[b]))
    detail = prob >= predict.DETAIL_PROBABILITY
    assert 0 < detail.sum() < len(cubes)  # both kinds of cube are checked
    for i, c in enumerate(cubes):
        if detail[i]:
            want_p = np.mean(pos[c], axis=0)
            want_f = [np.mean(face[(c, a)]) for a in range(3)]
            assert max(len(pos[c]), *(len(face[(c, a)]) for a in range(3))) <= passes
        else:
            want_p, want_f = pos[c][0], [face[(c, a)][0] for a in range(3)]
        np.testing.assert_allclose(avg.position[i], want_p, atol=1e-5)
        np.testing.assert_allclose(avg.orientation_logits[i], want_f, atol=1e-4)


def test_hysteresis_keeps_weak_cubes_joined_to_a_strong_one():
    """A weak chain that touches a strong cube (also corner to corner) is kept, a weak blob
    on its own is not, a cube at the threshold itself is not strong; low >= high is plain
    thresholding."""
    cubes = np.array([[2, 2, 2], [3, 3, 3], [4, 4, 3], [5, 4, 3],  # strong, then a weak chain
                      [9, 9, 9], [9, 9, 10],                        # a weak blob alone
                      [5, 6, 3],                                    # weak, two cubes off
                      [12, 0, 0], [12, 1, 0]])                      # at the threshold + weak
    prob = np.array([0.9, 0.5, 0.45, 0.6, 0.6, 0.5, 0.5, 0.7, 0.5])
    keep = hysteresis(cubes, prob, 0.7, 0.4, 16)
    assert keep.tolist() == [True, True, True, True, False, False, False, False, False]
    assert hysteresis(cubes, prob, 0.7, 0.7, 16).tolist() == (prob > 0.7).tolist()
    assert hysteresis(cubes, prob, 0.7, 0.8, 16).tolist() == (prob > 0.7).tolist()
    assert hysteresis(cubes, prob, 0.65, 0.4, 16)[7:].tolist() == [True, True]
    assert not hysteresis(cubes[:0], prob[:0], 0.7, 0.4, 16).any()


def test_noise_level_tells_a_noisy_cloud_from_clean_sparse_and_scanned_ones():
    """On a real ABC part: 16384 and 4096 clean samples and a one-view simulated scan read
    clean, the same samples with Gaussian noise of sigma l/4 noisy, at r = 32 and 64 alike;
    the face threshold follows (0 clean, NOISY_FACE_LOGIT noisy, linear between)."""
    import trimesh
    from conftest import abc_file

    from converters.points import load_points
    from converters.scansim import ScanOptions, simulate_scan
    from nerve_cad.model.config import NOISE_LEVELS, NOISY_FACE_LOGIT
    from nerve_cad.model.infer import knn_offsets
    from nerve_cad.model.predict import face_logit, noise_level
    from nerve_cad.values.frame import Frame

    mesh = abc_file("00006566", "trimesh")
    dense = load_points(mesh, mesh_points=16384, seed=0).points
    frame = Frame.from_points(dense)

    def level(points):
        return noise_level(knn_offsets(frame.to_frame(points).astype(np.float32), 8, 32))

    sigma = 0.25 * (2 / 32) * frame.scale  # l/4 of the frame, in the part's units
    noisy = dense + np.random.default_rng(1).normal(0.0, sigma, dense.shape)
    tri = trimesh.load(mesh, force="mesh")
    scan = simulate_scan(tri.vertices, tri.faces, ScanOptions(views=1), seed=3).points
    readings = {"clean": level(dense), "4096": level(dense[::4]), "scan": level(scan),
                "noisy": level(noisy)}
    lo, hi = NOISE_LEVELS
    assert max(readings["clean"], readings["4096"], readings["scan"]) < lo, readings
    assert readings["noisy"] > hi, readings
    assert face_logit(readings["clean"]) == 0.0
    assert face_logit(readings["noisy"]) == NOISY_FACE_LOGIT
    assert face_logit((lo + hi) / 2) == pytest.approx(NOISY_FACE_LOGIT / 2)
    assert noise_level(np.zeros((0, 8, 3))) == 0.0
    # in half cubes of a 32^3 grid whatever the model's resolution
    q = frame.to_frame(noisy).astype(np.float32)
    assert noise_level(knn_offsets(q, 8, 64), 64) == pytest.approx(readings["noisy"], rel=1e-4)
    # and whatever k the model reads: its nearest NOISE_K neighbours
    assert noise_level(knn_offsets(q, 16, 64), 64) == pytest.approx(readings["noisy"], rel=1e-4)


def test_face_flags_follow_the_face_threshold():
    """Decoded.grid sets a flag where the orientation logit is above face_logit."""
    from nerve_cad.model.infer import Decoded

    out = Decoded(np.array([[1, 1, 1], [2, 1, 1]]), np.zeros(2, np.float32),
                  np.zeros((2, 3), np.float32),
                  np.array([[0.5, -0.5, -1.5], [-0.9, 2.0, -1.0]], np.float32))
    keep = np.ones(2, bool)
    assert out.grid(keep, 16).faces.tolist() == [[True, False, False], [False, True, False]]
    assert out.grid(keep, 16, -1.0).faces.tolist() == [[True, True, False], [True, True, False]]


def test_predict_grid_with_hysteresis_holds_the_plain_grid():
    """On the shipped model and the shipped example scan: the default grid holds every cube of
    the plain one and more, each added cube with an occupied 26-neighbour."""
    from conftest import REPO

    from converters.points import load_points
    from nerve_cad.model import load_model
    from nerve_cad.pipeline.scan import prepare_scan

    model = load_model()
    cloud = load_points(REPO / "examples" / "scan.ply")
    pts = prepare_scan(cloud.points, k=model.config.k, max_points=16384).points
    t, low = occupancy_thresholds(model)
    assert (t, low) == (model.threshold, 0.4)
    default, plain = predict_grid(model, pts), predict_grid(model, pts, low_threshold=t)
    a, b = set(map(tuple, default.cubes)), set(map(tuple, plain.cubes))
    assert b < a
    added = np.array(sorted(a - b))
    gap = np.abs(added[:, None, :] - default.cubes[None, :, :]).max(axis=2)
    assert ((gap == 1).sum(axis=1) >= 1).all()
    with pytest.raises(ValueError, match="low threshold 0.9 is above"):
        predict_grid(model, pts, low_threshold=0.9)


@pytest.mark.parametrize("resolution", [32, 64])
def test_a_widened_shipped_model_computes_what_it_did(resolution):
    """widen: the shipped width-64 network at width 128 gives the same outputs on the shipped
    example scan (to float rounding); with the jitter that lets the copies part, a little
    off, and the copies' incoming weights differ from their originals'."""
    from conftest import REPO

    from converters.points import load_points
    from nerve_cad.model import load_model
    from nerve_cad.model.widen import widen
    from nerve_cad.pipeline.scan import prepare_scan

    cloud = load_points(REPO / "examples" / "scan.ply")
    pts = torch.from_numpy(prepare_scan(cloud.points, k=8, max_points=8192).points).float()
    model = load_model(resolution=resolution)
    exact, jittered = widen(model, 128, noise=0.0), widen(model, 128)
    assert exact.config.width == 128 and exact.threshold == model.threshold
    n_params = sum(p.numel() for p in model.parameters())
    assert sum(p.numel() for p in exact.parameters()) > 3.5 * n_params
    with torch.no_grad():
        ref, same, near = model(pts), exact(pts), jittered(pts)
    assert ref.cubes.shape[0] > 1000 and torch.equal(ref.cubes, same.cubes)
    for a, b, c in zip(ref[1:], same[1:], near[1:], strict=True):
        assert torch.allclose(a, b, atol=1e-4, rtol=1e-4)
        assert 0 < (a - c).abs().max() < 0.1 * a.abs().max()  # 1% jitter: 5.2% at most seen
    w_old, w_new = model.convs[0].weight, jittered.convs[0].weight
    assert not torch.equal(w_new[64:], w_old[:64])  # copies are not all of the first units
    with pytest.raises(ValueError, match="narrow"):
        widen(exact, 64)


def test_cube_local_is_the_place_in_the_cube_in_both_networks():
    """cube_local: a cube's centre 0, its faces -1 / 1, points off the grid at a face; the
    numpy network's the same."""
    from nerve_cad.model.infer import cube_local as np_local
    from nerve_cad.model.infer import point_cubes as np_cubes
    from nerve_cad.model.network import cube_local, point_cubes

    r, l = 16, 2.0 / 16
    pts = torch.tensor([[-1 + 0.5 * l, -1 + 0.25 * l, 0.3 * l], [1.2, -1.5, 1.0 - 0.9 * l]])
    got = cube_local(pts, point_cubes(pts, r), r)
    want = torch.tensor([[0.0, -0.5, -0.4], [1.0, -1.0, -0.8]])
    assert torch.allclose(got, want, atol=1e-5)
    p32 = pts.numpy().astype(np.float32)
    assert np.allclose(np_local(p32, np_cubes(p32, r), r), want.numpy(), atol=1e-5)


def _without_position_input(model: NerveNet) -> NerveNet:
    """``model``'s trained weights in a network that does not read the points' places."""
    from dataclasses import replace

    from nerve_cad.model.widen import _like

    bare = _like(model, replace(model.config, position_input=False))
    bare.load_state_dict({k: v for k, v in model.state_dict().items()
                          if k != "encoder_position.weight"})
    return bare


@pytest.mark.parametrize("resolution", [32, 64])
def test_the_position_input_added_to_a_shipped_model(resolution):
    """with_position_input: a shipped network given the points' places in their cubes at
    zero weights computes what it did; with weights, other outputs, the same in the numpy
    network and after widening (a shipped file that reads the places already is tested
    without its position weights)."""
    from conftest import REPO

    from converters.points import load_points
    from nerve_cad.model import load_model
    from nerve_cad.model.infer import InferenceNet
    from nerve_cad.model.widen import widen, with_position_input
    from nerve_cad.pipeline.scan import prepare_scan

    cloud = load_points(REPO / "examples" / "scan.ply")
    pts = torch.from_numpy(prepare_scan(cloud.points, k=8, max_points=4096).points).float()
    model = load_model(resolution=resolution)
    if model.config.position_input:
        model = _without_position_input(model)
    placed = with_position_input(model)
    assert placed.config.position_input and not model.config.position_input
    assert with_position_input(placed) is placed and placed.threshold == model.threshold
    with torch.no_grad():
        ref, same = model(pts), placed(pts)
    assert torch.equal(ref.cubes, same.cubes)
    for a, b in zip(ref[1:], same[1:], strict=True):
        assert torch.equal(a, b)
    with torch.no_grad():
        placed.encoder_position.weight.normal_(0.0, 0.2, generator=torch.Generator().manual_seed(0))
        moved = placed(pts)
    assert (moved.occupancy_logits - ref.occupancy_logits).abs().max() > 0.1
    state = {k: v.detach().numpy() for k, v in placed.state_dict().items()}
    numpy_out = InferenceNet(placed.config, state).decode(pts.numpy())
    assert np.array_equal(numpy_out.cubes, moved.cubes.numpy())
    assert np.allclose(numpy_out.occupancy_logits, moved.occupancy_logits.numpy(), atol=1e-3)
    wide = widen(placed, 96, noise=0.0)
    with torch.no_grad():
        assert torch.allclose(wide(pts).occupancy_logits, moved.occupancy_logits, atol=1e-4)

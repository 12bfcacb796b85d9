"""The numpy network (model.infer) against the torch one, and the torch-file reader."""

from __future__ import annotations

import pickle
import subprocess
import sys
import zipfile

import numpy as np
import pytest
import torch
from conftest import REPO, abc_file

from converters.points import load_points
from nerve_cad.errors import NerveInputError
from nerve_cad.model import load_inference_model, load_model, predict_grid
from nerve_cad.model.checkpoint import export_weights, save_checkpoint
from nerve_cad.model.infer import InferenceNet, knn_offsets
from nerve_cad.model.network import NerveConfig, NerveNet
from nerve_cad.model.predict import averaged_occupancy
from nerve_cad.model.torch_file import TorchFileError, read_torch_file
from nerve_cad.pipeline.scan import prepare_scan

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _same(a, b, path=""):
    """``a`` (read without torch) holds what ``b`` (torch.load) holds."""
    if isinstance(b, torch.Tensor):
        want = b.float().numpy() if b.dtype == torch.bfloat16 else b.numpy()
        assert a.dtype == want.dtype and a.shape == want.shape, path
        assert np.array_equal(a, want), path
    elif isinstance(b, dict):
        assert set(a) == set(b), path
        for k in b:
            _same(a[k], b[k], f"{path}/{k}")
    elif isinstance(b, list | tuple):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{path}[{i}]")
    else:
        assert a == b, (path, a, b)


@pytest.mark.parametrize("name", ["nerve_cad/model/weights/nerve32.pt",
                                  "checkpoints/nerve64_train.pt"])
def test_torch_file_reads_what_torch_load_reads(name):
    """A shipped model and a training checkpoint (optimizer state included) read alike."""
    path = REPO / name
    _same(read_torch_file(path), torch.load(path, map_location="cpu", weights_only=True))


def test_torch_file_dtypes_views_and_scalars(tmp_path):
    obj = {"view": torch.arange(12.0).reshape(3, 4).T, "half": torch.tensor([1.5, -2.25]).half(),
           "bf16": torch.tensor([1.5, -2.25]).bfloat16(), "int": torch.tensor(7),
           "mask": [torch.tensor([True, False])], "offset": torch.arange(10)[3:6],
           "plain": {"a": 1.5, "b": "text", "c": None}}
    torch.save(obj, tmp_path / "x.pt")
    got = read_torch_file(tmp_path / "x.pt")
    _same(got, obj)
    assert got["view"].tolist() == [[0, 4, 8], [1, 5, 9], [2, 6, 10], [3, 7, 11]]
    assert got["offset"].tolist() == [3, 4, 5]


class _Foreign:
    pass


def test_torch_file_refuses_foreign_objects_and_other_files(tmp_path):
    torch.save({"obj": _Foreign()}, tmp_path / "foreign.pt")
    with pytest.raises(TorchFileError, match="_Foreign"):
        read_torch_file(tmp_path / "foreign.pt")
    torch.save(torch.nn.Linear(2, 2), tmp_path / "module.pt")
    with pytest.raises(TorchFileError, match="not plain tensors"):
        read_torch_file(tmp_path / "module.pt")
    (tmp_path / "text.pt").write_text("not a zip")
    with pytest.raises(TorchFileError, match="not a torch file"):
        read_torch_file(tmp_path / "text.pt")
    with zipfile.ZipFile(tmp_path / "plain.zip", "w") as z:
        z.writestr("a/other.txt", "x")
    with pytest.raises(TorchFileError, match="no data.pkl"):
        read_torch_file(tmp_path / "plain.zip")
    with zipfile.ZipFile(tmp_path / "os.pt", "w") as z:
        z.writestr("a/data.pkl", pickle.dumps(print))
    with pytest.raises(TorchFileError, match="builtins.print"):
        read_torch_file(tmp_path / "os.pt")


def _real_cloud(model_id: str, k: int) -> np.ndarray:
    """16384 points on a real ABC mesh, in the network's frame."""
    cloud = load_points(abc_file(model_id, "trimesh"), mesh_points=16384, seed=0)
    return prepare_scan(cloud.points, k=k, max_points=16384).points.astype(np.float32)


@pytest.mark.parametrize("resolution", [32, 64])
@pytest.mark.parametrize("model_id", ["00006566", "00000050"])
def test_shipped_models_agree_on_real_parts(resolution, model_id):
    """The numpy and the torch network give the same cubes, outputs to float32 rounding,
    and the same thresholded grid with the shipped test-time passes."""
    if model_id == "00000050":  # STEP only: the shipped example scan is that kind of cloud
        cloud = load_points(REPO / "examples" / "scan.ply")
        pts = prepare_scan(cloud.points, k=8, max_points=16384).points.astype(np.float32)
    else:
        pts = _real_cloud(model_id, 8)
    fast, ref = load_inference_model(resolution=resolution), load_model(resolution=resolution)
    assert (fast.threshold, fast.passes, fast.config) == (ref.threshold, ref.passes, ref.config)
    off = knn_offsets(pts, 8, resolution)
    a, b = fast.decode(pts, offsets=off), ref.decode(pts, offsets=off)
    assert a.cubes.shape[0] > 1000 and np.array_equal(a.cubes, b.cubes)
    for x, y in zip(a[1:], b[1:], strict=True):
        assert x.dtype == np.float32 and np.abs(x - y).max() < 1e-4
    for p in (0.05, 0.5):  # the two-stage decode: the same values where computed
        c, d = (m.decode(pts, offsets=off, likely=p) for m in (fast, ref))
        sure = 1.0 / (1.0 + np.exp(-c.occupancy_logits.astype(np.float64))) >= p
        assert 50 < sure.sum() < 0.5 * sure.size
        assert np.array_equal(c.cubes, a.cubes) and np.array_equal(d.cubes, a.cubes)
        assert np.abs(c.occupancy_logits - a.occupancy_logits).max() < 1e-4
        for x, y, z in ((c.position, a.position, d.position),
                        (c.orientation_logits, a.orientation_logits, d.orientation_logits)):
            assert np.abs(x[sure] - y[sure]).max() < 1e-4 and not x[~sure].any()
            assert np.abs(x - z).max() < 1e-4
    ga, gb = predict_grid(fast, pts), predict_grid(ref, pts)
    assert len(ga) > 100
    assert np.array_equal(ga.cubes, gb.cubes) and np.array_equal(ga.faces, gb.faces)
    assert np.abs(ga.points - gb.points).max() < 1e-4


@pytest.mark.parametrize("conv_layers,dilation", [(0, 1), (1, 0), (2, 2), (3, 1)])
def test_random_networks_agree_with_candidates_and_detail(tmp_path, conv_layers, dilation):
    """Any depth and candidate rule, given candidates, decoded detail and averaged passes."""
    torch.manual_seed(conv_layers)
    cfg = NerveConfig(resolution=16, k=6, width=12, encoder_layers=2, decoder_layers=3,
                      conv_layers=conv_layers, candidate_dilation=dilation)
    net = NerveNet(cfg)
    for p in net.parameters():  # biases away from 0, so that background rows matter
        p.data.uniform_(-0.5, 0.5)
    path = save_checkpoint(tmp_path / "m.pt", {"format": "nerve-cad-model", "version": 1,
                                               "config": cfg.to_dict(),
                                               "state_dict": net.state_dict()})
    fast = load_inference_model(path)
    pts = _real_cloud("00006566", 6)[:3000]
    off = knn_offsets(pts, 6, 16)
    cand = np.random.default_rng(0).integers(0, 16, (200, 3))
    detail = np.arange(0, 16**3, 7)
    for kwargs in ({}, {"candidates": cand}, {"detail": detail}, {"detail": detail[:0]},
                   {"likely": 0.4}, {"candidates": cand, "likely": 0.6}):
        a, b = fast.decode(pts, offsets=off, **kwargs), net.decode(pts, offsets=off, **kwargs)
        assert np.array_equal(a.cubes, b.cubes)
        for x, y in zip(a[1:], b[1:], strict=True):
            np.testing.assert_allclose(x, y, atol=1e-5)
    (pa, qa), (pb, qb) = (averaged_occupancy(m, pts, off, 4, cand) for m in (fast, net))
    np.testing.assert_allclose(qa, qb, atol=1e-6)
    assert np.array_equal(pa.cubes, pb.cubes)
    np.testing.assert_allclose(pa.position, pb.position, atol=1e-5)  # averaged as well
    np.testing.assert_allclose(pa.orientation_logits, pb.orientation_logits, atol=1e-5)


def test_passes_read_their_own_subsamples_in_turn():
    """``averaged_occupancy`` given subsamples: the first pass (whose cubes the others map
    onto) reads the first, pass i subsample i mod their number; one subsample given twice
    is that subsample given once; ``predict_occupancy`` splits a cloud of at least twice
    ``pass_points`` into such blocks."""
    from nerve_cad.model.predict import pass_subsamples, predict_occupancy

    model = load_inference_model(resolution=32)
    pts = _real_cloud("00006566", 8)
    a, b = pts[::2], pts[1::2]
    oa, ob = knn_offsets(a, 8, 32), knn_offsets(b, 8, 32)
    alone, p_alone = averaged_occupancy(model, a, oa, 3)
    twice, p_twice = averaged_occupancy(model, [a, a], [oa, oa], 3)
    assert np.array_equal(p_alone, p_twice) and np.array_equal(alone.position, twice.position)
    first, p_first = averaged_occupancy(model, [a, b], [oa, ob], 1)
    assert np.array_equal(p_first, averaged_occupancy(model, a, oa, 1)[1])
    turns, p_turns = averaged_occupancy(model, [a, b], [oa, ob], 3)
    assert np.array_equal(turns.cubes, alone.cubes)  # the first subsample's cubes
    assert not np.allclose(p_turns, p_alone)  # the second pass read b
    mixed = np.concatenate([a[: len(b)], b])
    assert [len(x) for x in pass_subsamples(mixed, len(b))] == [len(b), len(b)]
    assert len(pass_subsamples(mixed, len(b) + 1)) == 1  # not twice as many: one block
    occ = predict_occupancy(model, mixed, passes=3, pass_points=len(b))
    np.testing.assert_allclose(occ.prob, averaged_occupancy(
        model, [a[: len(b)], b], [knn_offsets(a[: len(b)], 8, 32), ob], 3)[1], atol=1e-6)


def test_load_inference_model_refuses_what_load_model_refuses(tmp_path):
    with pytest.raises(NerveInputError, match="trained at resolution 32, not 64"):
        load_inference_model(REPO / "nerve_cad/model/weights/nerve32.pt", resolution=64)
    with pytest.raises(NerveInputError, match="no shipped model at resolution 48"):
        load_inference_model(resolution=48)
    with pytest.raises(NerveInputError, match="no such model file"):
        load_inference_model(tmp_path / "none.pt")
    (tmp_path / "bad.pt").write_text("junk")
    with pytest.raises(NerveInputError, match="not a readable torch checkpoint"):
        load_inference_model(tmp_path / "bad.pt")
    cfg = NerveConfig(resolution=16, width=8, encoder_layers=2, decoder_layers=2)
    state = NerveNet(cfg).state_dict()
    wide = {**cfg.to_dict(), "width": 16}
    save_checkpoint(tmp_path / "wide.pt", {"format": "nerve-cad-model", "config": wide,
                                           "state_dict": state})
    for load in (load_model, load_inference_model):
        with pytest.raises(NerveInputError, match="does not fit the network"):
            load(tmp_path / "wide.pt")
    state["encoder.0.weight"][0, 0] = float("nan")
    save_checkpoint(tmp_path / "nan.pt", {"format": "nerve-cad-model", "config": cfg.to_dict(),
                                          "state_dict": state})
    for load in (load_model, load_inference_model):
        with pytest.raises(NerveInputError, match="non-finite weights in encoder.0.weight"):
            load(tmp_path / "nan.pt")
    export_weights(REPO / "checkpoints/nerve64_train.pt", tmp_path / "e.pt", threshold=0.6,
                   passes=2)
    m = load_inference_model(tmp_path / "e.pt")
    assert (m.threshold, m.passes, m.config.resolution) == (0.6, 2, 64)
    assert isinstance(m, InferenceNet)


def test_extract_never_imports_torch(tmp_path):
    """The whole extract command runs without importing torch (its import alone takes
    longer than the network run)."""
    code = ("import sys; from nerve_cad.cli import main; rc = main(['extract', "
            f"{str(REPO / 'examples' / 'scan.ply')!r}, '-o', {str(tmp_path / 'e.step')!r}]); "
            "assert 'torch' not in sys.modules, 'torch imported'; sys.exit(rc)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert (tmp_path / "e.step").stat().st_size > 1000

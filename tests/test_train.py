"""Training data, losses, metrics, checkpoints and the ``nerve-cad train`` command."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from nerve_cad.cli import main
from nerve_cad.data.sampling import sample_surface
from nerve_cad.errors import NerveInputError
from nerve_cad.labels.build import build_labels
from nerve_cad.labels.voxelize import voxelize
from nerve_cad.model.checkpoint import (
    DEFAULT_RESOLUTION,
    DEFAULT_WEIGHTS,
    export_weights,
    load_checkpoint,
    load_model,
)
from nerve_cad.model.data import SIGNED_PERMUTATIONS, NerveDataset, list_items, transform_grid
from nerve_cad.model.loss import nerve_loss, training_candidates
from nerve_cad.model.metrics import GridCounts, grid_counts, grid_metrics
from nerve_cad.model.network import NerveConfig, NerveNet
from nerve_cad.model.train import TrainOptions, resolve_precision, train
from nerve_cad.values.curves import Line
from nerve_cad.values.frame import Frame
from nerve_cad.values.grid import NerveGrid

RES = (16, 32)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _box_item(dims, n_points, seed):
    """Item arrays of a cadquery box: surface samples, GT from its 12 edges."""
    import cadquery as cq

    solid = cq.Workplane().box(*dims).val()
    verts, tris = solid.tessellate(0.01)
    verts = np.array([[p.x, p.y, p.z] for p in verts])
    pts = sample_surface(verts, np.array(tris), n_points, seed=seed)
    curves = []
    for e in solid.Edges():
        assert e.geomType() == "LINE"
        curves.append(Line(np.array(e.startPoint().toTuple()), np.array(e.endPoint().toTuple())))
    assert len(curves) == 12
    frame = Frame.from_points(pts)
    labels = build_labels(curves, frame, RES)
    arrays = dict(labels.arrays)
    arrays["points"] = frame.to_frame(pts).astype(np.float32)
    arrays["frame_center"] = frame.center
    arrays["frame_scale"] = np.float64(frame.scale)
    return arrays


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds")
    specs = {
        "boxA": ((3.0, 2.0, 1.0), "train"),
        "boxB": ((1.0, 1.5, 2.5), "train"),
        "boxC": ((2.0, 2.0, 1.2), "val"),
        "broken": ((1.0, 1.0, 1.0), "train"),
    }
    items = []
    for i, (iid, (dims, split)) in enumerate(specs.items()):
        status = "failed" if iid == "broken" else "ok"
        if status == "ok":
            np.savez(root / f"{iid}.npz", **_box_item(dims, 3000, i))
        items.append(
            {"id": iid, "source": f"{iid}.step", "status": status, "reason": "", "split": split}
        )
    (root / "manifest.json").write_text(json.dumps({"parameters": {}, "items": items}))
    return root


# -- metrics -------------------------------------------------------------------------------
def _grid(cubes, faces=None, points=None, r=8):
    cubes = np.asarray(cubes).reshape(-1, 3)
    faces = np.zeros(cubes.shape, bool) if faces is None else np.asarray(faces)
    points = np.zeros(cubes.shape, np.float32) if points is None else np.asarray(points)
    return NerveGrid(r, cubes, faces, points)


def test_grid_metrics_hand_case():
    gt = _grid(
        [[1, 1, 1], [2, 1, 1], [3, 1, 1], [4, 1, 1]],
        faces=[[0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0]],
    )
    # pred: 3 of 4 GT cubes + 1 wrong; one TP has a wrong flag; points off by 0.5 local
    pred = _grid(
        [[1, 1, 1], [2, 1, 1], [4, 1, 1], [5, 5, 5]],
        faces=[[0, 0, 0], [1, 0, 0], [0, 0, 0], [0, 0, 0]],
        points=[[0, 0, 0], [0.5, 0, 0], [0, 0, 0], [0, 0, 0]],
    )
    m = grid_metrics(pred, gt)
    assert m.n_tp == 3 and m.n_gt == 4 and m.n_pred == 4
    assert m.recall == pytest.approx(0.75)
    assert m.precision == pytest.approx(0.75)
    assert m.face_accuracy == pytest.approx(2 / 3)
    l = 2 / 8
    assert m.point_distance == pytest.approx((0.5 * l / 2) / 3)


def test_grid_metrics_empty_and_sum():
    gt = _grid([[0, 0, 0]])
    empty = _grid(np.zeros((0, 3), int))
    m = grid_metrics(empty, gt)
    assert m.recall == 0.0 and np.isnan(m.precision) and np.isnan(m.point_distance)
    assert m.to_json()["precision"] is None
    total = grid_counts(gt, gt) + grid_counts(empty, gt) + GridCounts()
    assert total.metrics().recall == pytest.approx(0.5)
    assert total.metrics().precision == pytest.approx(1.0)
    with pytest.raises(ValueError, match="resolutions"):
        grid_metrics(_grid([[0, 0, 0]], r=16), gt)


# -- data ----------------------------------------------------------------------------------
def test_signed_permutations_map_grid_exactly():
    """Permuting the GT grid equals voxelising the permuted curve (all 48 elements)."""
    assert len(set(SIGNED_PERMUTATIONS)) == 48
    t = np.linspace(0.0, 1.0, 150)
    pts = np.stack([0.8 * np.sin(7 * t), 0.7 * np.cos(5 * t), 0.85 * np.sin(3 * t + 1)], 1)
    pts += np.array([0.0013, -0.0021, 0.0007])  # keep off grid planes
    edges = np.stack([np.arange(149), np.arange(1, 150)], 1)
    grid = voxelize(pts, edges, 16)
    assert grid.faces.any(axis=0).all()
    for perm, signs in SIGNED_PERMUTATIONS:
        want = voxelize(pts[:, list(perm)] * np.array(signs), edges, 16)
        got = transform_grid(grid, perm, signs)
        np.testing.assert_array_equal(got.cubes, want.cubes)
        np.testing.assert_array_equal(got.faces, want.faces)
        np.testing.assert_allclose(got.points, want.points, atol=1e-5)


def test_dataset_splits_and_augmentation(tiny_dataset):
    assert [i for i, _ in list_items(tiny_dataset, "train")] == ["boxA", "boxB"]
    assert [i for i, _ in list_items(tiny_dataset, "val")] == ["boxC"]
    ds = NerveDataset(
        tiny_dataset,
        split="train",
        resolution=32,
        augment=True,
        min_points=1500,
        max_points=2000,
        seed=3,
    )
    a0, a1 = ds[0], ds[0]
    assert torch.equal(a0["points"], a1["points"])  # deterministic per (seed, epoch, index)
    assert 1500 <= a0["points"].shape[0] <= 2000
    ds.set_epoch(1)
    b0 = ds[0]
    assert not (
        a0["points"].shape == b0["points"].shape and torch.equal(a0["points"], b0["points"])
    )
    for item in (a0, b0):
        assert item["points"].abs().max() < 1.0
        # GT and points moved together: every GT curve point has cloud points near it
        gt = NerveGrid(32, item["cubes"].numpy(), item["faces"].numpy(), item["local"].numpy())
        d = torch.cdist(torch.from_numpy(gt.global_points()).float(), item["points"])
        assert float(d.amin(1).max()) < 2.5 * (2 / 32)
        assert item["faces"].shape == item["cubes"].shape
    plain = NerveDataset(tiny_dataset, split="val", resolution=32)
    assert plain[0]["points"].shape[0] == 3000
    with pytest.raises(NerveInputError, match="resolution"):
        NerveDataset(tiny_dataset, split="val", resolution=64)[0]
    with pytest.raises(NerveInputError, match="not a folder"):
        NerveDataset(tiny_dataset / "nope")


def test_partial_views_hide_the_far_side_and_its_gt(tiny_dataset):
    """view_probability 1, one view: a box shows at most one of each pair of opposite faces,
    the cloud is a subset of the item's, and the GT keeps only cubes next to seen points."""
    raw = NerveDataset(tiny_dataset, split="train", resolution=32).load(0)[1]
    full = NerveDataset(tiny_dataset, split="train", resolution=32)[0]
    rows = {tuple(p) for p in raw.tolist()}
    lo, hi = raw.min(0), raw.max(0)
    for epoch in range(4):
        ds = NerveDataset(tiny_dataset, split="train", resolution=32, augment=True,
                          rotations="none", min_points=3000, max_points=3000,
                          noise_probability=0.0, view_probability=1.0, max_views=1)
        ds.set_epoch(epoch)
        item = ds[0]
        pts = item["points"].numpy()
        assert len(pts) < len(raw) and {tuple(p) for p in pts.tolist()} <= rows
        for a in range(3):
            near_lo = int((pts[:, a] < lo[a] + 1e-4).sum())
            near_hi = int((pts[:, a] > hi[a] - 1e-4).sum())
            face = min(int((raw[:, a] < lo[a] + 1e-4).sum()), int((raw[:, a] > hi[a] - 1e-4).sum()))
            assert min(near_lo, near_hi) <= 0.05 * face, (epoch, a)  # the far face is gone
        cubes = item["cubes"].numpy()
        assert 0 < len(cubes) < len(full["cubes"])
        held = {tuple(c) for c in np.floor((pts + 1) * 16).astype(int)}
        for c in cubes:
            assert any((c[0] + i, c[1] + j, c[2] + k) in held
                       for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1))
    with pytest.raises(ValueError, match="view_probability"):
        NerveDataset(tiny_dataset, view_probability=1.5)


def test_noise_share_and_size(tiny_dataset):
    """noise_probability 0 keeps the cloud's own points; 1 moves every point, by ~sigma <= l/2."""
    raw = NerveDataset(tiny_dataset, split="train", resolution=32).load(0)[1]
    kw = dict(split="train", resolution=32, augment=True, rotations="none",
              min_points=2000, max_points=2000)
    rows = {tuple(p) for p in raw.tolist()}
    for epoch in range(4):
        clean = NerveDataset(tiny_dataset, noise_probability=0.0, **kw)
        clean.set_epoch(epoch)
        assert {tuple(p) for p in clean[0]["points"].tolist()} <= rows
    l = 2 / 32
    for epoch in range(4):
        noisy = NerveDataset(tiny_dataset, noise_probability=1.0, noise_max_cubes=0.5, **kw)
        noisy.set_epoch(epoch)
        moved = noisy[0]["points"]
        assert not {tuple(p) for p in moved.tolist()} & rows
        d = torch.cdist(moved, torch.from_numpy(raw)).amin(1)
        assert float(d.max()) < 5 * 0.5 * l


def test_any_rotation_revoxelises(tiny_dataset):
    ds = NerveDataset(
        tiny_dataset,
        split="val",
        resolution=16,
        augment=True,
        rotations="any",
        min_points=3000,
        max_points=3000,
        noise_probability=0.0,
    )
    item = ds[0]
    p = item["points"].numpy()
    assert np.allclose((p.max(0) - p.min(0)).max(), 1.8, atol=1e-4)  # frame refit
    pc = torch.unique(torch.floor((item["points"] + 1) / (2 / 16)).long(), dim=0)
    d = (item["cubes"][:, None, :] - pc[None]).abs().amax(-1).amin(1)
    assert int(d.max()) <= 1


# -- loss and overfit ----------------------------------------------------------------------
def test_loss_decreases_on_tiny_overfit(tiny_dataset):
    torch.manual_seed(0)
    cfg = NerveConfig(resolution=16, width=16)
    model = NerveNet(cfg)
    ds = NerveDataset(tiny_dataset, split="train", resolution=16, max_points=800)
    items = [ds[0]]
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    history = []
    for _ in range(20):
        opt.zero_grad()
        total = 0.0
        for it in items:
            out = model(it["points"], training_candidates(it["points"], it["cubes"], cfg))
            loss, parts = nerve_loss(out, it["cubes"], it["faces"], it["local"], resolution=16)
            assert parts["gt_missing"] == 0
            loss.backward()
            total += parts["loss"]
        opt.step()
        history.append(total)
    assert history[-1] < 0.5 * history[0], history


# -- checkpoints and the command -----------------------------------------------------------
def test_train_command_end_to_end_and_resume(tiny_dataset, tmp_path):
    ckpt, log = tmp_path / "m.pt", tmp_path / "log.jsonl"
    args = [
        "train",
        str(tiny_dataset),
        "-o",
        str(ckpt),
        "--resolution",
        "16",
        "--width",
        "16",
        "--epochs",
        "1",
        "--batch-size",
        "2",
        "--min-points",
        "400",
        "--max-points",
        "600",
        "--log",
        str(log),
    ]
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main([*args, "--json"]) == 0
    summary = json.loads(buf.getvalue())
    assert summary["epochs_done"] == 1 and summary["steps"] == 1 and summary["items"] == 2
    assert summary["stopped"] == "epochs" and summary["items_per_s"] > 0
    assert set(summary["val"]) >= {"recall", "precision", "face_accuracy", "point_distance"}
    data = load_checkpoint(ckpt)
    assert data["training"]["epoch"] == 1 and "optimizer" in data
    assert data["config"]["resolution"] == 16
    records = [json.loads(x) for x in log.read_text().splitlines()]
    assert [r["event"] for r in records] == ["start", "step", "epoch", "stop"]
    assert records[2]["val"]["n_gt"] > 0

    # resume to two epochs: continues from the saved epoch and step
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert (
            main([*args[:-2], "--epochs", "2", "--resume", str(ckpt), "--log", str(log),
                  "--schedule", "cosine", "--lr-final", "0.5", "--json"])
            == 0
        )
    summary = json.loads(buf.getvalue())
    steps = [json.loads(x) for x in log.read_text().splitlines() if '"step"' in x]
    rates = [r["lr"] for r in steps if r["event"] == "step"]
    assert rates == pytest.approx([1e-3, 0.75e-3])  # step 1 of 2 on the cosine from 1e-3 to 5e-4
    assert summary["epochs_done"] == 2 and summary["steps"] == 2 and summary["items"] == 2
    data2 = load_checkpoint(ckpt)
    assert len(data2["training"]["history"]) == 2
    assert not torch.equal(
        data["state_dict"]["convs.0.weight"], data2["state_dict"]["convs.0.weight"]
    )

    # a time budget of zero stops cleanly before the first batch and saves
    res = train(
        tiny_dataset,
        tmp_path / "t.pt",
        config=NerveConfig(resolution=16, width=8),
        options=TrainOptions(epochs=3, max_minutes=0.0, progress=False),
    )
    assert res.stopped == "time" and res.steps == 0
    assert load_checkpoint(tmp_path / "t.pt")["training"]["next_batch"] == 0

    # export: no optimizer, loads as a model, smaller than the checkpoint
    out = export_weights(ckpt, tmp_path / "ship.pt")
    shipped = load_checkpoint(out)
    assert "optimizer" not in shipped
    assert out.stat().st_size < ckpt.stat().st_size
    model = load_model(out)
    assert isinstance(model, NerveNet) and model.config.resolution == 16 and not model.training
    with pytest.raises(NerveInputError, match="optimizer"):
        train(tiny_dataset, tmp_path / "x.pt", options=TrainOptions(resume=str(out)))


def test_load_model_default_and_bad_files(tmp_path):
    model = load_model()
    assert isinstance(model, NerveNet) and model.config.resolution == DEFAULT_RESOLUTION
    assert 0.0 < model.threshold < 1.0 and 1 <= model.passes <= 4
    assert load_model(resolution=DEFAULT_RESOLUTION).config == model.config
    with pytest.raises(NerveInputError, match="no shipped model at resolution 48"):
        load_model(resolution=48)
    with pytest.raises(NerveInputError, match="trained at resolution"):
        load_model(DEFAULT_WEIGHTS, resolution=48)
    bad = tmp_path / "bad.pt"
    bad.write_text("not a model")
    with pytest.raises(NerveInputError, match="torch checkpoint"):
        load_model(bad)
    torch.save({"format": "other"}, tmp_path / "other.pt")
    with pytest.raises(NerveInputError, match="not a nerve-cad model"):
        load_model(tmp_path / "other.pt")


def test_train_cli_bad_input_is_one_line(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "nerve_cad",
            "train",
            str(tmp_path / "missing"),
            "-o",
            str(tmp_path / "m.pt"),
        ],
        capture_output=True,
        text=True,
        cwd=Path(__file__).resolve().parents[1],
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0
    assert proc.stderr.startswith("nerve-cad train:") and "not a folder" in proc.stderr
    assert not (tmp_path / "m.pt").exists()


@pytest.mark.parametrize(
    "flags, message",
    [(["--noise-share", "1.5"], "--noise-share"), (["--noise-max", "-1"], "--noise-max"),
     (["--view-share", "-0.1"], "--view-share"), (["--max-views", "0"], "--max-views")],
)
def test_train_cli_bad_noise_flags(tiny_dataset, tmp_path, flags, message):
    proc = subprocess.run(
        [sys.executable, "-m", "nerve_cad", "train", str(tiny_dataset), "-o",
         str(tmp_path / "m.pt"), *flags],
        capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1],
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and message in proc.stderr
    assert not (tmp_path / "m.pt").exists()


@pytest.mark.parametrize("procs", [1, 2])
def test_sigterm_stops_training_with_a_checkpoint(tiny_dataset, tmp_path, procs):
    """A `kill` (or a scheduler's stop) saves the checkpoint like Ctrl-C; --resume goes on.
    With --procs 2 the signal goes to the whole process group (as `timeout` or a batch
    system sends it), the helper process included."""
    import os
    import signal
    import subprocess
    import sys
    import time

    ckpt, log = tmp_path / "m.pt", tmp_path / "log.jsonl"
    cmd = [sys.executable, "-m", "nerve_cad", "train", str(tiny_dataset), "-o", str(ckpt),
           "--resolution", "16", "--width", "16", "--epochs", "1000", "--batch-size",
           str(procs), "--procs", str(procs), "--min-points", "400", "--max-points", "600",
           "--log", str(log), "--threads", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:  # wait for the first training step
        if log.exists() and '"event": "step"' in log.read_text():
            break
        time.sleep(0.5)
    else:
        proc.kill()
        pytest.fail("training did not start within 240 s")
    if procs == 1:
        proc.send_signal(signal.SIGTERM)
    else:
        os.killpg(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    # 130, or death by SIGINT (a shell shows both as 130): CPython ends a process by SIGINT
    # when a KeyboardInterrupt passed through certain C-level evaluation even though the CLI
    # caught it and returned 130 (seen once in CI; the message and checkpoint are the same).
    assert proc.returncode in (130, -signal.SIGINT), err
    assert "interrupted" in err and "Traceback" not in err
    stops = [json.loads(x) for x in log.read_text().splitlines() if '"stop"' in x]
    assert stops and stops[-1]["reason"] == "interrupted"
    assert load_checkpoint(ckpt)["training"]["epoch"] < 1000
    for _ in range(40):  # no helper left behind
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.25)
    else:
        pytest.fail("a process of the run is still there 10 s after it stopped")


def test_a_helper_killed_between_steps_stops_the_run_as_interrupted(tiny_dataset):
    """The helper gone (SIGKILL: the OOM killer, or a group signal that reached it first)
    while the trainer is between steps: the next step's send fails, and that must read as
    an interrupt (checkpoint saved, exit 130), not as a reader gone from stdout (exit 0)."""
    import os
    import signal

    from nerve_cad.model.loss import LossWeights
    from nerve_cad.model.parallel import GradientHelpers

    model = NerveNet(NerveConfig(resolution=16, width=16))
    data = NerveDataset(tiny_dataset, split="train", resolution=16, min_points=400,
                        max_points=600)
    helpers = GradientHelpers(model, data, 2, 1, LossWeights(), False)
    try:
        os.kill(helpers.procs[0].pid, signal.SIGKILL)
        helpers.procs[0].join(timeout=30)
        assert not helpers.procs[0].is_alive()
        with pytest.raises(KeyboardInterrupt, match="helper"):
            helpers.start(0, [[0]], 0.5)
    finally:
        helpers.close()


def test_export_chooses_threshold_on_val_and_the_model_uses_it(tiny_dataset, tmp_path):
    from nerve_cad.model.checkpoint import export_weights
    from nerve_cad.model.validate import choose_threshold

    ckpt = tmp_path / "m.pt"
    args = ["train", str(tiny_dataset), "-o", str(ckpt), "--resolution", "16", "--width", "16",
            "--epochs", "1", "--min-points", "400", "--max-points", "600",
            "--export", str(tmp_path / "ship.pt"), "--json"]
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(args) == 0
    exported = json.loads(buf.getvalue())["export"]
    assert exported["threshold"] in [row["threshold"] for row in exported["val"]]
    best = max(exported["val"], key=lambda row: row["f1"])
    assert exported["threshold"] == best["threshold"]
    shipped = load_checkpoint(tmp_path / "ship.pt")
    assert "optimizer" not in shipped and shipped["threshold"] == exported["threshold"]
    assert load_model(tmp_path / "ship.pt").threshold == exported["threshold"]
    # Without a recorded threshold a model predicts at 0.5.
    export_weights(ckpt, tmp_path / "plain.pt")
    assert load_model(tmp_path / "plain.pt").threshold == 0.5
    from nerve_cad.model.data import NerveDataset

    val = NerveDataset(tiny_dataset, split="val", resolution=16)
    t, table = choose_threshold(load_model(ckpt), val, thresholds=(0.2, 0.8))
    assert t in (0.2, 0.8) and len(table) == 2
    # test-time augmentation: the passes the threshold was chosen with travel in the file
    t2, table2 = choose_threshold(load_model(ckpt), val, thresholds=(0.2, 0.8), passes=3)
    assert t2 in (0.2, 0.8) and [r["threshold"] for r in table2] == [0.2, 0.8]
    assert load_model(tmp_path / "plain.pt").passes == 1
    export_weights(ckpt, tmp_path / "tta.pt", threshold=t2, passes=3)
    tta = load_model(tmp_path / "tta.pt")
    assert (tta.passes, tta.threshold) == (3, t2)


def test_cosine_schedule_decays_from_lr_to_the_final_share():
    from nerve_cad.model.train import TrainOptions, learning_rate

    cos = TrainOptions(lr=1e-3, schedule="cosine", lr_final=0.1)
    rates = [learning_rate(s, 100, cos) for s in range(0, 101)]
    assert rates[0] == pytest.approx(1e-3)
    assert rates[50] == pytest.approx(0.55e-3)
    assert rates[100] == pytest.approx(1e-4)
    assert all(a >= b for a, b in zip(rates[:-1], rates[1:], strict=True))
    assert learning_rate(500, 100, cos) == pytest.approx(1e-4)
    assert learning_rate(37, 100, TrainOptions(lr=3e-4)) == 3e-4
    with pytest.raises(ValueError, match="schedule"):
        learning_rate(0, 10, TrainOptions(schedule="step"))


# -- several folders, fine-tuning, bfloat16 ------------------------------------------------
def _one_item_folder(root: Path, iid: str, dims, split: str, seed: int) -> Path:
    root.mkdir()
    np.savez(root / f"{iid}.npz", **_box_item(dims, 3000, seed))
    entry = {"id": iid, "source": f"{iid}.step", "status": "ok", "reason": "", "split": split}
    (root / "manifest.json").write_text(json.dumps({"parameters": {}, "items": [entry]}))
    return root


def test_several_folders_are_weighed_by_repeats(tiny_dataset, tmp_path):
    other = _one_item_folder(tmp_path / "real", "plate", (4.0, 3.0, 0.5), "train", 7)
    ds = NerveDataset([other, tiny_dataset], split="train", resolution=16, repeats=[3, 1],
                      augment=True, min_points=400, max_points=600)
    assert [i for i, _ in ds.items] == ["plate"] * 3 + ["boxA", "boxB"]
    # each copy of a repeated item draws its own augmentation
    a, b = ds[0]["points"], ds[1]["points"]
    assert a.shape != b.shape or not torch.equal(a, b)
    with pytest.raises(ValueError, match="one repeat count"):
        NerveDataset([other, tiny_dataset], repeats=[2])


def test_init_fine_tunes_given_weights_on_two_folders(tiny_dataset, tmp_path):
    other = _one_item_folder(tmp_path / "real", "plate", (4.0, 3.0, 0.5), "val", 7)
    base = tmp_path / "base.pt"
    common = ["--resolution", "16", "--epochs", "1", "--min-points", "400",
              "--max-points", "600", "--threads", "1", "--json"]
    assert main(["train", str(tiny_dataset), "-o", str(base), "--width", "16", *common]) == 0
    tuned, log = tmp_path / "tuned.pt", tmp_path / "log.jsonl"
    code = main(["train", str(other), str(tiny_dataset), "--repeat", "2", "1", "--init",
                 str(base), "-o", str(tuned), "--precision", "bfloat16", "--log", str(log),
                 *common])
    assert code == 0
    start = json.loads(log.read_text().splitlines()[0])
    assert start["dataset"] == [str(other), str(tiny_dataset)]
    assert start["options"]["init"] == str(base) and start["options"]["repeats"] == [2, 1]
    # val: plate and boxC (both folders' val splits); train: boxA, boxB
    assert start["val_items"] == 2 and start["train_items"] == 2
    ck_base, ck_tuned = load_checkpoint(base), load_checkpoint(tuned)
    assert ck_tuned["config"]["width"] == 16  # the init's config, not the CLI default 128
    moved = [not torch.equal(ck_base["state_dict"][k], v)
             for k, v in ck_tuned["state_dict"].items()]
    assert any(moved) and ck_tuned["state_dict"].keys() == ck_base["state_dict"].keys()
    assert all(torch.isfinite(v).all() for v in ck_tuned["state_dict"].values())


def test_bfloat16_forward_matches_float32():
    """The autocast forward (training's --precision bfloat16) stays close to float32, and its
    gradients reach the float32 weights in float32."""
    torch.manual_seed(0)
    cfg = NerveConfig(resolution=16, width=16)
    model = NerveNet(cfg)
    pts = torch.rand(2000, 3) * 1.6 - 0.8
    ref = model(pts)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        low = model(pts)
    assert low.occupancy_logits.dtype == torch.float32
    torch.testing.assert_close(low.occupancy_logits, ref.occupancy_logits, atol=0.05, rtol=0.05)
    torch.testing.assert_close(low.position, ref.position, atol=0.05, rtol=0.05)
    low.occupancy_logits.sum().backward()
    grad = model.convs[0].weight.grad
    assert grad is not None and grad.dtype == torch.float32 and grad.abs().sum() > 0


def _cpu_flags() -> set[str]:
    """The CPU's feature flags as Linux lists them (a source apart from torch's own)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        pytest.skip("no /proc/cpuinfo to read the CPU's flags from (Linux only)")
    for line in text.splitlines():
        if line.startswith("flags"):
            return set(line.split(":", 1)[1].split())
    pytest.skip("/proc/cpuinfo lists no flags")


def test_precision_auto_follows_the_cpu_and_is_recorded(tiny_dataset, tmp_path, capsys):
    """--precision auto (the CLI's default) trains in bfloat16 where the CPU has AMX or
    AVX-512 BF16 and in float32 elsewhere (where bfloat16 is emulated, several times slower),
    and the summary and the log say which ran."""
    want = "bfloat16" if _cpu_flags() & {"amx_tile", "avx512_bf16"} else "float32"
    assert resolve_precision("auto", "cpu") == want
    assert [resolve_precision(p, "cpu") for p in ("float32", "bfloat16")] == ["float32",
                                                                                "bfloat16"]
    with pytest.raises(NerveInputError, match="precision must be one of"):
        resolve_precision("float16", "cpu")
    log = tmp_path / "log.jsonl"
    code = main(["train", str(tiny_dataset), "-o", str(tmp_path / "m.pt"), "--resolution", "16",
                 "--width", "16", "--epochs", "1", "--min-points", "400", "--max-points",
                 "600", "--threads", "1", "--log", str(log), "--json"])
    assert code == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["precision"] == want
    assert json.loads(log.read_text().splitlines()[0])["options"]["precision"] == want


def test_train_cli_refuses_bad_repeat_and_init_with_resume(tiny_dataset, tmp_path):
    for flags, message in ((["--repeat", "2", "1"], "--repeat"),
                           (["--init", "a.pt", "--resume", "b.pt"], "exclude each other")):
        proc = subprocess.run(
            [sys.executable, "-m", "nerve_cad", "train", str(tiny_dataset), "-o",
             str(tmp_path / "m.pt"), *flags],
            capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1],
        )
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.strip().count("\n") == 0 and message in proc.stderr
        assert not (tmp_path / "m.pt").exists()


def test_init_at_another_resolution(tiny_dataset, tmp_path):
    """A 16^3 model starts a 32^3 one: the init's weights and width, the asked resolution."""
    base, tuned = tmp_path / "base.pt", tmp_path / "tuned.pt"
    common = ["--epochs", "1", "--min-points", "400", "--max-points", "600", "--threads", "1",
              "--json"]
    assert main(["train", str(tiny_dataset), "-o", str(base), "--resolution", "16",
                 "--width", "16", *common]) == 0
    assert main(["train", str(tiny_dataset), "-o", str(tuned), "--init", str(base),
                 "--resolution", "32", *common]) == 0
    ck = load_checkpoint(tuned)
    assert ck["config"]["resolution"] == 32 and ck["config"]["width"] == 16


def test_detail_cubes_give_the_same_loss_and_gradients():
    """Training decodes position and orientation within one cube of the GT only
    (``forward(detail=...)``): the loss and every weight's gradient are those of the full
    forward; outside ``detail`` both are 0, inside equal; an empty ``detail`` leaves the
    occupancy unchanged."""
    from nerve_cad.model.sparse import dilate, linear_index

    model = load_model()
    arrays = _box_item((3.0, 2.0, 1.0), 16384, 0)
    pts = torch.from_numpy(arrays["points"])
    gt = torch.from_numpy(arrays["r32_cubes"]).long()
    faces = torch.from_numpy(arrays["r32_faces"])
    local = torch.from_numpy(arrays["r32_points"]).float()
    cand = training_candidates(pts, gt, model.config)
    near = dilate(linear_index(gt, 32), 32, 1)
    results = []
    for detail in (None, near):
        model.zero_grad()
        out = model(pts, cand, detail=detail)
        loss, _ = nerve_loss(out, gt, faces, local, resolution=32)
        loss.backward()
        results.append((out, float(loss.detach()), [p.grad.clone() for p in model.parameters()]))
    (full, loss_full, g_full), (part, loss_part, g_part) = results
    assert loss_part == pytest.approx(loss_full, rel=1e-5)
    given, _ = nerve_loss(part, gt, faces, local, resolution=32, near=near)
    assert float(given.detach()) == pytest.approx(loss_part, rel=1e-6)
    for a, b in zip(g_full, g_part, strict=True):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-6)
    inside = torch.isin(linear_index(part.cubes, 32), near)
    assert 0 < int(inside.sum()) < len(inside)
    torch.testing.assert_close(part.orientation_logits[inside], full.orientation_logits[inside])
    torch.testing.assert_close(part.position[inside], full.position[inside])
    assert not part.orientation_logits[~inside].any() and not part.position[~inside].any()
    with torch.no_grad():
        none = model(pts, cand, detail=torch.zeros(0, dtype=torch.long))
    torch.testing.assert_close(none.occupancy_logits, full.occupancy_logits.detach())
    assert not none.orientation_logits.any()


def test_two_processes_take_the_same_steps_as_one(tiny_dataset, tmp_path):
    """--procs 2: a helper process computes the gradients of half of each batch on the
    shared weights; the run's losses and final weights are the one-process run's (up to the
    order of float additions), and a run that resumes with the other process count goes on
    from the same place."""
    from nerve_cad.model.train import TrainOptions, train

    cfg = NerveConfig(resolution=16, width=16)
    common = dict(epochs=2, batch_size=2, min_points=400, max_points=600, threads=1, lr=1e-2,
                  repeats=(3,), progress=False)
    runs = {}
    for procs in (1, 2):
        out, log = tmp_path / f"p{procs}.pt", tmp_path / f"p{procs}.jsonl"
        result = train([tiny_dataset], out, config=cfg,
                       options=TrainOptions(procs=procs, log=str(log), **common))
        assert result.steps == 6 and result.items == 12 and result.stopped == "epochs"
        steps = [json.loads(x) for x in log.read_text().splitlines()]
        runs[procs] = ([s["loss"] for s in steps if s["event"] == "step"],
                       load_checkpoint(out)["state_dict"])
    (loss1, w1), (loss2, w2) = runs[1], runs[2]
    assert len(loss1) == 6 and loss2 == pytest.approx(loss1, rel=1e-4)
    assert loss1[0] != pytest.approx(loss1[-1], rel=1e-3)  # the weights did move
    for k, v in w1.items():
        torch.testing.assert_close(w2[k], v, rtol=1e-3, atol=1e-5)
    with pytest.raises(NerveInputError, match="procs"):
        train([tiny_dataset], tmp_path / "x.pt", config=cfg,
              options=TrainOptions(procs=3, **common))


def test_init_widens_a_narrower_model_and_refuses_to_narrow(tiny_dataset, tmp_path, capsys):
    """--init W --width N above the init's width trains the init's network widened to N."""
    base, wide, log = tmp_path / "base.pt", tmp_path / "wide.pt", tmp_path / "log.jsonl"
    common = ["--resolution", "16", "--epochs", "1", "--min-points", "400",
              "--max-points", "600", "--threads", "1", "--json"]
    assert main(["train", str(tiny_dataset), "-o", str(base), "--width", "8", *common]) == 0
    assert main(["train", str(tiny_dataset), "-o", str(wide), "--init", str(base),
                 "--width", "16", "--log", str(log), *common]) == 0
    ck = load_checkpoint(wide)
    assert ck["config"]["width"] == 16 and ck["state_dict"]["convs.0.weight"].shape[:2] == (16, 16)
    assert json.loads(log.read_text().splitlines()[0])["config"]["width"] == 16
    capsys.readouterr()
    assert main(["train", str(tiny_dataset), "-o", str(tmp_path / "n.pt"), "--init", str(wide),
                 "--width", "8", *common]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "narrowed" in err and "wide.pt" in err


def test_init_adds_the_position_input_and_trains_it(tiny_dataset, tmp_path):
    """--init W --position-input trains W's network with the position input added (its
    weights moved off zero), which the checkpoint, its export and the numpy loader keep;
    without --init the flag builds a network that reads it from the start."""
    from nerve_cad.model.infer import load_inference_model

    base, placed, fresh = tmp_path / "base.pt", tmp_path / "placed.pt", tmp_path / "fresh.pt"
    common = ["--resolution", "16", "--width", "8", "--epochs", "1", "--min-points", "400",
              "--max-points", "600", "--threads", "1", "--json"]
    assert main(["train", str(tiny_dataset), "-o", str(base), *common]) == 0
    assert not load_checkpoint(base)["config"].get("position_input", False)
    assert main(["train", str(tiny_dataset), "-o", str(placed), "--init", str(base),
                 "--position-input", *common]) == 0
    ck = load_checkpoint(placed)
    assert ck["config"]["position_input"] is True
    weight = ck["state_dict"]["encoder_position.weight"]
    assert weight.shape == (8, 3) and weight.abs().max() > 0
    exported = tmp_path / "placed_export.pt"
    export_weights(placed, exported, threshold=0.6, passes=1)
    net = load_inference_model(exported)
    assert net.config.position_input and np.allclose(net.encoder_position.T, weight.numpy())
    assert main(["train", str(tiny_dataset), "-o", str(fresh), "--position-input",
                 *common]) == 0
    assert load_checkpoint(fresh)["config"]["position_input"] is True


def test_neighbours_sets_the_encoders_k_and_init_weights_read_another(tiny_dataset, tmp_path,
                                                                      capsys):
    """--neighbours K builds a network that reads K neighbours; with --init the init's
    weights start a network that reads K (same shapes: the encoder pools over neighbours),
    and without it the init's k is kept; K below 2 is one line, exit 2."""
    from nerve_cad.model.infer import load_inference_model

    base, more, kept = tmp_path / "base.pt", tmp_path / "more.pt", tmp_path / "kept.pt"
    common = ["--resolution", "16", "--width", "8", "--epochs", "1", "--min-points", "400",
              "--max-points", "600", "--threads", "1", "--json"]
    assert main(["train", str(tiny_dataset), "-o", str(base), "--neighbours", "6",
                 *common]) == 0
    assert load_checkpoint(base)["config"]["k"] == 6
    assert main(["train", str(tiny_dataset), "-o", str(more), "--init", str(base),
                 "--neighbours", "12", *common]) == 0
    ck, start = load_checkpoint(more), load_checkpoint(base)
    assert ck["config"]["k"] == 12
    assert {k: v.shape for k, v in ck["state_dict"].items()} == \
        {k: v.shape for k, v in start["state_dict"].items()}
    exported = tmp_path / "more_export.pt"
    export_weights(more, exported, threshold=0.6, passes=1)
    assert load_inference_model(exported).config.k == 12
    assert main(["train", str(tiny_dataset), "-o", str(kept), "--init", str(more),
                 *common]) == 0
    assert load_checkpoint(kept)["config"]["k"] == 12
    capsys.readouterr()
    assert main(["train", str(tiny_dataset), "-o", str(tmp_path / "x.pt"), "--neighbours", "1",
                 *common]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--neighbours must be >= 2" in err
    assert not (tmp_path / "x.pt").exists()

"""Hostile and careless inputs (issue 16): each is refused in one line with exit 2 before any
work, or handled without losing or mixing data. Every case runs the real command."""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import REPO

from nerve_cad.cli import main

SCAN = REPO / "examples" / "scan.ply"
PART = REPO / "examples" / "part.step"
_BUILD = ["--resolution", "16", "--points", "512"]


def _one_line_refusal(capsys, argv, *needles):
    try:
        code = main(argv)
    except SystemExit as stop:  # argparse's refusal of a flag's value: also one line, 2
        code = stop.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.strip().count("\n") == 0 and "Traceback" not in err, err
    for n in needles:
        assert n in err, err
    return err


# -- outputs ---------------------------------------------------------------------------------
def test_extract_refuses_an_output_on_another_output_or_the_input(capsys, tmp_path):
    out = tmp_path / "x.step"
    _one_line_refusal(capsys, ["extract", str(SCAN), "-o", str(out), "--save-grid", str(out)],
                      "another output")
    assert not out.exists()
    scan = tmp_path / "scan.ply"
    shutil.copy(SCAN, scan)
    before = scan.read_bytes()
    _one_line_refusal(capsys, ["extract", str(scan), "-o", str(scan)], "the input scan")
    assert scan.read_bytes() == before


def test_full_disk_is_one_line():
    """/dev/full fails every write with ENOSPC, as a full disk does."""
    if not Path("/dev/full").exists():
        pytest.fail("/dev/full is needed to simulate a full disk")
    with open("/dev/full", "w") as full:
        proc = subprocess.run([sys.executable, "-m", "nerve_cad", "inspect", str(PART), "--json"],
                              cwd=REPO, stdout=full, stderr=subprocess.PIPE, text=True,
                              timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and "No space left" in proc.stderr


# -- build-dataset ---------------------------------------------------------------------------
def _part(path: Path, size: float) -> Path:
    import cadquery as cq

    path.parent.mkdir(parents=True, exist_ok=True)
    cq.exporters.export(cq.Workplane().box(size, 1.0, 0.5).edges("|Z").fillet(0.1),
                        str(path))
    return path


def _manifest(out: Path) -> dict:
    return {i["id"]: i for i in json.loads((out / "manifest.json").read_text())["items"]}


def test_colliding_ids_stay_apart_and_changed_sources_are_rebuilt(tmp_path):
    a = _part(tmp_path / "a" / "foo.step", 2.0)
    b = _part(tmp_path / "b" / "foo.step", 3.0)
    c = _part(tmp_path / "c" / "foo_2.step", 4.0)
    out = tmp_path / "out"
    assert main(["build-dataset", str(a), str(b), str(c), "-o", str(out), *_BUILD]) == 0
    items = _manifest(out)
    assert {k: v["source"] for k, v in items.items()} == {
        "foo": str(a), "foo_3": str(b), "foo_2": str(c)}
    for iid, entry in items.items():
        with np.load(out / f"{iid}.npz") as z:
            assert str(z["source"]) == entry["source"]
            assert str(z["source_sha256"]) == entry["source_sha256"]
    # b replaced by another part: rebuilt; the others skipped
    _part(b, 5.0)
    assert main(["build-dataset", str(a), str(b), str(c), "-o", str(out), *_BUILD]) == 0
    status = {k: v["status"] for k, v in _manifest(out).items()}
    assert status == {"foo": "skipped", "foo_3": "ok", "foo_2": "skipped"}


def test_other_parameters_into_a_built_folder_are_refused(capsys, tmp_path):
    a = _part(tmp_path / "a.step", 2.0)
    out = tmp_path / "out"
    assert main(["build-dataset", str(a), "-o", str(out), *_BUILD]) == 0
    before = (out / "a.npz").read_bytes()
    _one_line_refusal(capsys, ["build-dataset", str(a), "-o", str(out), "--resolution", "16",
                               "--points", "600"], "other parameters", "points 512 -> 600",
                      "--rebuild")
    assert (out / "a.npz").read_bytes() == before
    # a new split alone is no conflict; --rebuild accepts new parameters
    assert main(["build-dataset", str(a), "-o", str(out), *_BUILD, "--split", "0", "1", "0"]) == 0
    assert main(["build-dataset", str(a), "-o", str(out), "--resolution", "16", "--points",
                 "600", "--rebuild"]) == 0
    with np.load(out / "a.npz") as z:
        assert z["points"].shape == (600, 3)


def test_a_second_build_into_a_locked_folder_is_refused(capsys, tmp_path):
    a = _part(tmp_path / "a.step", 2.0)
    out = tmp_path / "out"
    out.mkdir()
    with open(out / ".build.lock", "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)  # as a running build holds it
        _one_line_refusal(capsys, ["build-dataset", str(a), "-o", str(out), *_BUILD],
                          "another build-dataset")
    assert not list(out.glob("*.npz"))


@pytest.mark.parametrize("flags, needle", [
    (["--noise", "inf"], "noise"), (["--noise", "nan"], "noise"),
    (["--split", "nan", "0.5", "0.5"], "split"), (["--timeout", "nan"], "--timeout"),
    (["--workers", "-3"], "--workers"),
])
def test_build_dataset_refuses_bad_numbers(capsys, tmp_path, flags, needle):
    _one_line_refusal(capsys, ["build-dataset", str(PART), "-o", str(tmp_path / "o"),
                               *_BUILD, *flags], needle)
    assert not list((tmp_path / "o").glob("*.npz"))


def test_build_dataset_caps_workers_at_the_models(tmp_path):
    from nerve_cad.pool import cap_workers

    assert cap_workers(100000, 1) == 1
    assert cap_workers(300, 10**6) <= 2 * (os.cpu_count() or 1)
    assert main(["build-dataset", str(PART), "-o", str(tmp_path / "o"), *_BUILD,
                 "--workers", "100000"]) == 0


# -- train, models, manifests ----------------------------------------------------------------
@pytest.mark.parametrize("flags, needle", [
    (["--lr", "inf"], "--lr"), (["--lr", "nan"], "--lr"), (["--threads", "-1"], "--threads"),
    (["--device", "bogus"], "--device"), (["--workers", "-3"], "--workers"),
    (["--max-minutes", "nan"], "--max-minutes"),
])
def test_train_refuses_bad_options_before_work(capsys, tmp_path, flags, needle):
    _one_line_refusal(capsys, ["train", str(tmp_path), "-o", str(tmp_path / "m.pt"), *flags],
                      needle)
    assert not (tmp_path / "m.pt").exists()


def _shipped() -> dict:
    from nerve_cad.model import DEFAULT_WEIGHTS

    return torch.load(DEFAULT_WEIGHTS, weights_only=True)


def _bad_nan(ck):
    key = next(iter(ck["state_dict"]))
    ck["state_dict"][key] = torch.full_like(ck["state_dict"][key], float("nan"))


@pytest.mark.parametrize("edit, needle", [
    (_bad_nan, "non-finite weights"),
    (lambda ck: ck.update(passes=99), "passes 99"),
    (lambda ck: ck.update(passes="four"), "passes 'four'"),
    (lambda ck: ck.update(threshold="high"), "threshold 'high'"),
    (lambda ck: ck["config"].update(resolution=2048), "resolution 2048"),
    (lambda ck: ck["config"].update(width=42), "does not fit"),
])
def test_bad_model_files_are_refused_naming_the_model(capsys, tmp_path, edit, needle):
    ck = _shipped()
    edit(ck)
    bad = tmp_path / "bad.pt"
    torch.save(ck, bad)
    out = tmp_path / "x.step"
    err = _one_line_refusal(capsys, ["extract", str(SCAN), "-o", str(out), "--model", str(bad)],
                            needle)
    assert str(bad) in err and not out.exists()


@pytest.mark.parametrize("iid", ["../x", "/abs/path", "a/b", ".."])
def test_manifest_ids_that_leave_the_folder_are_refused(capsys, tmp_path, iid):
    ds = tmp_path / "ds"
    ds.mkdir()
    (ds / "manifest.json").write_text(json.dumps({"items": [
        {"id": iid, "status": "ok", "split": "test"}]}))
    _one_line_refusal(capsys, ["evaluate", str(ds), "--oracle-only", "--png-dir",
                               str(tmp_path / "png")], "not a plain file name")
    assert not (tmp_path / "x.png").exists() and not list((tmp_path / "png").glob("*"))


# -- ABC files -------------------------------------------------------------------------------
_LAUGHS = "a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + "".join(
    f"{b}: &{b} [{', '.join(['*' + a] * 9)}]\n"
    for a, b in zip("abcdefgh", "bcdefghi", strict=True))


def test_yaml_alias_bomb_is_refused_at_once(capsys, tmp_path):
    bomb = tmp_path / "00000001_0123456789abcdef01234567_features_000.yml"
    bomb.write_text(_LAUGHS + "curves: *i\n")
    _one_line_refusal(capsys, ["inspect", str(bomb)], "anchors and aliases")
    obj = tmp_path / "00000001_0123456789abcdef01234567_trimesh_000.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    out = tmp_path / "out"
    assert main(["build-dataset", str(tmp_path), "-o", str(out), *_BUILD]) == 1
    assert "anchors and aliases" in _manifest(out)["00000001"]["reason"]


def test_an_obj_too_small_for_the_yaml_indices_is_refused(abc_dir, tmp_path):
    from conftest import abc_file

    feats = abc_file("00004494", "features")
    (tmp_path / feats.name).symlink_to(feats)
    obj = abc_file("00004494", "trimesh").read_text().splitlines()
    kept = [ln for ln in obj if ln.startswith("v ")][:10] + ["f 1 2 3"]
    (tmp_path / abc_file("00004494", "trimesh").name).write_text("\n".join(kept) + "\n")
    out = tmp_path / "out"
    assert main(["build-dataset", str(tmp_path), "-o", str(out), *_BUILD]) == 1
    reason = _manifest(out)["00004494"]["reason"]
    assert "has 10 vertices" in reason and "not of the same model" in reason
    assert not (out / "00004494.npz").exists()


# -- point files and scans -------------------------------------------------------------------
def test_forged_point_files_are_one_line(capsys, tmp_path):
    huge = tmp_path / "huge.npy"
    with open(huge, "wb") as fh:
        np.lib.format.write_array_header_1_0(
            fh, {"descr": "<f8", "fortran_order": False, "shape": (10**12, 3)})
        fh.write(b"\0" * 240)
    _one_line_refusal(capsys, ["inspect", str(huge)], "truncated or forged")
    pcd = tmp_path / "neg.pcd"
    pcd.write_bytes(b"VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
                    b"WIDTH 3\nHEIGHT 1\nPOINTS -3\nDATA binary\n" + b"\0" * 36)
    _one_line_refusal(capsys, ["inspect", str(pcd)], "-3 points")


def test_a_scan_too_small_for_the_kernel_is_refused_up_front(capsys, tmp_path):
    from converters.points import load_points, save_points

    tiny = tmp_path / "tiny.npy"
    save_points(load_points(SCAN).points * 1e-30, tiny)
    out = tmp_path / "x.step"
    _one_line_refusal(capsys, ["extract", str(tiny), "-o", str(out)], "scale the scan up")
    assert not out.exists()
    _one_line_refusal(capsys, ["extract", str(SCAN), "-o", str(out), "--points", "200000000"],
                      "--points")


# -- output paths checked before the work ----------------------------------------------------
def test_outputs_are_checked_before_any_work(capsys, tmp_path):
    (tmp_path / "dir.pt").mkdir()
    ds = tmp_path  # no dataset needed: the outputs are refused first
    _one_line_refusal(capsys, ["train", str(ds), "-o", str(tmp_path / "dir.pt")], "is a folder")
    _one_line_refusal(capsys, ["train", str(ds), "-o", str(tmp_path / "m.pt"), "--log",
                               str(tmp_path / "nodir" / "x.jsonl")], "does not exist")
    _one_line_refusal(capsys, ["train", str(ds), "-o", str(tmp_path / "m.pt"), "--export",
                               str(tmp_path / "nodir" / "w.pt")], "does not exist")
    (tmp_path / "file").write_text("x")
    _one_line_refusal(capsys, ["synth", "-n", "1", "-o", str(tmp_path / "file" / "sub")],
                      "cannot create")
    _one_line_refusal(capsys, ["build-dataset", str(PART), "-o", str(tmp_path / "file")],
                      "not a folder")


def test_a_killed_writers_temp_file_is_removed_by_the_next_run(tmp_path):
    out = tmp_path / "x.step"
    stale = tmp_path / ".x.step.999999-deadbeef.tmp"  # pid 999999: gone
    stale.write_bytes(b"ISO-10303-21; partial")
    other = tmp_path / ".y.step.999999-deadbeef.tmp"  # another output's: not ours to touch
    other.write_bytes(b"partial")
    assert main(["extract", str(SCAN), "-o", str(out), "--passes", "1"]) == 0
    assert out.is_file() and not stale.exists() and other.exists()


# -- one item validator for curves, train and evaluate ---------------------------------------
def _damaged(src: Path, dst: Path, edit) -> Path:
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files}
    edit(arrays)
    np.savez(dst, **arrays)
    return dst


@pytest.fixture(scope="module")
def good_item(tmp_path_factory):
    out = tmp_path_factory.mktemp("item")
    assert main(["build-dataset", str(PART), "-o", str(out), *_BUILD]) == 0
    return out / "part.npz"


def _nan_point(a):
    a["points"] = a["points"].copy()
    a["points"][3, 1] = np.nan


@pytest.mark.parametrize("edit, needle", [
    (lambda a: a.update(points=a["points"] * 1e30), "outside the frame"),
    (_nan_point, "non-finite"),
    (lambda a: a.update(points=a["points"][:, :2]), "(N, 3)"),
    (lambda a: a.update(r16_cubes=a["r16_cubes"] + 100), "outside [0, 16)"),
    (lambda a: a.update(r16_cubes=a["r16_cubes"].astype(str)), "integers"),
    (lambda a: a.update(r16_faces=a["r16_faces"][:-1]), "faces"),
    (lambda a: a.update(gt_edges=a["gt_edges"] + 10**6), "gt_edges"),
])
def test_damaged_items_are_refused_by_curves_train_and_evaluate(capsys, tmp_path, good_item,
                                                                edit, needle):
    ds = tmp_path / "ds"
    ds.mkdir()
    bad = _damaged(good_item, ds / "part.npz", edit)
    (ds / "manifest.json").write_text(json.dumps({"items": [
        {"id": "part", "status": "ok", "split": "train"}]}))
    out = tmp_path / "c.step"
    _one_line_refusal(capsys, ["curves", str(bad), "-o", str(out)], needle, str(bad))
    assert not out.exists()
    _one_line_refusal(capsys, ["train", str(ds), "-o", str(tmp_path / "m.pt"), "--resolution",
                               "16", "--width", "8", "--epochs", "1"], needle)
    assert not (tmp_path / "m.pt").exists()
    assert main(["evaluate", str(ds), "--split", "train", "--oracle-only", "-r", "16"]) == 1
    assert needle in capsys.readouterr().out


def test_a_bad_frame_is_refused_where_it_is_used(capsys, tmp_path, good_item):
    bad = _damaged(good_item, tmp_path / "part.npz",
                   lambda a: a.update(frame_scale=np.ones(3)))
    _one_line_refusal(capsys, ["curves", str(bad), "-o", str(tmp_path / "c.step")],
                      "frame_scale must be one positive number")


def test_a_truncated_item_is_one_line(capsys, tmp_path, good_item):
    bad = tmp_path / "part.npz"
    bad.write_bytes(good_item.read_bytes()[:300])
    _one_line_refusal(capsys, ["curves", str(bad), "-o", str(tmp_path / "c.step")],
                      "not a readable .npz")


# -- a disk that fills up --------------------------------------------------------------------
def _run_limited(args, kib: int):
    """Run the command where writes past ``kib`` KiB per file fail with EFBIG, as a full
    disk's ENOSPC would (RLIMIT_FSIZE, SIGXFSZ ignored)."""
    import resource
    import signal

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (kib * 1024, kib * 1024))

    return subprocess.run([sys.executable, "-m", "nerve_cad", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=600, preexec_fn=limit)


def test_synth_stops_on_a_write_error_instead_of_redrawing(tmp_path):
    proc = _run_limited(["synth", "-n", "2", "-o", tmp_path / "corpus", "--seed", "5"], 8)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and "cannot write part" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_checkpoint_that_cannot_be_written_is_one_line(tmp_path):
    ds = tmp_path / "ds"
    ds.mkdir()
    assert main(["build-dataset", str(PART), "-o", str(ds), *_BUILD, "--split", "1", "0",
                 "0"]) == 0
    out = tmp_path / "m.pt"
    proc = _run_limited(["train", ds, "-o", out, "--resolution", "16", "--width", "32",
                         "--epochs", "1", "--min-points", "256", "--max-points", "512"], 64)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and "cannot write the checkpoint" in proc.stderr
    assert not out.exists() and not list(tmp_path.glob(".m.pt.*"))


@pytest.mark.parametrize("flags", [["--step", "1e-9"], ["--resolution", "1000000000"]])
def test_roundtrip_refuses_samplings_that_cannot_fit(capsys, flags):
    _one_line_refusal(capsys, ["roundtrip", str(PART), str(PART), *flags], "would not fit")


def test_garbage_and_refused_pickles_as_model_files_are_one_line(capsys, tmp_path):
    import pickle

    class Evil:
        def __reduce__(self):
            return (os.system, ("echo pwned",))

    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(os.urandom(2048))
    evil = tmp_path / "evil.pt"
    torch.save({"format": "nerve-cad-model", "x": Evil()}, evil, pickle_module=pickle)
    for bad in (garbage, evil):
        _one_line_refusal(capsys, ["extract", str(SCAN), "-o", str(tmp_path / "x.step"),
                                   "--model", str(bad)], "not a readable torch checkpoint",
                          str(bad))

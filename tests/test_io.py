"""nerve_cad.io.atomic_path: temp file beside the target, replaced on success, gone on error."""

from __future__ import annotations

import os
import stat

import numpy as np
import pytest

from nerve_cad.io import atomic_path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_success_replaces_target_and_leaves_no_temp(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    with atomic_path(target) as tmp:
        assert tmp.parent == tmp_path and tmp != target and tmp.exists()
        assert target.read_text() == "old"  # not touched while the block runs
        tmp.write_text("new")
    assert target.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


def test_error_keeps_old_file_and_removes_temp(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]
    with pytest.raises(KeyboardInterrupt):  # an interrupt cleans up too
        with atomic_path(tmp_path / "new.txt") as tmp:
            raise KeyboardInterrupt
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


def test_default_mode_is_what_open_gives(tmp_path):
    with open(tmp_path / "plain.txt", "w") as fh:
        fh.write("x")
    with atomic_path(tmp_path / "atomic.txt") as tmp:
        with open(tmp, "w") as fh:
            fh.write("x")
    assert _mode(tmp_path / "atomic.txt") == _mode(tmp_path / "plain.txt")
    assert _mode(tmp_path / "atomic.txt") == 0o666 & ~_umask()


def test_explicit_mode(tmp_path):
    for mode in (0o600, 0o644):
        target = tmp_path / f"m{mode:o}.bin"
        with atomic_path(target, mode=mode) as tmp:
            tmp.write_bytes(b"\0")
        assert _mode(target) == mode


def test_writers_through_handle_and_name(tmp_path):
    a = np.arange(6, dtype=np.int32).reshape(2, 3)
    with atomic_path(tmp_path / "a.npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, a=a)
    with np.load(tmp_path / "a.npz") as z:
        assert np.array_equal(z["a"], a)
    with atomic_path(tmp_path / "b.npy") as tmp:
        os.replace(_write_elsewhere(tmp_path, a), tmp)  # the block may replace the temp file
    assert np.array_equal(np.load(tmp_path / "b.npy"), a)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz", "b.npy"]


def _write_elsewhere(folder, a):
    p = folder / "scratch.npy"
    np.save(p, a)
    return p


def test_missing_folder_raises_before_the_block(tmp_path):
    ran = []
    with pytest.raises(FileNotFoundError):
        with atomic_path(tmp_path / "nope" / "out.txt"):
            ran.append(1)
    assert ran == []


def test_two_writers_get_distinct_temps(tmp_path):
    target = tmp_path / "out.txt"
    with atomic_path(target) as t1, atomic_path(target) as t2:
        assert t1 != t2
        t1.write_text("first")
        t2.write_text("second")
    assert target.read_text() == "first"  # the outer block finishes last
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


def test_atomic_open_text_binary_and_errors(tmp_path):
    import json

    from nerve_cad.io import atomic_open

    with atomic_open(tmp_path / "a.json", fsync=True) as fh:
        json.dump({"é": 1}, fh)
    assert json.loads((tmp_path / "a.json").read_text(encoding="utf-8")) == {"é": 1}
    with atomic_open(tmp_path / "b.txt", newline="\n") as fh:
        fh.write("x\ny\n")
    assert (tmp_path / "b.txt").read_bytes() == b"x\ny\n"
    with atomic_open(tmp_path / "c.bin", "wb", file_mode=0o640) as fh:
        fh.write(b"\1\2")
    assert (tmp_path / "c.bin").read_bytes() == b"\1\2" and _mode(tmp_path / "c.bin") == 0o640
    with pytest.raises(OSError):
        with atomic_open(tmp_path / "a.json") as fh:
            fh.write("half")
            raise OSError("disk full")
    assert json.loads((tmp_path / "a.json").read_text(encoding="utf-8")) == {"é": 1}
    with pytest.raises(ValueError, match="mode"):
        with atomic_open(tmp_path / "d.txt", "a"):
            pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "b.txt", "c.bin"]


def test_remove_stale_temps_keeps_live_writers(tmp_path):
    import subprocess
    import sys

    from nerve_cad.io import remove_stale_temps

    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    gone = int(dead.stdout)
    (tmp_path / f".a.npz.{gone}.tmp").write_bytes(b"old style, writer gone")
    (tmp_path / f".b.npz.{gone}-0123abcd.tmp").write_bytes(b"writer gone")
    (tmp_path / ".c.npz.notapid.tmp").write_bytes(b"not ours")
    (tmp_path / "d.npz").write_bytes(b"a real file")
    with atomic_path(tmp_path / "e.npz") as live:
        removed = remove_stale_temps(tmp_path)
        assert live.exists()  # this process is alive: its temp stays
    assert sorted(p.name for p in removed) == [f".a.npz.{gone}.tmp", f".b.npz.{gone}-0123abcd.tmp"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [".c.npz.notapid.tmp", "d.npz", "e.npz"]

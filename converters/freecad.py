"""Import check through FreeCAD: does a STEP file open in FreeCAD, and what edges come back?

:func:`freecad_import` runs a small script in ``freecadcmd`` (FreeCAD's console program) in a
subprocess, so a FreeCAD crash cannot take the caller down: ``Import.insert`` (what File >
Import does) into a new document, or ``Part.read``. The script reports the edges of all
``Part::Feature`` objects by curve type (``edge.Curve.__class__.__name__``: ``Line``,
``Circle``, ``Ellipse``, ``BSplineCurve``...) as JSON through a temp file, since
freecadcmd's own stdout is noisy. The STEP path is never passed on freecadcmd's command
line (freecadcmd would open it itself, before the script runs).

FreeCAD runs with ``HOME`` pointed at a fresh temp folder, so concurrent checks do not
share (and rewrite) one user configuration.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

from nerve_cad.errors import NerveInputError

__all__ = ["freecad_import", "find_freecadcmd", "FreeCADNotFoundError", "IMPORT_METHODS"]

#: ``insert``: ``Import.insert(path, doc)`` (FreeCAD's File > Import); ``read``: ``Part.read``.
IMPORT_METHODS = ("insert", "read")

_SCRIPT = r"""
import json, traceback
_p = json.loads(__PARAMS__)
_r = {"method": _p["method"], "objects": 0, "edges": 0, "vertices": 0, "types": {},
      "type_ids": {}, "error": None}
try:
    import FreeCAD
    import Part
    if _p["method"] == "insert":
        import Import
        _doc = FreeCAD.newDocument("nervecad_check")
        Import.insert(_p["step"], _doc.Name)
        _shapes = [o.Shape for o in _doc.Objects
                   if o.isDerivedFrom("Part::Feature") and not o.Shape.isNull()]
    else:
        _shapes = [Part.read(_p["step"])]
    _r["objects"] = len(_shapes)
    for _s in _shapes:
        _r["vertices"] += len(_s.Vertexes)
        for _e in _s.Edges:
            _c = _e.Curve
            _n = _c.__class__.__name__
            _r["types"][_n] = _r["types"].get(_n, 0) + 1
            _t = getattr(_c, "TypeId", _n)
            _r["type_ids"][_t] = _r["type_ids"].get(_t, 0) + 1
            _r["edges"] += 1
except Exception:
    _r["error"] = traceback.format_exc(limit=4)
with open(_p["out"], "w") as _fh:
    json.dump(_r, _fh)
"""


class FreeCADNotFoundError(RuntimeError):
    """``freecadcmd`` is not installed (Debian/Ubuntu package ``freecad-python3``)."""


def find_freecadcmd(executable: str | os.PathLike | None = None) -> str:
    """Path of the FreeCAD console program.

    Raises:
        FreeCADNotFoundError: not found on PATH (or ``executable`` does not exist).
    """
    if executable is not None:
        exe = shutil.which(os.fspath(executable))
        if exe is None:
            raise FreeCADNotFoundError(f"{executable}: no such FreeCAD console program")
        return exe
    for name in ("freecadcmd", "FreeCADCmd"):
        exe = shutil.which(name)
        if exe is not None:
            return exe
    raise FreeCADNotFoundError(
        "freecadcmd not found on PATH; install FreeCAD's console program "
        "(Debian/Ubuntu: apt-get install freecad-python3)"
    )


def _tail(text: str, n: int = 20) -> str:
    return "\n".join(text.strip().splitlines()[-n:])


def freecad_import(
    step_path: str | os.PathLike,
    *,
    method: str = "insert",
    timeout: float = 120.0,
    executable: str | os.PathLike | None = None,
) -> dict:
    """Import a STEP file in FreeCAD (a ``freecadcmd`` subprocess) and count its edges.

    Args:
        step_path: the STEP file.
        method: ``"insert"`` (``Import.insert`` into a new document, as File > Import) or
            ``"read"`` (``Part.read``).
        timeout: seconds before the subprocess is killed.
        executable: the FreeCAD console program; default ``freecadcmd`` on PATH.

    Returns:
        dict with ``method``; ``ok`` (the script finished without a Python error and FreeCAD
        exited with status 0); ``crashed`` (FreeCAD died: a signal, or a non-zero exit
        before the script's report); ``returncode``; ``signal`` (e.g. ``"SIGSEGV"`` when
        FreeCAD reported or died of one, else None); ``timed_out``; ``objects`` (Part
        features, or 1 for ``read``); ``edges``; ``vertices``; ``types`` ({curve class
        name: count}); ``type_ids`` ({TypeId: count}); ``error`` (the script's Python
        traceback, or None); ``output_tail`` (last lines of FreeCAD's console output).

    Raises:
        NerveInputError: ``step_path`` is missing or not a file.
        ValueError: unknown ``method``.
        FreeCADNotFoundError: ``freecadcmd`` is not installed.
    """
    # one subprocess's life: write the script, run it under a deadline, read its verdict
    if method not in IMPORT_METHODS:
        raise ValueError(f"unknown FreeCAD import method {method!r}; use one of {IMPORT_METHODS}")
    step = Path(step_path)
    if not step.is_file():
        raise NerveInputError(step, "no such STEP file; check the path")
    exe = find_freecadcmd(executable)
    result = {
        "method": method,
        "ok": False,
        "crashed": False,
        "returncode": None,
        "signal": None,
        "timed_out": False,
        "objects": 0,
        "edges": 0,
        "vertices": 0,
        "types": {},
        "type_ids": {},
        "error": None,
        "output_tail": "",
    }
    with tempfile.TemporaryDirectory(prefix="nerve-cad-freecad-") as tmp:
        out = Path(tmp) / "result.json"
        script = Path(tmp) / "check.py"
        params = json.dumps({"step": str(step.resolve()), "out": str(out), "method": method})
        script.write_text(_SCRIPT.replace("__PARAMS__", repr(params)))
        home = Path(tmp) / "home"
        home.mkdir()
        env = dict(
            os.environ,
            HOME=str(home),
            XDG_CONFIG_HOME=str(home / ".config"),
            XDG_DATA_HOME=str(home / ".local/share"),
            XDG_CACHE_HOME=str(home / ".cache"),
        )
        code = f"exec(open({str(script)!r}).read())"
        try:
            proc = subprocess.run(
                [exe, "-c", code],
                stdin=subprocess.DEVNULL,
                capture_output=True,
                text=True,
                errors="replace",
                timeout=timeout,
                env=env,
                cwd=tmp,
            )
        except subprocess.TimeoutExpired as err:
            result["timed_out"] = True
            text = (err.stdout or "") + (err.stderr or "")
            if isinstance(text, bytes):
                text = text.decode(errors="replace")
            result["output_tail"] = _tail(text)
            result["error"] = f"freecadcmd timed out after {timeout:g} s"
            return result
        text = proc.stdout + proc.stderr
        result["returncode"] = proc.returncode
        result["output_tail"] = _tail(text)
        if proc.returncode < 0:
            try:
                result["signal"] = signal.Signals(-proc.returncode).name
            except ValueError:
                result["signal"] = f"signal {-proc.returncode}"
        elif "Program received signal SIGSEGV" in text:
            result["signal"] = "SIGSEGV"  # FreeCAD's handler prints this, then exits non-zero
        report = None
        if out.is_file():
            try:
                report = json.loads(out.read_text())
            except json.JSONDecodeError:
                report = None
        if report is not None:
            for key in ("objects", "edges", "vertices", "types", "type_ids", "error"):
                result[key] = report[key]
        result["crashed"] = proc.returncode != 0 and (
            report is None or result["signal"] is not None
        )
        result["ok"] = proc.returncode == 0 and report is not None and report["error"] is None
        if report is None and not result["crashed"]:
            result["error"] = "freecadcmd exited without the script's report"
    return result

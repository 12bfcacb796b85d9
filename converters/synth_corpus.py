"""A synthetic corpus on disk: ``nerve_cad.data.synth`` parts written in ABC's layout.

The library side of ``nerve-cad synth`` (the command parses, prints and reports): part i of
a corpus is drawn from the seed, the mix and i alone and written to DIR/{i:08d}/ as ABC
writes a model (STEP, features YAML, OBJ; ``converters.abc.write``); each try of a part runs
in a worker process that is killed past a time limit, and a failed, crashed or timed-out
try is redrawn from the next attempt (still deterministic: the attempt is part of the
draw's seed). DIR/synth_manifest.jsonl keeps each part's record. Here, not in nerve_cad,
because it composes the part generator with a foreign format's writer (docs/design.md).
"""

from __future__ import annotations

import json
import os
from collections import Counter
from collections.abc import Callable
from pathlib import Path

from nerve_cad.errors import NerveInputError

__all__ = [
    "build_try",
    "build_corpus",
    "bin_label",
    "bin_of",
    "SHARP_COUNT_BINS",
    "PART_TIMEOUT_S",
    "MAX_TRIES",
    "MAX_TIMEOUTS",
    "MANIFEST_NAME",
]

#: Lower edges of the bins of parts by sharp-curve count (last bin open).
SHARP_COUNT_BINS = (0, 10, 25, 50, 100, 200)
#: Default --part-timeout: seconds one try of a part may take (a part takes about 1 s).
PART_TIMEOUT_S = 120.0
#: Tries (draws, each with its write) of one part before it is reported failed.
MAX_TRIES = 24
#: Timed-out tries of one part before it is reported failed (each costs --part-timeout).
MAX_TIMEOUTS = 3
MANIFEST_NAME = "synth_manifest.jsonl"


def bin_label(i: int) -> str:
    lo = SHARP_COUNT_BINS[i]
    if i + 1 < len(SHARP_COUNT_BINS):
        return f"{lo}-{SHARP_COUNT_BINS[i + 1] - 1}"
    return f"{lo}+"


def bin_of(n: int) -> str:
    i = max(k for k, lo in enumerate(SHARP_COUNT_BINS) if n >= lo)
    return bin_label(i)


def _counts_from_features(path: Path) -> tuple[Counter, Counter]:
    """(all, sharp) curve type counts of a written part's features YAML."""
    from converters.abc.load import load_features

    curves = load_features(path).curves
    return Counter(c.type for c in curves), Counter(c.type for c in curves if c.sharp)


def build_try(seed: int, index: int, out: str, attempt: int, mix: str = "default") -> dict:
    """Build and write part ``index`` of ``mix`` from draw ``attempt`` (skipped when complete,
    attempt 0).

    One try of a part, run in a worker of build_corpus; a plain dict for the pipe.

    Returns:
        {"index", "id", "hash", "mix", "status": "written"|"skipped", "name", "attempt",
        "curve_types", "sharp_types", "error": None}.

    Raises:
        Exception: the draw gave no valid solid or writing it failed (the caller redraws
            from ``attempt + 1``).
    """
    from converters.abc.write import is_complete, model_hash, model_paths, write_abc_model
    from converters.occ import quiet
    from nerve_cad.data.synth import make_part

    h = model_hash(seed, index)
    rec = {"index": index, "id": f"{index:08d}", "hash": h, "mix": mix, "name": None, "error": None}
    if attempt == 0 and is_complete(out, index, h):
        try:
            types, sharp = _counts_from_features(model_paths(out, index, h)["features"])
            rec.update(status="skipped", curve_types=dict(types), sharp_types=dict(sharp))
            return rec
        except Exception:  # unreadable leftover: rebuild it
            pass
    with quiet():
        solid, spec = make_part(seed, index, first_attempt=attempt, max_attempts=1, mix=mix)
        try:
            model = write_abc_model(solid.wrapped, out, index, h)
        except OSError as err:  # a full disk is not a bad draw: the parent stops the run
            return {**rec, "status": "write-error",
                    "error": f"{err.filename or out}: {err.strerror or err}"}
    rec.update(
        status="written",
        name=spec.name,
        attempt=spec.attempt,
        curve_types=dict(model.curve_types),
        sharp_types=dict(model.sharp_types),
    )
    return rec


def _discard_part(out: Path, index: int, h: str) -> None:
    """Remove what a killed try of part ``index`` may have left (its files, temp files)."""
    from converters.abc.write import model_paths
    from nerve_cad.io import remove_stale_temps

    paths = model_paths(out, index, h)
    for p in paths.values():
        p.unlink(missing_ok=True)
    folder = next(iter(paths.values())).parent
    if folder.is_dir():
        remove_stale_temps(folder)  # the killed worker's (its process is gone)


class _Part:
    """The tries of one part so far (parent side of build_corpus)."""

    def __init__(self, index: int):
        self.index = index
        self.attempt = 0
        self.tries = 0
        self.timed_out: list[int] = []
        self.error: str | None = None
        self.seconds = 0.0  # in workers, all tries


def _read_manifest(path: Path) -> dict[int, dict]:
    """index -> last record of a manifest (a killed run's last line may be cut: skipped)."""
    out: dict[int, dict] = {}
    if not path.is_file():
        return out
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            r = json.loads(line)
            out[int(r["index"])] = r
        except (ValueError, KeyError, TypeError):
            continue
    return out


def build_corpus(
    seed: int,
    n: int,
    out: str | os.PathLike,
    *,
    workers: int = 1,
    part_timeout: float = PART_TIMEOUT_S,
    build: Callable[[int, int, str, int, str], dict] = build_try,
    on_record: Callable[[dict], None] | None = None,
    mix: str = "default",
) -> list[dict]:
    """Build parts 0..n-1 into ``out`` in worker processes; one manifest record each.

    Each try of a part (``build(seed, index, out, attempt, mix)``, see build_try) runs in a worker
    that is killed when the try takes over ``part_timeout`` seconds; a try that raises, dies
    or times out is redrawn from the next attempt (deterministic: the attempt is part of the
    draw's seed), up to MAX_TRIES tries and MAX_TIMEOUTS timeouts, then the part is failed.
    Each finished part's record is appended to DIR/synth_manifest.jsonl at once (a killed
    run keeps its record; the last line of an index counts); at the end the manifest is
    rewritten sorted, one line per part.

    Args:
        part_timeout: seconds one try may take; 0: no limit.
        build: the try function (a picklable top-level function where fork is absent).
        on_record: called with each finished part's record (progress).
        mix: draw table (nerve_cad.data.synth.MIXES); a folder whose manifest names another mix
            is refused (NerveInputError), so one folder never mixes two.

    Returns:
        records sorted by index: build's dict plus "status" ("written"|"skipped"|"failed"),
        "seconds", "tries", "timed_out" (attempts killed), "error" (failed: the last error).
    """
    from converters.abc.write import model_hash
    from nerve_cad.io import atomic_open
    from nerve_cad.pool import DeadlinePool

    out = Path(out)
    path = out / MANIFEST_NAME
    previous = _read_manifest(path)
    other = {r.get("mix", "default") for r in previous.values()} - {mix}
    if other:
        raise NerveInputError(out, f"holds parts of mix {sorted(other)[0]!r}, not {mix!r}; "
                              "use another folder or the same --mix")
    records: dict[int, dict] = {}
    parts = {i: _Part(i) for i in range(n)}
    with (
        open(path, "a", encoding="utf-8") as log,
        DeadlinePool(build, workers=workers, timeout=part_timeout) as pool,
    ):

        def finish(part: _Part, rec: dict) -> None:
            old = previous.get(part.index)
            if rec["status"] == "skipped" and old and old.get("hash") == rec.get("hash"):
                for k in ("name", "attempt"):  # keep the recipe an earlier run recorded
                    if old.get(k) is not None:
                        rec[k] = old[k]
            rec.update(
                tries=part.tries,
                timed_out=list(part.timed_out),
                seconds=round(part.seconds, 3),
            )
            records[part.index] = rec
            log.write(json.dumps(rec, sort_keys=True) + "\n")
            log.flush()
            if on_record is not None:
                on_record(rec)

        for i in range(n):
            pool.submit(i, seed, i, str(out), 0, mix)
        for o in pool.outcomes():
            part = parts[o.key]
            part.tries += 1
            part.seconds += o.seconds
            if o.status == "done" and o.value["status"] == "write-error":
                raise NerveInputError(out, f"cannot write part {part.index}: "
                                      f"{o.value['error']}; free space or fix the folder "
                                      "and run again (finished parts are kept)")
            if o.status == "done":
                finish(part, dict(o.value))
                continue
            if o.status == "timeout":
                part.timed_out.append(part.attempt)
                part.error = f"attempt {part.attempt} timed out after {part_timeout:g} s"
                _discard_part(out, part.index, model_hash(seed, part.index))
            else:
                part.error = f"attempt {part.attempt}: {o.value}"
            if part.tries < MAX_TRIES and len(part.timed_out) < MAX_TIMEOUTS:
                part.attempt += 1
                pool.submit(part.index, seed, part.index, str(out), part.attempt, mix)
                continue
            finish(
                part,
                {
                    "index": part.index,
                    "id": f"{part.index:08d}",
                    "hash": model_hash(seed, part.index),
                    "mix": mix,
                    "name": None,
                    "status": "failed",
                    "curve_types": {},
                    "sharp_types": {},
                    "error": f"no part after {part.tries} tries "
                    f"({len(part.timed_out)} timed out); last: {part.error}",
                },
            )
    result = [records[i] for i in sorted(records)]
    with atomic_open(path) as fh:
        for r in result:
            fh.write(json.dumps(r, sort_keys=True) + "\n")
    return result

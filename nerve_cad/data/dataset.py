"""build-dataset: NerVE training items from CAD models (STEP; ABC features YAML + OBJ/STEP).

One model becomes one ``{id}.npz`` (keys in ``docs/dataset-format.md``) through the pure
function :func:`build_item`; :func:`build_dataset` maps it over the models in worker
processes (``nerve_cad.pool.DeadlinePool``: a model that crashes or hangs OpenCascade fails
alone) and writes ``manifest.json``. Every file is written to a temporary
file in the output folder and moved into place (``nerve_cad.io``), so a run killed at any
moment leaves no broken item; a re-run with the same parameters skips the items already
built (each item stores the hash of the parameters that made it).

This module speaks to no CAD kernel: a ``ModelReader`` (``converters.cad_model.READER``
for STEP and ABC files) hands it each model's sharp curves and surface mesh, and simulates
scans of the mesh; ``converters.cad_model.find_sources`` lists the models of a folder.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import resource
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import NamedTuple, Protocol

import numpy as np

from .. import __version__
from ..constants import DATASET_RESOLUTIONS, DEFAULT_POINTS, WORKER_TIMEOUT_S
from ..errors import NerveInputError
from ..io import atomic_open, check_output_folder, remove_stale_temps
from ..pool import DeadlinePool, TaskOutcome, cap_workers
from ..values.frame import Frame
from .item import load_item

__all__ = [
    "ModelSource",
    "BuildOptions",
    "ItemResult",
    "Manifest",
    "DEFAULT_DATASET_RESOLUTIONS",
    "ModelGeometry",
    "ModelReader",
    "build_item",
    "build_dataset",
    "model_seed",
    "assign_split",
    "load_item",
    "MANIFEST_NAME",
]

DEFAULT_DATASET_RESOLUTIONS = DATASET_RESOLUTIONS
MANIFEST_NAME = "manifest.json"
LOCK_NAME = ".build.lock"
#: Signals by which a build process that crashed in native code dies.
_CRASH_SIGNALS = ("SIGSEGV", "SIGBUS", "SIGABRT", "SIGFPE", "SIGILL")


class ModelSource(NamedTuple):
    """One model to build.

    Attributes:
        id: item id (file stem for STEP files, the 8-digit id for ABC files).
        kind: ``"step"``, ``"abc"`` (features + OBJ) or ``"abc-step"`` (features + STEP).
        source: the input path as given (STEP file, or the features YAML).
        files: (("step"|"features"|"trimesh", path), ...) the files used.
    """

    id: str
    kind: str
    source: str
    files: tuple[tuple[str, str], ...] = ()

    def file(self, kind: str) -> str | None:
        return dict(self.files).get(kind)


class ModelGeometry(NamedTuple):
    """What an item is built from: the model's sharp curves and its surface mesh, in model
    units."""

    curves: list
    vertices: np.ndarray  # (V, 3) float
    faces: np.ndarray  # (F, 3) int


class ModelReader(Protocol):
    """Reads models for :func:`build_item` (it runs in worker processes: a reader must
    pickle, e.g. a module-level instance)."""

    def load(self, source: ModelSource) -> ModelGeometry:
        """The model's geometry; raises NerveInputError for an unreadable model."""

    def scan(self, vertices: np.ndarray, faces: np.ndarray, views: int, rng) -> np.ndarray:
        """(N, 3) points of a simulated scan of the mesh from ``views`` views."""


@dataclass(frozen=True)
class BuildOptions:
    """Options of a dataset build (all part of the parameter hash except ``out_dir``).

    Attributes:
        out_dir: folder of the items.
        resolutions: grid resolutions (each >= 8).
        points: points sampled on each model's surface.
        noise: Gaussian noise sigma in cube edges ``l = 2 / resolutions[0]``.
        seed: base seed; each model's seed is :func:`model_seed` (seed, id).
        split: (train, val, test) fractions, summing to 1.
        gt_step: GT polyline step in frame units; None = ``labels.default_step``.
        scan_views: 0: the cloud is ``points`` area-uniform samples of the surface; N >= 1:
            a simulated scan from N views (``converters.scansim``, default scanner settings),
            subsampled to ``points`` where it has more.
    """

    out_dir: str
    resolutions: tuple[int, ...] = DEFAULT_DATASET_RESOLUTIONS
    points: int = DEFAULT_POINTS
    noise: float = 0.0
    seed: int = 0
    split: tuple[float, float, float] = (0.8, 0.1, 0.1)
    gt_step: float | None = None
    scan_views: int = 0

    def __post_init__(self):
        res = tuple(int(r) for r in self.resolutions)
        if not res or min(res) < 8:
            raise NerveInputError(None, f"resolutions must be >= 8, got {list(res)}")
        object.__setattr__(self, "resolutions", res)
        if int(self.points) < 1:
            raise NerveInputError(None, f"points must be >= 1, got {self.points}")
        if not (math.isfinite(float(self.noise)) and float(self.noise) >= 0):
            raise NerveInputError(None, f"noise must be a finite number >= 0, got {self.noise}")
        sp = tuple(float(x) for x in self.split)
        if (len(sp) != 3 or not all(math.isfinite(x) and x >= 0 for x in sp)
                or abs(sum(sp) - 1.0) > 1e-6):
            raise NerveInputError(None, f"split must be 3 fractions >= 0 summing to 1, got "
                                  f"{list(sp)}")
        object.__setattr__(self, "split", sp)
        if not (isinstance(self.scan_views, int) and 0 <= self.scan_views <= 64):
            raise NerveInputError(None, f"scan views must be an integer in [0, 64], got "
                                  f"{self.scan_views}")

    def parameters(self) -> dict:
        """The parameters recorded in the manifest and hashed into each item."""
        d = asdict(self)
        d.pop("out_dir")
        d["resolutions"] = list(self.resolutions)
        d["split"] = list(self.split)
        d["version"] = __version__
        if not self.scan_views:  # surface samples: the parameters (and keys) of before
            d.pop("scan_views")
        return d

    def key(self) -> str:
        """Hash of :meth:`parameters` (split excluded: it does not change items)."""
        p = self.parameters()
        p.pop("split")
        return hashlib.sha256(json.dumps(p, sort_keys=True).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class ItemResult:
    """What :func:`build_item` did with one model.

    Attributes:
        id, source: of the model.
        status: ``"ok"`` (built), ``"skipped"`` (already built with the same parameters)
            or ``"failed"``.
        reason: why it failed or was skipped ("" when ok).
        split: ``"train"``, ``"val"`` or ``"test"``.
        path: the item file (None when failed).
        seconds: wall time spent.
        max_rss_kb: peak resident memory of the process that built it (KiB).
        counts: small figures (curves, gt points, cubes per resolution).
        source_sha256: :func:`source_digest` of the model's files ("" when unreadable).
    """

    id: str
    source: str
    status: str
    reason: str = ""
    split: str = ""
    path: str | None = None
    seconds: float = 0.0
    max_rss_kb: int = 0
    counts: dict = field(default_factory=dict)
    source_sha256: str = ""

    def manifest_entry(self) -> dict:
        return {"id": self.id, "source": self.source, "status": self.status,
                "reason": self.reason, "split": self.split,
                "source_sha256": self.source_sha256}


@dataclass(frozen=True)
class Manifest:
    """The manifest of a build: parameters and one entry per model."""

    parameters: dict
    items: tuple[ItemResult, ...]
    path: str

    def count(self, status: str) -> int:
        return sum(1 for i in self.items if i.status == status)

    def to_json(self) -> dict:
        return {"format": "nerve-cad-dataset", "version": __version__,
                "parameters": self.parameters,
                "items": [i.manifest_entry() for i in self.items]}


# --------------------------------------------------------------------------- one item


def model_seed(seed: int, model_id: str) -> int:
    """Per-model seed: 63 bits of sha256("{seed}:{id}")."""
    h = hashlib.sha256(f"{int(seed)}:{model_id}".encode()).digest()
    return int.from_bytes(h[:8], "little") >> 1


def assign_split(model_id: str, fractions: Sequence[float]) -> str:
    """train/val/test from a hash of the id alone (independent of the seed)."""
    h = hashlib.sha256(f"split:{model_id}".encode()).digest()
    u = int.from_bytes(h[:8], "little") / 2.0**64
    f = list(fractions)
    if u < f[0]:
        return "train"
    if u < f[0] + f[1]:
        return "val"
    return "test"


def _max_rss_kb() -> int:
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


def item_path(out_dir: str | os.PathLike, model_id: str) -> Path:
    return Path(out_dir) / f"{model_id}.npz"


def source_digest(source: ModelSource) -> str:
    """sha256 of the model's files (kind and content of each): a replaced or edited source
    gets a new digest, and its item is rebuilt."""
    h = hashlib.sha256()
    for kind, path in sorted(source.files):
        h.update(f"{kind}\0".encode())
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def _up_to_date(path: Path, key: str, digest: str) -> bool:
    """Whether the item file was built with these parameters from these source files."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return ("build_key" in z.files and str(z["build_key"]) == key
                    and "source_sha256" in z.files and str(z["source_sha256"]) == digest)
    except Exception:  # unreadable or partial: rebuild it
        return False


def _scan_points(reader: ModelReader, vertices, faces, options: BuildOptions,
                 rng) -> np.ndarray:
    """A simulated scan of the mesh from ``options.scan_views`` views, at most
    ``options.points`` of its points (a random subset)."""
    pts = reader.scan(vertices, faces, options.scan_views, rng)
    if len(pts) < 16:
        raise ValueError(f"the simulated scan saw {len(pts)} points")
    if len(pts) > options.points:
        pts = pts[np.sort(rng.choice(len(pts), options.points, replace=False))]
    return pts


def build_arrays(source: ModelSource, options: BuildOptions,
                 reader: ModelReader) -> tuple[dict, dict]:
    """The item arrays of one model and its counts (no file written).

    Raises:
        NerveInputError: unreadable model, no sharp curves, no surface.
    """
    from ..labels.build import build_labels
    from .sampling import sample_surface

    curves, vertices, faces = reader.load(source)
    if not curves:
        raise NerveInputError(source.source, "no sharp curves: nothing to learn from")
    frame = Frame.from_bounds(vertices.min(axis=0), vertices.max(axis=0))
    rng = np.random.default_rng(model_seed(options.seed, source.id))
    l0 = 2.0 / options.resolutions[0]
    try:
        if options.scan_views:
            pts = _scan_points(reader, vertices, faces, options, rng)
            pts = pts + rng.normal(0.0, float(options.noise) * l0 * frame.scale, pts.shape)
        else:
            pts = sample_surface(vertices, faces, options.points, seed=rng,
                                 noise=float(options.noise) * l0 * frame.scale)
    except ValueError as err:
        raise NerveInputError(source.source, f"cannot sample the surface: {err}") from err
    labels = build_labels(curves, frame, options.resolutions, step=options.gt_step)
    arrays = {
        "points": frame.to_frame(pts).astype(np.float32),
        "frame_center": frame.center.astype(np.float64),
        "frame_scale": np.float64(frame.scale),
        **labels.arrays,
        "id": np.str_(source.id),
        "source": np.str_(source.source),
        "build_key": np.str_(options.key()),
        "cloud": np.str_(f"scan:{options.scan_views}" if options.scan_views else "surface"),
    }
    counts = {"curves": len(curves), "gt_points": int(labels.arrays["gt_points"].shape[0])}
    for r, g in labels.grids.items():
        counts[f"r{r}_cubes"] = len(g)
    return arrays, counts


def build_item(source: ModelSource, options: BuildOptions, reader: ModelReader) -> ItemResult:
    """Build ``{out_dir}/{id}.npz`` for one model read by ``reader``; never raises for a bad
    model.

    Returns:
        ItemResult: ``ok``, ``skipped`` (the file exists and was built with the same
        parameters) or ``failed`` with the reason.
    """
    t0 = time.perf_counter()
    split = assign_split(source.id, options.split)
    path = item_path(options.out_dir, source.id)
    common = {"id": source.id, "source": source.source, "split": split}
    try:
        digest = source_digest(source)
    except OSError as err:
        return ItemResult(**common, status="failed",
                          reason=f"{source.source}: cannot be read ({err.strerror})",
                          seconds=time.perf_counter() - t0, max_rss_kb=_max_rss_kb())
    if path.exists() and _up_to_date(path, options.key(), digest):
        return ItemResult(**common, status="skipped", reason="already built with the same "
                          "parameters from the same files", path=str(path),
                          seconds=time.perf_counter() - t0, max_rss_kb=_max_rss_kb(),
                          source_sha256=digest)
    try:
        arrays, counts = build_arrays(source, options, reader)
        arrays["source_sha256"] = np.str_(digest)
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_open(path, "wb", fsync=True) as fh:
            np.savez(fh, **arrays)
    except NerveInputError as err:
        return ItemResult(**common, status="failed", reason=str(err),
                          seconds=time.perf_counter() - t0, max_rss_kb=_max_rss_kb(),
                          source_sha256=digest)
    except Exception as err:  # a bad model must not stop the run: record it
        return ItemResult(**common, status="failed",
                          reason=f"{source.source}: {type(err).__name__}: {err}",
                          seconds=time.perf_counter() - t0, max_rss_kb=_max_rss_kb(),
                          source_sha256=digest)
    return ItemResult(**common, status="ok", path=str(path), seconds=time.perf_counter() - t0,
                      max_rss_kb=_max_rss_kb(), counts=counts, source_sha256=digest)


# --------------------------------------------------------------------------- many items


def _outcome_result(source: ModelSource, outcome: TaskOutcome,
                    options: BuildOptions) -> ItemResult:
    """The ItemResult of a pool task: its own result, or why its worker gave none."""
    if outcome.status == "done":
        return outcome.value
    if outcome.status == "timeout":
        reason = f"took longer than {outcome.seconds:.0f} s (killed; raise --timeout)"
    elif outcome.status == "died":
        reason = f"the build process died ({outcome.value})"
        if any(f"by {sig}" in str(outcome.value) for sig in _CRASH_SIGNALS):
            reason += ": OpenCascade crashed on this model"
    else:  # build_item records its own errors; this is a failure outside them
        reason = f"worker failed: {outcome.value}"
    return ItemResult(source.id, source.source, "failed", f"{source.source}: {reason}",
                      assign_split(source.id, options.split), seconds=outcome.seconds)


def build_dataset(
    sources: Sequence[ModelSource],
    out_dir: str | os.PathLike,
    options: BuildOptions | None = None,
    *,
    reader: ModelReader,
    workers: int = 1,
    timeout: float | None = WORKER_TIMEOUT_S,
    progress: bool = True,
    rebuild: bool = False,
    scheduler: str | None = None,
    memory_limit: str | None = None,
) -> Manifest:
    """Build every model's item into ``out_dir`` and write ``manifest.json``.

    Args:
        sources: the models (``converters.cad_model.find_sources`` lists those of STEP
            files and folders).
        out_dir: output folder (created).
        options: BuildOptions (``out_dir`` of it is replaced by this one).
        reader: reads each model (``converters.cad_model.READER``).
        workers: worker processes (capped by ``nerve_cad.pool.cap_workers``).
        timeout: seconds one model may take; a model past it is killed and recorded as
            failed (None: no limit).
        rebuild: allow parameters other than those of the folder's manifest (every item is
            then rebuilt: its build key differs).
        scheduler: None (local processes), "local" (a Dask LocalCluster of ``workers``
            processes) or a Dask scheduler's address; see ``nerve_cad.cluster``.
        memory_limit: per Dask worker of a LocalCluster ("4GiB"; default Dask's "auto").
        progress: show a tqdm bar on stderr (auto-off when stderr is not a terminal).

    Returns:
        Manifest, items in input order.

    Raises:
        NerveInputError: no models, out_dir not a folder,
            another build writing there, or a manifest of other parameters (see rebuild).
    """
    from dataclasses import replace

    out = Path(out_dir)
    sources = list(sources)
    if not sources:
        raise NerveInputError(None, "no models found in the inputs (STEP files, ABC folders)")
    workers = cap_workers(workers, len(sources))  # refused before the folder is made
    check_output_folder(out)
    options = replace(options or BuildOptions(out_dir=str(out)), out_dir=str(out))
    with _folder_lock(out):
        if not rebuild:
            _check_same_parameters(out, options)
        remove_stale_temps(out)  # left by a killed run (their process is gone)
        return _build_all(sources, out, options, reader, workers=workers, timeout=timeout,
                          progress=progress, scheduler=scheduler, memory_limit=memory_limit)


@contextlib.contextmanager
def _folder_lock(out: Path):
    """An exclusive lock on the output folder for the whole build (``flock``: released by
    the kernel when the process dies, so a killed run never leaves it held)."""
    import fcntl

    fh = open(out / LOCK_NAME, "a")  # noqa: SIM115 - held open for the lock's lifetime
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise NerveInputError(out, "another build-dataset is writing into this folder; "
                                  "wait for it or give another output folder") from None
        yield
    finally:
        fh.close()


def _check_same_parameters(out: Path, options: BuildOptions) -> None:
    """Refuse to mix items of other parameters into a folder whose manifest names its own."""
    try:
        previous = json.loads((out / MANIFEST_NAME).read_text()).get("parameters")
    except (OSError, ValueError, AttributeError):
        return  # no (readable) manifest: nothing to keep consistent with
    if not isinstance(previous, dict):
        return
    now = options.parameters()
    differ = sorted(k for k in set(previous) | set(now)  # a new split changes no item
                    if k != "split" and previous.get(k) != now.get(k))
    if differ:
        shown = ", ".join(f"{k} {previous.get(k)!r} -> {now.get(k)!r}" for k in differ)
        raise NerveInputError(out, f"holds items built with other parameters ({shown}); "
                              "give another output folder, or pass --rebuild to rebuild "
                              "every item with the new ones")


def _outcomes(sources, options: BuildOptions, reader: ModelReader, *, workers: int,
              timeout: float | None,
              scheduler: str | None, memory_limit: str | None):
    """Each model's TaskOutcome (key: its index) as it finishes, from local worker processes
    or from a Dask cluster. Either way every model is built in a process of its own making: a
    model that crashes OpenCascade (a segfault in native code) or hangs in it kills only that
    process, which is replaced; the model is recorded as failed and the run goes on."""
    if scheduler is not None:
        from ..cluster import cluster_outcomes

        yield from cluster_outcomes(build_item, [(s, options, reader) for s in sources],
                                    scheduler=scheduler, workers=workers, timeout=timeout,
                                    memory_limit=memory_limit)
        return
    with DeadlinePool(build_item, workers=workers, timeout=timeout) as pool:
        for i, s in enumerate(sources):
            pool.submit(i, s, options, reader)
        yield from pool.outcomes()


def _build_all(sources, out: Path, options: BuildOptions, reader: ModelReader, *,
               workers: int,
               timeout: float | None, progress: bool, scheduler: str | None,
               memory_limit: str | None) -> Manifest:
    from tqdm import tqdm

    results: dict[int, ItemResult] = {}
    bar = tqdm(total=len(sources), desc="build-dataset", unit="model",
               disable=None if progress else True)
    try:
        for o in _outcomes(sources, options, reader, workers=workers, timeout=timeout,
                           scheduler=scheduler, memory_limit=memory_limit):
            results[o.key] = _outcome_result(sources[o.key], o, options)
            bar.update(1)
    finally:
        bar.close()
        done = tuple(results[i] for i in sorted(results))
        manifest = Manifest(options.parameters(), done, str(out / MANIFEST_NAME))
        if done:
            with atomic_open(out / MANIFEST_NAME, fsync=True) as fh:
                json.dump(manifest.to_json(), fh, indent=1)
                fh.write("\n")
    return manifest

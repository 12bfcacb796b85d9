"""Model files: checkpoints written by training, exported weights, the shipped models.

A file is ``torch.save`` of a dict, written atomically: ``format``, ``version``, ``config``
(NerveConfig fields), ``state_dict`` (float32), ``training`` (epoch = completed epochs,
next_batch, step, seed, options, history, elapsed_s), ``optimizer`` (dropped by
``export_weights``), and in an exported file ``threshold`` and ``passes`` (chosen on the
val split; they become the loaded model's defaults).

The package ships one model per resolution, ``weights/nerve{r}.pt``; ``load_model()``
without a path loads ``DEFAULT_RESOLUTION`` (docs/training.md says why that one).
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from ..errors import NerveInputError, first_line
from ..io import atomic_path
from .network import DEFAULT_THRESHOLD, NerveConfig, NerveNet
from .predict import TTA_TRANSFORMS

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "DEFAULT_RESOLUTION",
    "DEFAULT_WEIGHTS",
    "WEIGHTS_DIR",
    "export_weights",
    "load_checkpoint",
    "load_model",
    "save_checkpoint",
    "shipped_weights",
]

CHECKPOINT_FORMAT = "nerve-cad-model"
CHECKPOINT_VERSION = 1
#: Where the shipped models lie, one per resolution: ``nerve{r}.pt``.
WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
#: The resolution ``load_model()`` and ``extract`` use unless told otherwise.
DEFAULT_RESOLUTION = 32
#: The shipped model of the default resolution.
DEFAULT_WEIGHTS = WEIGHTS_DIR / f"nerve{DEFAULT_RESOLUTION}.pt"


def save_checkpoint(path: str | os.PathLike, payload: dict) -> Path:
    """Write a checkpoint dict atomically (temp file in the same folder, then os.replace)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with atomic_path(path) as tmp:
            torch.save(payload, tmp)
    except RuntimeError as err:  # torch's writer reports a full disk as a RuntimeError
        raise NerveInputError(path, f"cannot write the checkpoint ({str(err).strip()[:120]}); "
                              "free space and resume from the last checkpoint") from err
    return path


def load_checkpoint(path: str | os.PathLike) -> dict:
    """Read and check a checkpoint written by ``train`` or ``export_weights``.

    Raises:
        NerveInputError: missing file, not a torch file, or not a nerve-cad model.
    """
    path = Path(path)
    if not path.is_file():
        raise NerveInputError(path, "no such model file")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many kinds here, some over several lines
        raise NerveInputError(path, f"not a readable torch checkpoint "
                              f"({first_line(err)[:200]})") from err
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise NerveInputError(path, f"not a nerve-cad model (format != {CHECKPOINT_FORMAT!r})")
    if "config" not in ckpt or "state_dict" not in ckpt:
        raise NerveInputError(path, "checkpoint lacks config or state_dict")
    return ckpt


#: Largest resolution a model file may ask for (64^3 is the largest trained; 256^3 grids
#: already take minutes and GiB on a CPU).
MAX_RESOLUTION = 256
#: Largest feature width a model file may ask for.
MAX_WIDTH = 1024


def _check_config(config: dict, path) -> None:
    """Refuse a config that would build an absurd network, before building it."""
    if not isinstance(config, dict):
        raise NerveInputError(path, "config is not a mapping; not a nerve-cad model")
    for key, limit in (("resolution", MAX_RESOLUTION), ("width", MAX_WIDTH)):
        v = config.get(key)
        if v is not None and not (isinstance(v, int) and 1 <= v <= limit):
            raise NerveInputError(path, f"config {key} {v!r} is not an integer in [1, {limit}]")


def _model_from(ckpt: dict, path, *, mode: str, device) -> NerveNet:
    _check_config(ckpt["config"], path)
    try:
        config = NerveConfig(**ckpt["config"])
        model = NerveNet(config, mode=mode)
        model.load_state_dict(ckpt["state_dict"])
    except (TypeError, ValueError, RuntimeError) as err:
        raise NerveInputError(path, f"checkpoint does not fit the network "
                              f"({first_line(err)})") from err
    bad = [k for k, v in model.state_dict().items()
           if v.is_floating_point() and not torch.isfinite(v).all()]
    if bad:
        raise NerveInputError(path, f"non-finite weights in {bad[0]} (and {len(bad) - 1} more "
                              "tensors): the training diverged; use another model file")
    return model.to(device)


def shipped_weights(resolution: int | None = None) -> Path:
    """The shipped model file at ``resolution`` (default ``DEFAULT_RESOLUTION``).

    Raises:
        NerveInputError: no model ships at that resolution.
    """
    r = DEFAULT_RESOLUTION if resolution is None else int(resolution)
    path = WEIGHTS_DIR / f"nerve{r}.pt"
    if not path.is_file():
        have = sorted(int(p.stem[5:]) for p in WEIGHTS_DIR.glob("nerve*.pt")
                      if p.stem[5:].isdigit())
        offer = (f"shipped resolutions: {', '.join(map(str, have))}" if have
                 else "no model ships in this install")
        raise NerveInputError(path, f"no shipped model at resolution {r} ({offer}); pass "
                              "one of those, or --model with a file trained at that resolution")
    return path


def load_model(
    path: str | os.PathLike | None = None,
    *,
    resolution: int | None = None,
    mode: str | None = None,
    device=None,
) -> NerveNet:
    """Load a trained model (eval mode) with its threshold and passes.

    Args:
        path: checkpoint or exported weights; default the shipped model at ``resolution``.
        resolution: with ``path`` None, which shipped model (default
            ``DEFAULT_RESOLUTION``); with a path, the resolution the file must have.
        mode: "sparse" or "dense"; default dense on a GPU, sparse on the CPU.
        device: torch device; default CUDA when available, else CPU.

    Raises:
        NerveInputError: no shipped model at that resolution, a bad file, or a file at
            another resolution than asked.
    """
    if path is None:
        path = shipped_weights(resolution)
    dev = torch.device(device) if device else _default_device()
    mode = mode or ("dense" if dev.type == "cuda" else "sparse")
    ckpt = load_checkpoint(path)
    model = _model_from(ckpt, path, mode=mode, device=dev)
    if resolution is not None and int(resolution) != model.config.resolution:
        raise NerveInputError(
            path, f"the model was trained at resolution {model.config.resolution}, not "
            f"{resolution}; drop the resolution or pass a model trained at that resolution")
    threshold, passes = ckpt.get("threshold", DEFAULT_THRESHOLD), ckpt.get("passes", 1)
    if not (isinstance(threshold, float | int) and 0.0 < float(threshold) < 1.0):
        raise NerveInputError(path, f"threshold {threshold!r} is not a number in (0, 1)")
    if not (isinstance(passes, int) and 1 <= passes <= len(TTA_TRANSFORMS)):
        raise NerveInputError(path, f"passes {passes!r} is not an integer in "
                              f"[1, {len(TTA_TRANSFORMS)}]")
    model.threshold = float(threshold)
    model.passes = passes
    model.eval()
    return model


def export_weights(
    ckpt: str | os.PathLike,
    out: str | os.PathLike,
    *,
    threshold: float | None = None,
    passes: int | None = None,
) -> Path:
    """Write a shippable copy of a checkpoint: float32 weights, config, metadata; no optimizer.

    ``threshold`` (the occupancy threshold chosen on the val split, see
    :func:`choose_threshold`) and ``passes`` (test-time augmentation passes it was chosen
    with) are stored and become the loaded model's defaults.

    Raises:
        NerveInputError: a bad checkpoint.
    """
    data = load_checkpoint(ckpt)
    training = dict(data.get("training", {}))
    training.pop("options", None)
    payload = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "config": data["config"],
        "state_dict": {k: v.detach().float().cpu() for k, v in data["state_dict"].items()},
        "training": training,
    }
    if threshold is not None:
        payload["threshold"] = float(threshold)
    if passes is not None:
        payload["passes"] = int(passes)
    return save_checkpoint(out, payload)


def _default_device() -> torch.device:
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")

"""Model files: checkpoints written by training, exported weights, the shipped models.

A file is ``torch.save`` of a dict, written atomically: ``format``, ``version``, ``config``
(NerveConfig fields), ``state_dict`` (float32), ``training`` (epoch = completed epochs,
next_batch, step, seed, options, history, elapsed_s), ``optimizer`` (dropped by
``export_weights``), and in an exported file ``threshold`` and ``passes`` (chosen on the
val split; they become the loaded model's defaults). Where the shipped models lie and the
checks a loaded file passes are in ``files`` (no torch; ``infer`` reads the same files).
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from ..errors import NerveInputError, first_line
from ..io import atomic_path
from .files import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
    DEFAULT_RESOLUTION,
    DEFAULT_WEIGHTS,
    MAX_RESOLUTION,
    WEIGHTS_DIR,
    check_finite,
    check_model_file,
    check_payload,
    existing_model,
    shipped_weights,
)
from .network import NerveNet

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "DEFAULT_RESOLUTION",
    "DEFAULT_WEIGHTS",
    "MAX_RESOLUTION",
    "WEIGHTS_DIR",
    "export_weights",
    "load_checkpoint",
    "load_model",
    "save_checkpoint",
    "shipped_weights",
]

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
    path = existing_model(path)
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many kinds here, some over several lines
        raise NerveInputError(path, f"not a readable torch checkpoint "
                              f"({first_line(err)[:200]})") from err
    check_payload(ckpt, path)
    return ckpt


def _model_from(ckpt: dict, config, path, *, mode: str, device) -> NerveNet:
    try:
        model = NerveNet(config, mode=mode)
        model.load_state_dict(ckpt["state_dict"])
    except (TypeError, ValueError, RuntimeError) as err:
        raise NerveInputError(path, f"checkpoint does not fit the network "
                              f"({first_line(err)})") from err
    check_finite([k for k, v in model.state_dict().items()
                  if v.is_floating_point() and not torch.isfinite(v).all()], path)
    return model.to(device)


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
    config, threshold, passes = check_model_file(ckpt, path, resolution)
    model = _model_from(ckpt, config, path, mode=mode, device=dev)
    model.threshold = threshold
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

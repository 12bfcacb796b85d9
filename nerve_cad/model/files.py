"""Model files without torch: where the shipped models lie, and the checks every loaded file
passes (``checkpoint.load_model`` for training and evaluation, ``infer.load_inference_model``
for ``extract``).

A file is ``torch.save`` of a dict (``checkpoint`` says what it holds). The package ships one
model per resolution, ``weights/nerve{r}.pt``; without a path, the ``DEFAULT_RESOLUTION`` one
(docs/training.md says why that one).
"""

from __future__ import annotations

from pathlib import Path

from ..errors import NerveInputError, first_line
from .config import DEFAULT_THRESHOLD, TTA_TRANSFORMS, NerveConfig

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "DEFAULT_RESOLUTION",
    "DEFAULT_WEIGHTS",
    "NOISY_WEIGHTS",
    "WEIGHTS_DIR",
    "check_finite",
    "check_model_file",
    "check_payload",
    "existing_model",
    "shipped_weights",
]

CHECKPOINT_FORMAT = "nerve-cad-model"
CHECKPOINT_VERSION = 1
#: Where the shipped models lie, one per resolution: ``nerve{r}.pt``.
WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
#: The resolution ``load_model()`` and ``evaluate`` use unless told otherwise (``extract``'s
#: default, ``--resolution auto``, picks one of ``AUTO_RESOLUTIONS`` per cloud).
DEFAULT_RESOLUTION = 32
#: The shipped models ``--resolution auto`` picks between (coarse, fine; ``choice``).
AUTO_RESOLUTIONS = (32, 64)
#: The shipped 32^3 model for noisy clouds that ``--resolution auto`` gives them to
#: (``choice``; docs/training.md, "a 32^3 model for noisy clouds").
NOISY_WEIGHTS = WEIGHTS_DIR / "nerve32_noisy.pt"
#: The shipped model of the default resolution.
DEFAULT_WEIGHTS = WEIGHTS_DIR / f"nerve{DEFAULT_RESOLUTION}.pt"
#: Largest resolution a model file may ask for (64^3 is the largest trained; 256^3 grids
#: already take minutes and GiB on a CPU).
MAX_RESOLUTION = 256
#: Largest feature width a model file may ask for.
MAX_WIDTH = 1024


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


def existing_model(path) -> Path:
    """``path`` as a Path, refused when there is no such file."""
    path = Path(path)
    if not path.is_file():
        raise NerveInputError(path, "no such model file")
    return path


def check_finite(bad: list[str], path) -> None:
    """Refuse a model whose tensors named in ``bad`` hold NaN or infinity."""
    if bad:
        raise NerveInputError(path, f"non-finite weights in {bad[0]} (and {len(bad) - 1} more "
                              "tensors): the training diverged; use another model file")


def check_payload(data, path) -> None:
    """Refuse a loaded file that is not a nerve-cad model dict."""
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise NerveInputError(path, f"not a nerve-cad model (format != {CHECKPOINT_FORMAT!r})")
    if "config" not in data or "state_dict" not in data:
        raise NerveInputError(path, "checkpoint lacks config or state_dict")


def _config(config, path) -> NerveConfig:
    """The file's NerveConfig; an absurd network is refused before it is built."""
    if not isinstance(config, dict):
        raise NerveInputError(path, "config is not a mapping; not a nerve-cad model")
    for key, limit in (("resolution", MAX_RESOLUTION), ("width", MAX_WIDTH)):
        v = config.get(key)
        if v is not None and not (isinstance(v, int) and 1 <= v <= limit):
            raise NerveInputError(path, f"config {key} {v!r} is not an integer in [1, {limit}]")
    try:
        return NerveConfig(**config)
    except (TypeError, ValueError) as err:
        raise NerveInputError(path, f"checkpoint does not fit the network "
                              f"({first_line(err)})") from err


def check_model_file(data, path, resolution: int | None = None):
    """``(config, threshold, passes)`` of a loaded model dict, checked.

    Raises:
        NerveInputError: not a nerve-cad model, a bad config, a resolution other than the
            one asked, or a bad threshold or passes.
    """
    check_payload(data, path)
    config = _config(data["config"], path)
    if resolution is not None and int(resolution) != config.resolution:
        raise NerveInputError(
            path, f"the model was trained at resolution {config.resolution}, not "
            f"{resolution}; drop the resolution or pass a model trained at that resolution")
    threshold, passes = data.get("threshold", DEFAULT_THRESHOLD), data.get("passes", 1)
    if not (isinstance(threshold, float | int) and 0.0 < float(threshold) < 1.0):
        raise NerveInputError(path, f"threshold {threshold!r} is not a number in (0, 1)")
    if not (isinstance(passes, int) and 1 <= passes <= len(TTA_TRANSFORMS)):
        raise NerveInputError(path, f"passes {passes!r} is not an integer in "
                              f"[1, {len(TTA_TRANSFORMS)}]")
    return config, float(threshold), passes

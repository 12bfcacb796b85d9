"""Training the NerVE network: the options, the learning-rate schedule, the loop.

The losses are ``loss.py``'s, the validation and the threshold choice
``validate.py``'s.

Checkpoints are written by ``checkpoint.save_checkpoint`` (its docstring gives the keys).
``--resume`` continues at the saved epoch and batch (the item order of an epoch is a function
of the seed and the epoch).
"""

from __future__ import annotations

import json
import math
import os
import signal
import threading
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from ..errors import NerveInputError
from .checkpoint import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
    _default_device,
    load_checkpoint,
    save_checkpoint,
)
from .data import NerveDataset, dataset_folders
from .loss import LossWeights, forward_loss
from .metrics import GridMetrics
from .network import NerveConfig, NerveNet
from .parallel import GradientHelpers, split_batch
from .validate import evaluate, val_dataset
from .widen import widen, with_position_input

__all__ = [
    "TrainOptions",
    "TrainResult",
    "learning_rate",
    "native_bfloat16",
    "resolve_precision",
    "train",
]


@dataclass(frozen=True)
class TrainOptions:
    """Options of ``train`` (the CLI's flags)."""

    epochs: int = 4
    lr: float = 1e-3
    schedule: str = "constant"
    lr_final: float = 0.02
    batch_size: int = 2
    seed: int = 0
    max_minutes: float | None = None
    workers: int = 0
    log: str | None = None
    resume: str | None = None
    init: str | None = None
    init_width: int | None = None
    init_position: bool = False
    init_k: int | None = None
    repeats: tuple[int, ...] | None = None
    min_points: int = 4096
    max_points: int = 16384
    augment: bool = True
    rotations: str = "axis"
    noise_probability: float = 0.5
    noise_max_cubes: float = 0.5
    view_probability: float = 0.0
    max_views: int = 3
    threads: int | None = None
    procs: int = 1
    device: str | None = None
    grad_clip: float = 10.0
    precision: str = "float32"
    val_max_items: int | None = None
    progress: bool | None = None
    loss: LossWeights = field(default_factory=LossWeights)


SCHEDULES = ("constant", "cosine")
#: Training precisions: float32 throughout, or the forward under bfloat16 autocast (the
#: weights, their gradients, the optimizer and the losses stay float32); "auto" is
#: :func:`resolve_precision`'s choice for the device.
PRECISIONS = ("auto", "float32", "bfloat16")


def native_bfloat16(device) -> bool:
    """Whether ``device`` computes bfloat16 products in hardware: a CUDA GPU that supports
    bfloat16, or a CPU with AMX tiles or AVX-512 BF16 (elsewhere oneDNN emulates them,
    several times slower than float32)."""
    dev = torch.device(device)
    if dev.type == "cuda":
        return bool(torch.cuda.is_available() and torch.cuda.is_bf16_supported())
    if dev.type != "cpu":
        return False
    checks = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
    return any(bool(getattr(torch.cpu, name, lambda: False)()) for name in checks)


def resolve_precision(precision: str, device) -> str:
    """The training precision that runs: ``precision`` itself, or for "auto" bfloat16 where
    :func:`native_bfloat16` holds and float32 elsewhere.

    Raises:
        NerveInputError: a precision not in ``PRECISIONS``.
    """
    if precision not in PRECISIONS:
        raise NerveInputError(None, f"precision must be one of {PRECISIONS}, got "
                              f"{precision!r}")
    if precision != "auto":
        return precision
    return "bfloat16" if native_bfloat16(device) else "float32"


def learning_rate(step: int, total_steps: int, opts: TrainOptions) -> float:
    """The learning rate of optimizer step ``step`` (0-based) out of ``total_steps``.

    ``constant``: ``opts.lr`` throughout. ``cosine``: from ``opts.lr`` down to
    ``opts.lr * opts.lr_final`` along half a cosine over all ``opts.epochs``; a step past the
    end keeps the final rate. The rate depends on the step alone, so ``--resume`` continues
    the same curve.
    """
    if opts.schedule == "constant":
        return float(opts.lr)
    if opts.schedule != "cosine":
        raise ValueError(f"unknown schedule {opts.schedule!r}; use one of {SCHEDULES}")
    t = min(max(step / max(total_steps, 1), 0.0), 1.0)
    low = float(opts.lr) * float(opts.lr_final)
    return low + 0.5 * (float(opts.lr) - low) * (1.0 + math.cos(math.pi * t))


class TrainResult(NamedTuple):
    """What ``train`` did.

    Attributes:
        output: checkpoint path written.
        epochs_done: completed epochs (all runs together).
        steps: optimizer steps (all runs together).
        items: clouds trained on in this run.
        items_per_s: training throughput of this run (validation excluded).
        stopped: "epochs" (all done), "time" (--max-minutes) or "nothing" (already done).
        val: last validation metrics (None without a val split).
        history: per-epoch records (train losses, val metrics).
        precision: the precision the forward ran in ("float32" or "bfloat16").
    """

    output: Path
    epochs_done: int
    steps: int
    items: int
    items_per_s: float
    stopped: str
    val: GridMetrics | None
    history: list
    precision: str = "float32"


# -- training ------------------------------------------------------------------------------
class _Log:
    def __init__(self, path):
        self.fh = open(path, "a", encoding="utf-8") if path else None  # noqa: SIM115

    def write(self, record: dict) -> None:
        if self.fh is not None:
            self.fh.write(json.dumps(record, allow_nan=False, default=_jsonable) + "\n")
            self.fh.flush()

    def close(self) -> None:
        if self.fh is not None:
            self.fh.close()


def _jsonable(v):
    if isinstance(v, Path):
        return str(v)
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    raise TypeError(f"not JSON serialisable: {type(v).__name__}")


def _clean(d: dict) -> dict:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


def _sigterm_as_interrupt():
    """Make SIGTERM (``kill``, a scheduler's stop) end training as Ctrl-C does: the
    checkpoint is saved at the current batch. Returns the previous handler (None off the
    main thread, where signals cannot be set)."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def _raise(signum, frame):
        raise KeyboardInterrupt

    return signal.signal(signal.SIGTERM, _raise)


def _restore_sigterm(previous) -> None:
    if previous is not None:
        signal.signal(signal.SIGTERM, previous)


def _diverged(output, step: int, what: str) -> NerveInputError:
    """The error that stops a run whose loss or gradient is no longer finite (the weights are
    not saved: the checkpoint on disk, if any, is the last good one)."""
    return NerveInputError(output, f"training diverged at step {step} ({what}); lower --lr "
                           "or resume from the last checkpoint")


def _starting_point(opts: TrainOptions, config: NerveConfig | None):
    """(config, checkpoint to resume or None, checkpoint to fine-tune from or None, the
    latter's config or None)."""
    if opts.resume:
        ckpt = load_checkpoint(opts.resume)
        if "optimizer" not in ckpt:
            raise NerveInputError(
                opts.resume,
                "exported weights hold no optimizer state; resume from a training checkpoint",
            )
        ck_cfg = NerveConfig(**ckpt["config"])
        if config is not None and config.resolution != ck_cfg.resolution:
            raise NerveInputError(
                opts.resume,
                f"checkpoint is at resolution {ck_cfg.resolution}, not {config.resolution}",
            )
        return ck_cfg, ckpt, None, None
    if opts.init:
        init = load_checkpoint(opts.init)  # fine-tuning: its weights, a fresh optimizer
        # its config, at the caller's resolution if another: the weights work in cube units
        # (neighbour offsets and convolutions), so a 32^3 model starts a 64^3 one
        start = NerveConfig(**init["config"])
        config = start if config is None else replace(start, resolution=config.resolution)
        width = opts.init_width or start.width
        if width < start.width:
            raise NerveInputError(opts.init, f"the init is {start.width} wide; a network can "
                                  f"be widened from it, not narrowed to {width}")
        position = start.position_input or bool(opts.init_position)
        k = opts.init_k or start.k  # the encoder's max over neighbours reads any k
        return replace(config, width=width, position_input=position, k=k), None, init, start
    return config or NerveConfig(), None, None, None


def _stop(reason: str, epoch: int, step: int, batch: int | None = None) -> dict:
    """The log record of a stop."""
    record = {"event": "stop", "reason": reason, "epoch": epoch}
    if batch is not None:
        record["batch"] = batch
    return {**record, "step": step}


def _epoch_order(n: int, seed: int, epoch: int) -> list[int]:
    g = torch.Generator().manual_seed(int(seed) * 1_000_003 + int(epoch))
    return torch.randperm(n, generator=g).tolist()


def train(
    dataset: str | os.PathLike | list,
    output: str | os.PathLike,
    *,
    config: NerveConfig | None = None,
    options: TrainOptions | None = None,
) -> TrainResult:
    """Train (or resume training) a NerVE model on a dataset folder.

    Args:
        dataset: folder of items + manifest.json (``train`` and optional ``val`` split), or
            a list of such folders (``options.repeats`` weighs them; val is their union).
        output: checkpoint path, rewritten after every epoch and on a clean stop.
        config: network configuration (ignored on resume: the checkpoint's is used; with
            ``options.init`` only its resolution counts, the rest is the init's).
        options: TrainOptions.

    Returns:
        TrainResult.

    Raises:
        NerveInputError: no training items, a bad resume checkpoint, or a resolution that
            differs from the resumed checkpoint's.

    One long function on purpose: the loop's state (epoch, batch, step, history, clocks) is
    what a checkpoint saves at any stop, and keeping it in one scope keeps that exact.
    """
    from tqdm import tqdm

    opts = options or TrainOptions()
    start_time = time.monotonic()
    dev = torch.device(opts.device) if opts.device else _default_device()
    procs = int(opts.procs)
    if procs < 1 or procs > max(1, int(opts.batch_size)) or (procs > 1 and dev.type != "cpu"):
        raise NerveInputError(None, f"procs must be between 1 and the batch size "
                              f"({opts.batch_size}), and 1 on a GPU; got {procs}")
    threads = opts.threads or (max(1, (os.cpu_count() or 1) // procs) if procs > 1 else None)
    if threads:
        torch.set_num_threads(int(threads))

    # the precision that runs, as the log and the checkpoint record it
    opts = replace(opts, precision=resolve_precision(opts.precision, dev))
    config, ckpt, init, init_config = _starting_point(opts, config)
    seed = int(ckpt["training"]["seed"]) if ckpt else int(opts.seed)
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)

    r = config.resolution
    train_set = NerveDataset(
        dataset,
        split="train",
        resolution=r,
        augment=opts.augment,
        rotations=opts.rotations,
        min_points=opts.min_points,
        max_points=opts.max_points,
        noise_probability=opts.noise_probability,
        noise_max_cubes=opts.noise_max_cubes,
        view_probability=opts.view_probability,
        max_views=opts.max_views,
        seed=seed,
        repeats=opts.repeats,
    )
    if len(train_set) == 0:
        raise NerveInputError(dataset, "no items in the 'train' split")
    val_set = val_dataset(dataset, r, opts.max_points)

    mode = "dense" if dev.type == "cuda" else "sparse"
    if init is None:
        model = NerveNet(config, mode=mode)
    else:
        model = NerveNet(replace(config, width=init_config.width,
                                 position_input=init_config.position_input), mode=mode)
        model.load_state_dict(init["state_dict"])
        if model.config.width < config.width:
            model = widen(model, config.width, seed=seed)
        if config.position_input:
            model = with_position_input(model)
    model = model.to(dev)
    optimizer = torch.optim.Adam(model.parameters(), lr=opts.lr)
    epoch, next_batch, step, history, elapsed_before = 0, 0, 0, [], 0.0
    if ckpt:
        model.load_state_dict(ckpt["state_dict"])
        optimizer.load_state_dict(ckpt["optimizer"])  # the rate is set at every step
        tr = ckpt["training"]
        epoch, next_batch, step = int(tr["epoch"]), int(tr["next_batch"]), int(tr["step"])
        history = list(tr.get("history", []))
        elapsed_before = float(tr.get("elapsed_s", 0.0))

    log = _Log(opts.log)
    opt_record = asdict(replace(opts, loss=None))
    opt_record["loss"] = asdict(opts.loss)
    log.write(
        {
            "event": "start",
            "dataset": [str(f) for f in dataset_folders(dataset)],
            "output": str(output),
            "config": config.to_dict(),
            "options": opt_record,
            "device": str(dev),
            "train_items": len(train_set),
            "val_items": len(val_set),
            "resume_epoch": epoch,
            "resume_batch": next_batch,
            "step": step,
        }
    )

    def payload(ep, nb):
        return {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "config": config.to_dict(),
            "state_dict": {k: v.detach().float().cpu() for k, v in model.state_dict().items()},
            "optimizer": optimizer.state_dict(),
            "training": {
                "epoch": ep,
                "next_batch": nb,
                "step": step,
                "seed": seed,
                "options": opt_record,
                "history": history,
                "dataset": [str(f) for f in dataset_folders(dataset)],
                "elapsed_s": elapsed_before + (time.monotonic() - start_time),
            },
        }

    low = opts.precision == "bfloat16"  # the forward in bfloat16; weights, loss stay float32
    budget = None if opts.max_minutes is None else float(opts.max_minutes) * 60.0
    bs = max(1, int(opts.batch_size))
    n_batches = math.ceil(len(train_set) / bs)
    items_done, train_seconds, stopped, last_val = 0, 0.0, "nothing", None
    if history and history[-1].get("val"):
        v = history[-1]["val"]
        last_val = GridMetrics(**{k: (float("nan") if x is None else x) for k, x in v.items()})
    helpers = None
    if procs > 1 and epoch < opts.epochs:  # a finished run resumed to export takes no step
        helpers = GradientHelpers(model, train_set, procs, threads, opts.loss, low)
    previous_sigterm = _sigterm_as_interrupt()
    try:
        while epoch < opts.epochs:
            stopped = "epochs"
            train_set.set_epoch(epoch)
            order = _epoch_order(len(train_set), seed, epoch)
            todo = order[next_batch * bs :]
            batches = [todo[i : i + bs] for i in range(0, len(todo), bs)]
            # the main process loads its share of each batch (all of it without helpers)
            loader = torch.utils.data.DataLoader(
                train_set,
                batch_sampler=[split_batch(b, procs)[0] for b in batches],
                num_workers=int(opts.workers),
                collate_fn=list,
            )
            model.train()
            sums: dict[str, float] = {}
            n_items_epoch = 0
            bar = tqdm(
                total=n_batches,
                initial=next_batch,
                desc=f"epoch {epoch + 1}",
                unit="batch",
                disable=(None if opts.progress is None else not opts.progress),
            )
            timed_out = False
            t_loop = time.monotonic()  # items/s counts the loading of the items too
            for full, batch in zip(batches, loader, strict=True):
                if budget is not None and time.monotonic() - start_time > budget:
                    timed_out = True
                    break
                t0 = time.monotonic()
                optimizer.zero_grad(set_to_none=True)
                if helpers is not None:
                    helpers.start(epoch, split_batch(full, procs)[1:], 1.0 / len(full))
                item_parts = []
                for item in batch:
                    _, loss, parts = forward_loss(model, item, opts.loss, dev, low=low)
                    if not torch.isfinite(loss):
                        raise _diverged(output, step, f"loss {loss.item()}")
                    (loss / len(full)).backward()
                    item_parts.append(parts)
                if helpers is not None:
                    more, finite = helpers.finish()
                    if not finite:
                        raise _diverged(output, step, "a non-finite loss")
                    item_parts += more
                parts_b: dict[str, float] = {}
                for parts in item_parts:
                    for k, v in parts.items():
                        parts_b[k] = parts_b.get(k, 0.0) + v / len(full)
                        sums[k] = sums.get(k, 0.0) + v
                norm = torch.nn.utils.clip_grad_norm_(
                    model.parameters(), opts.grad_clip if opts.grad_clip else float("inf"))
                if not torch.isfinite(norm):
                    raise _diverged(output, step, f"gradient norm {norm.item()}")
                rate = learning_rate(step, int(opts.epochs) * n_batches, opts)
                for group in optimizer.param_groups:
                    group["lr"] = rate
                optimizer.step()
                step += 1
                next_batch += 1
                items_done += len(full)
                n_items_epoch += len(full)
                train_seconds += time.monotonic() - t_loop
                t_loop = time.monotonic()
                bar.update(1)
                bar.set_postfix(loss=f"{parts_b['loss']:.4f}")
                log.write(
                    {
                        "event": "step",
                        "epoch": epoch,
                        "batch": next_batch,
                        "step": step,
                        **_clean(parts_b),
                        "lr": rate,
                        "seconds": time.monotonic() - t0,
                    }
                )
            bar.close()
            if timed_out:
                stopped = "time"
                save_checkpoint(output, payload(epoch, next_batch))
                log.write(_stop("time", epoch, step, next_batch))
                break
            record = {
                "epoch": epoch + 1,
                "step": step,
                "train": {k: v / max(n_items_epoch, 1) for k, v in sums.items()},
            }
            if len(val_set):
                last_val, val_loss = evaluate(
                    model, val_set, weights=opts.loss, max_items=opts.val_max_items
                )
                record["val"] = last_val.to_json()
                record["val_loss"] = _clean(val_loss)
            record["train"] = _clean(record["train"])
            history.append(record)
            epoch += 1
            next_batch = 0
            save_checkpoint(output, payload(epoch, 0))
            log.write(
                {
                    "event": "epoch",
                    **record,
                    "items_per_s": items_done / train_seconds if train_seconds else None,
                    "elapsed_s": time.monotonic() - start_time,
                }
            )
    except KeyboardInterrupt:
        save_checkpoint(output, payload(epoch, next_batch))
        log.write(_stop("interrupted", epoch, step, next_batch))
        log.close()
        raise
    finally:
        _restore_sigterm(previous_sigterm)
        if helpers is not None:
            helpers.close()
    if stopped == "nothing" and not Path(output).exists():
        save_checkpoint(output, payload(epoch, next_batch))
    if stopped == "epochs":
        log.write(_stop("epochs", epoch, step))
    log.close()
    return TrainResult(
        output=Path(output),
        epochs_done=epoch,
        steps=step,
        items=items_done,
        items_per_s=items_done / train_seconds if train_seconds else 0.0,
        stopped=stopped,
        val=last_val,
        history=history,
        precision=opts.precision,
    )

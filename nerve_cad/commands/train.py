"""Train the NerVE network on a dataset folder (made by build-dataset).

Trains on the manifest's ``train`` split with augmentation (the 48 axis rotations/mirrors,
a random point count, Gaussian noise), validates on the ``val`` split after every epoch
(R_o occupancy recall, P_o precision, C_e face-flag accuracy, D_p point distance in frame
units), and rewrites the checkpoint OUTPUT after every epoch (atomically). --max-minutes stops
cleanly between batches and saves; --resume continues where a checkpoint stopped (same item
order). Shrink a checkpoint for shipping with nerve_cad.model.checkpoint.export_weights.

On a CPU the network runs on the surface cubes only (exact sparse convolution); on a GPU
densely. The forward runs in bfloat16 where the device has it in hardware (a CPU with AMX or
AVX-512 BF16, a GPU) and in float32 elsewhere (--precision auto; the summary says which).
Throughput on the 2-core sandbox: see docs/benchmarks.md, section "Network".

Examples:
  nerve-cad train data/synth -o model.pt --max-minutes 60 --log train.jsonl
  nerve-cad train data/synth -o model.pt --resume model.pt --epochs 8
  nerve-cad train data/synth -o model.pt --epochs 1 --json
  nerve-cad train data/synth -o model.pt --procs 2 --epochs 8   # both cores of a 2-core CPU
  nerve-cad train data/synth -o model.pt --epochs 20 --schedule cosine --max-minutes 110
  nerve-cad train data/synth -o model.pt --max-minutes 60 --export shipped.pt
  nerve-cad train data/real data/synth -o tuned.pt --repeat 3 1 \\
      --init nerve_cad/model/weights/nerve32.pt --epochs 10 --schedule cosine --lr 3e-4
  nerve-cad train data/real data/synth -o fine.pt --resolution 64 --repeat 3 1 \\
      --init nerve_cad/model/weights/nerve32.pt --precision bfloat16 --view-share 0.3
  nerve-cad train data/real data/synth -o wide.pt --repeat 3 1 --width 128 \\
      --init nerve_cad/model/weights/nerve64.pt --epochs 3 --schedule cosine --lr 2e-4
  nerve-cad train data/real data/synth -o placed.pt --repeat 3 1 --position-input \\
      --init nerve_cad/model/weights/nerve64.pt --epochs 2 --schedule cosine --lr 1.5e-4

--export OUT also writes a shippable copy (float32 weights, no optimizer state) with the
occupancy threshold that gives the best F1 of R_o and P_o on the val split; a model loaded
from it uses that threshold unless --threshold is given. Resuming a finished checkpoint
(--resume with the epochs it already has) only exports.
"""

from __future__ import annotations

import json
import math
import sys

from ..errors import NerveInputError
from ..io import check_output_file

HELP = "train the NerVE network on a dataset folder"


def add_arguments(parser) -> None:
    parser.add_argument("dataset", nargs="+",
                        help="dataset folder(s) (items *.npz + manifest.json); several are "
                             "trained on together, val is their val splits together")
    parser.add_argument("--repeat", type=int, nargs="+", metavar="K",
                        help="with several folders: how many times each folder's items come "
                             "per epoch, one count per folder (default: 1 each)")
    parser.add_argument("--init", metavar="WEIGHTS",
                        help="start from these weights (a checkpoint or exported file: its "
                             "config, a fresh optimizer and schedule), e.g. to fine-tune the "
                             "shipped model on new data")
    parser.add_argument("-o", "--output", required=True, help="checkpoint file to write (.pt)")
    parser.add_argument("--epochs", type=int, default=4, help="total epochs (default 4)")
    parser.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (1e-3)")
    parser.add_argument("--schedule", choices=("constant", "cosine"), default="constant",
                        help="learning-rate schedule: constant, or cosine decay over all "
                             "--epochs down to --lr-final times --lr (constant)")
    parser.add_argument("--lr-final", type=float, default=0.02,
                        help="cosine: the last rate as a share of --lr (0.02)")
    parser.add_argument("--resolution", type=int, default=None,
                        help="grid resolution (32; with --init the init's unless given)")
    parser.add_argument("--width", type=int, default=None,
                        help="network feature width (128; with --init the init's, and a "
                             "larger one widens the init's network to it, its outputs kept)")
    parser.add_argument("--neighbours", type=int, default=None, metavar="K",
                        help="neighbours per point the encoder reads, the point included "
                             "(8, the paper's; with --init the init's unless given: the "
                             "encoder pools over a point's neighbours, so the init's weights "
                             "read any number)")
    parser.add_argument("--position-input", action="store_true",
                        help="the encoder also reads each point's place in its cube (with "
                             "--init: added to the init's network at zero weights, its "
                             "outputs kept; a network that reads it keeps it)")
    parser.add_argument("--batch-size", type=int, default=2, help="clouds per step (2)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (0)")
    parser.add_argument("--resume", metavar="CKPT", help="continue from this checkpoint")
    parser.add_argument("--log", metavar="LOG", help="append JSON lines (losses, metrics) here")
    parser.add_argument("--max-minutes", type=float, help="stop cleanly after this long")
    parser.add_argument("--workers", type=int, default=0, help="data loader workers (0)")
    parser.add_argument("--threads", type=int,
                        help="torch CPU threads per process (default: torch's; with "
                        "--procs, the cores shared out)")
    parser.add_argument("--procs", type=int, default=1,
                        help="CPU processes sharing each batch's items (data parallel, the "
                        "same step; at most --batch-size). 2 on a 2-core machine trains "
                        "faster than one process with 2 threads (docs/training.md) (1)")
    parser.add_argument("--min-points", type=int, default=4096, help="augmentation (4096)")
    parser.add_argument("--max-points", type=int, default=16384, help="augmentation (16384)")
    parser.add_argument("--noise-share", type=float, default=0.5,
                        help="augmentation: share of clouds given Gaussian noise (0.5)")
    parser.add_argument("--noise-max", type=float, default=0.5,
                        help="augmentation: largest noise sigma, in cubes l (0.5)")
    parser.add_argument("--view-share", type=float, default=0.0,
                        help="augmentation: share of clouds cut to what 1 to --max-views random "
                        "viewpoints see, as a scan leaves them (0)")
    parser.add_argument("--max-views", type=int, default=3,
                        help="augmentation: most viewpoints of a partial cloud (3)")
    parser.add_argument("--no-augment", action="store_true", help="train without augmentation")
    parser.add_argument("--val-items", type=int, help="validate on at most this many items")
    parser.add_argument("--device", help="torch device (default cuda if available, else cpu)")
    parser.add_argument("--export", metavar="OUT",
                        help="also write shippable weights with the val-chosen threshold")
    parser.add_argument("--passes", type=int, choices=(1, 2, 3, 4), default=1,
                        help="--export: test-time augmentation passes the threshold is chosen "
                             "with and the shipped file uses by default (1)")
    parser.add_argument("--precision", choices=("auto", "float32", "bfloat16"), default="auto",
                        help="training forward pass in float32, or in bfloat16 autocast "
                             "(weights, gradients and losses stay float32; faster on CPUs "
                             "with AMX or AVX-512 BF16 and on GPUs, emulated and several "
                             "times slower on other CPUs); auto: bfloat16 where the device "
                             "has it in hardware, else float32 (auto)")
    parser.add_argument("--json", action="store_true", help="print one JSON summary")


def _export(args, checkpoint) -> dict:
    """Choose the occupancy threshold on the val split and write shippable weights."""
    from ..model.checkpoint import export_weights, load_model
    from ..model.validate import choose_threshold, val_dataset

    model = load_model(checkpoint, device="cpu")
    val = val_dataset(args.dataset, model.config.resolution, args.max_points)
    if len(val) == 0:
        raise NerveInputError(" ".join(args.dataset), "no val items to choose the threshold on")
    best, table = choose_threshold(model, val, max_items=args.val_items, passes=args.passes)
    out = export_weights(checkpoint, args.export, threshold=best, passes=args.passes)
    return {"path": str(out), "threshold": best, "passes": args.passes, "val": table}


def _check_device(name: str) -> None:
    """Refuse a torch device that does not exist here, before any work."""
    import torch

    try:
        dev = torch.device(name)
    except (RuntimeError, ValueError) as err:
        raise NerveInputError(None, f"--device {name!r} is not a torch device ({err}); use "
                              "cpu or cuda") from err
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise NerveInputError(None, f"--device {name}: no CUDA GPU here; use --device cpu")
    if dev.type not in ("cpu", "cuda"):
        raise NerveInputError(None, f"--device {name}: only cpu and cuda are supported")


def _check_numbers(args) -> None:
    """Refuse flag values outside their ranges, before any data is read."""
    from ..model.checkpoint import MAX_RESOLUTION

    for name in ("epochs", "batch_size", "width", "min_points", "max_points"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            raise NerveInputError(None, f"--{name.replace('_', '-')} must be >= 1")
    if args.neighbours is not None and args.neighbours < 2:
        raise NerveInputError(None, f"--neighbours must be >= 2 (the point and one "
                              f"neighbour), got {args.neighbours}")
    if args.min_points > args.max_points:
        raise NerveInputError(None, "--min-points must not exceed --max-points")
    if args.resolution is not None and not 8 <= args.resolution <= MAX_RESOLUTION:
        raise NerveInputError(None, f"--resolution must be in [8, {MAX_RESOLUTION}]")
    for name in ("lr", "lr_final", "noise_share", "noise_max", "view_share", "max_minutes"):
        value = getattr(args, name)
        if value is not None and not math.isfinite(value):
            raise NerveInputError(None, f"--{name.replace('_', '-')} must be a finite number, "
                                  f"got {value}")
    if args.threads is not None and args.threads < 1:
        raise NerveInputError(None, f"--threads must be >= 1, got {args.threads}")
    if not 1 <= args.procs <= args.batch_size:
        raise NerveInputError(None, f"--procs must be between 1 and --batch-size "
                              f"({args.batch_size}), got {args.procs}")
    if args.procs > 1 and args.device is not None and args.device.startswith("cuda"):
        raise NerveInputError(None, "--procs is for CPU training; on a GPU leave it at 1")
    if args.workers < 0:
        raise NerveInputError(None, f"--workers must be >= 0, got {args.workers}")
    if args.device is not None:
        _check_device(args.device)
    if not 0 <= args.noise_share <= 1:
        raise NerveInputError(None, "--noise-share must be between 0 and 1")
    if not args.noise_max >= 0:
        raise NerveInputError(None, "--noise-max must be >= 0")
    if not 0 <= args.view_share <= 1:
        raise NerveInputError(None, "--view-share must be between 0 and 1")
    if args.max_views < 1:
        raise NerveInputError(None, "--max-views must be >= 1")
    if not args.lr > 0:
        raise NerveInputError(None, "--lr must be > 0")
    if not 0 <= args.lr_final <= 1:
        raise NerveInputError(None, "--lr-final must be between 0 and 1")
    if args.repeat is not None and (len(args.repeat) != len(args.dataset)
                                    or min(args.repeat) < 1):
        raise NerveInputError(None, f"--repeat needs one count >= 1 per dataset folder "
                              f"({len(args.dataset)}), got {args.repeat}")
    if args.init and args.resume:
        raise NerveInputError(args.init, "--init and --resume exclude each other: a resumed "
                              "checkpoint holds its own weights")


def run(args) -> int:
    from ..model.network import NerveConfig
    from ..model.train import TrainOptions, train

    _check_numbers(args)
    # every output checked before the first epoch, not after it
    check_output_file(args.output)
    for extra in (args.log, args.export):
        if extra:
            check_output_file(extra)
    if args.export and not args.resume:
        from ..model.validate import val_dataset

        if len(val_dataset(args.dataset, args.resolution or 32, args.max_points)) == 0:
            raise NerveInputError(" ".join(args.dataset), "no val items to choose the "
                                  "--export threshold on; build the dataset with a val split")
    options = TrainOptions(
        epochs=args.epochs,
        lr=args.lr,
        schedule=args.schedule,
        lr_final=args.lr_final,
        batch_size=args.batch_size,
        seed=args.seed,
        max_minutes=args.max_minutes,
        workers=args.workers,
        log=args.log,
        resume=args.resume,
        init=args.init,
        init_width=args.width if args.init else None,
        init_position=bool(args.position_input and args.init),
        init_k=args.neighbours if args.init else None,
        repeats=tuple(args.repeat) if args.repeat else None,
        min_points=args.min_points,
        max_points=args.max_points,
        augment=not args.no_augment,
        noise_probability=args.noise_share,
        noise_max_cubes=args.noise_max,
        view_probability=args.view_share,
        max_views=args.max_views,
        threads=args.threads,
        procs=args.procs,
        device=args.device,
        val_max_items=args.val_items,
        precision=args.precision,
        progress=None if not args.json else False,
    )
    result = train(
        args.dataset,
        args.output,
        config=(None if (args.init or args.resume) and args.resolution is None
                else NerveConfig(resolution=args.resolution or 32, width=args.width or 128,
                                 k=args.neighbours or NerveConfig.k,
                                 position_input=args.position_input)),
        options=options,
    )
    exported = None
    if args.export:
        exported = _export(args, result.output)
    summary = {
        "output": str(result.output),
        "export": exported,
        "epochs_done": result.epochs_done,
        "steps": result.steps,
        "items": result.items,
        "items_per_s": round(result.items_per_s, 4),
        "precision": result.precision,
        "stopped": result.stopped,
        "val": result.val.to_json() if result.val is not None else None,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        v = summary["val"]
        tail = ""
        if v:
            fmt = {k: ("n/a" if v[k] is None else f"{v[k]:.3f}") for k in v}
            tail = (
                f"; val R_o {fmt['recall']} P_o {fmt['precision']} "
                f"C_e {fmt['face_accuracy']} D_p {fmt['point_distance']}"
            )
        print(
            f"{result.output}: {result.epochs_done} epochs, {result.steps} steps, "
            f"{result.items_per_s:.2f} items/s ({result.precision}), stopped: "
            f"{result.stopped}{tail}",
            file=sys.stdout,
        )
    return 0

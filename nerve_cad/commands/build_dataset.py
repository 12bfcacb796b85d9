"""Build NerVE training items from CAD models: one {id}.npz per model plus manifest.json.

INPUT is a STEP file (.step/.stp), a folder of STEP files, or an ABC-layout folder (files
named {id}_{hash}_{kind}_{index}: the features YAML's sharp curves with the model's
trimesh OBJ, or with its STEP when the OBJ is absent). Each item holds the surface point
cloud in the normalised frame, the frame, the GT polyline and the NerVE grid at every
--resolution (keys in docs/dataset-format.md).

Re-running the same command skips the items already built with the same parameters from
the same files (a source whose content changed is rebuilt); a run killed at any moment
leaves no half-written file. One build at a time may write into a folder, and a folder keeps
the parameters of its manifest (other ones are refused unless --rebuild).

A model that cannot be used (unreadable, no sharp curves, no surface), that crashes
OpenCascade or that runs past --timeout is recorded in the manifest with the reason, and the
run goes on: every model is built in a worker process of its own, replaced when it dies.

Exit codes: 0 all items built or skipped; 1 some models failed (see manifest.json);
2 bad usage (missing input, bad option).

Examples:
  nerve-cad build-dataset ../shared/abc -o data/abc --workers 2
  nerve-cad build-dataset part.step other.stp -o data/parts --resolution 32 64 128
  nerve-cad build-dataset models/ -o data/noisy --noise 0.25 --seed 1 --json
  nerve-cad build-dataset models/ -o data/scans --scan-views 3 --seed 2
  nerve-cad build-dataset abc_chunk_0000/ -o /shared/ds --scheduler tcp://head:8786
  nerve-cad build-dataset ../shared/abc -o data/abc --scheduler local --workers 2
"""

from __future__ import annotations

import json
import sys

from . import add_timeout_argument

HELP = "build NerVE training items (.npz + manifest.json) from STEP / ABC models"

__all__ = ["HELP", "add_arguments", "run"]


def add_arguments(parser) -> None:
    parser.add_argument("inputs", nargs="+", metavar="INPUT",
                        help="STEP files, folders of STEP files, ABC-layout folders")
    parser.add_argument("-o", "--output", required=True, metavar="OUT",
                        help="output folder (created)")
    parser.add_argument("--resolution", type=int, nargs="+", default=[32, 64], metavar="R",
                        help="grid resolutions (default: 32 64)")
    parser.add_argument("--points", type=int, default=16384,
                        help="points sampled on each surface (default: 16384)")
    parser.add_argument("--noise", type=float, default=0.0,
                        help="Gaussian noise sigma in cube edges l = 2/r of the first "
                        "resolution (default: 0)")
    parser.add_argument("--scan-views", type=int, default=0, metavar="N",
                        help="make each cloud a simulated scan from N views (nerve-cad scan's "
                        "default scanner; at most --points of its points) instead of "
                        "area-uniform surface samples (default: 0, surface samples)")
    parser.add_argument("--seed", type=int, default=0, help="base seed (default: 0)")
    parser.add_argument("--workers", type=int, default=1,
                        help="worker processes (default: 1)")
    add_timeout_argument(parser, "one model", "it is killed and recorded as failed")
    parser.add_argument("--split", type=float, nargs=3, default=[0.8, 0.1, 0.1],
                        metavar=("TRAIN", "VAL", "TEST"),
                        help="split fractions by id hash (default: 0.8 0.1 0.1)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="build on a Dask cluster: a scheduler's address (tcp://host:8786) "
                        "or 'local' for a LocalCluster of --workers processes here (needs "
                        "pip install -e '.[cluster]'; see docs/cluster.md)")
    parser.add_argument("--worker-memory", metavar="SIZE",
                        help="--scheduler local: memory limit per Dask worker, e.g. 4GiB "
                        "(default: Dask's share of this machine)")
    parser.add_argument("--rebuild", action="store_true",
                        help="build into a folder whose manifest has other parameters "
                        "(every item is rebuilt with the new ones); without it that is refused")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON summary object on stdout")


def run(args) -> int:
    from converters.cad_model import build_cad_dataset

    from ..data.dataset import BuildOptions
    from ..errors import NerveInputError

    if args.scheduler is not None:
        from ..cluster import require_dask

        require_dask()
    elif args.worker_memory is not None:
        raise NerveInputError(None, "--worker-memory applies to --scheduler local only")
    options = BuildOptions(out_dir=args.output, resolutions=tuple(args.resolution),
                           points=args.points, noise=args.noise, seed=args.seed,
                           split=tuple(args.split), scan_views=args.scan_views)
    manifest = build_cad_dataset(args.inputs, args.output, options, workers=args.workers,
                             timeout=args.timeout, progress=not args.json,
                             rebuild=args.rebuild, scheduler=args.scheduler,
                             memory_limit=args.worker_memory)
    summary = {
        "output": args.output,
        "manifest": manifest.path,
        "items": len(manifest.items),
        "ok": manifest.count("ok"),
        "skipped": manifest.count("skipped"),
        "failed": manifest.count("failed"),
        "failures": [{"id": i.id, "reason": i.reason} for i in manifest.items
                     if i.status == "failed"],
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{summary['items']} models: {summary['ok']} built, {summary['skipped']} "
              f"already built, {summary['failed']} failed; manifest {manifest.path}")
        for f in summary["failures"]:
            print(f"  failed {f['id']}: {f['reason']}", file=sys.stderr)
    return 1 if summary["failed"] else 0

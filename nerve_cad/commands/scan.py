"""Simulate a structured-light scan of a part (ray casting from a few viewpoints); no
reflectance, no registration error between views, no lens distortion.

PART is a STEP file (meshed by OpenCascade) or a mesh (OBJ, STL, OFF). From each of --views
viewpoints (spread over a sphere, turned by --seed) a pinhole camera at --distance part radii
casts --pixels x --pixels rays; the first hits are the view's points. What that gives, as a
scanner does: occluded sides and holes left dark, density that falls with range and angle,
depth noise along the ray that grows with the square of the range and at grazing angles
(--noise, as a share of the part's diagonal at the working distance), no return past
--max-angle degrees of incidence, random dropouts (--dropout) and a few outliers at a wrong
depth (--outliers). The cloud is written in the part's own units (PLY, XYZ or NPY).

--json prints {"input", "output", "points", "views", "per_view", "outliers", "options"}.

Examples:
  nerve-cad scan part.step -o cloud.ply
  nerve-cad scan part.step -o one_side.ply --views 1 --seed 4
  nerve-cad scan part.stl -o noisy.ply --noise 0.002 --dropout 0.1 --json
  nerve-cad scan part.step -o cloud.ply && nerve-cad extract cloud.ply -o edges.step
"""

from __future__ import annotations

import json

from ..errors import NerveInputError

HELP = "simulate a structured-light scan of a STEP or mesh part (ray casting) -> point file"


def add_arguments(parser) -> None:
    from converters.scansim import ScanOptions

    d = ScanOptions()
    parser.add_argument("part", help="STEP (.step .stp) or mesh (.obj .stl .off) file")
    parser.add_argument("-o", "--output", required=True, help="point file to write (.ply .xyz "
                        ".npy)")
    parser.add_argument("--views", type=int, default=d.views, help=f"viewpoints ({d.views})")
    parser.add_argument("--pixels", type=int, default=d.pixels,
                        help=f"rays per image side ({d.pixels})")
    parser.add_argument("--distance", type=float, default=d.distance,
                        help=f"camera distance in part radii ({d.distance})")
    parser.add_argument("--noise", type=float, default=d.noise,
                        help=f"depth noise sigma at the working distance, share of the part's "
                        f"diagonal ({d.noise})")
    parser.add_argument("--max-angle", type=float, default=d.max_angle,
                        help=f"largest incidence angle that returns light, degrees "
                        f"({d.max_angle:g})")
    parser.add_argument("--dropout", type=float, default=d.dropout,
                        help=f"share of returns lost at random ({d.dropout})")
    parser.add_argument("--outliers", type=float, default=d.outliers,
                        help=f"share of returns at a wrong depth ({d.outliers})")
    parser.add_argument("--seed", type=int, default=0, help="viewpoints and noise (0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args) -> int:
    import numpy as np

    from converters.part_mesh import load_part_mesh
    from converters.points import save_points
    from converters.scansim import ScanOptions, simulate_scan

    from ..io import check_output_file

    try:
        options = ScanOptions(views=args.views, pixels=args.pixels, distance=args.distance,
                              noise=args.noise, max_angle=args.max_angle,
                              dropout=args.dropout, outliers=args.outliers)
    except ValueError as err:
        raise NerveInputError(None, str(err).split(", got ")[0]) from err
    out = check_output_file(args.output)
    vertices, faces = load_part_mesh(args.part)
    scan = simulate_scan(vertices, faces, options, seed=args.seed)
    if len(scan.points) == 0:
        raise NerveInputError(args.part, "no ray hit the part; is the mesh empty or "
                              "degenerate?")
    save_points(scan.points, out)
    per_view = np.bincount(scan.view, minlength=options.views).tolist()
    report = {"input": str(args.part), "output": str(out), "points": int(len(scan.points)),
              "views": options.views, "per_view": per_view,
              "outliers": int(scan.outlier.sum()), "options": options.__dict__}
    if args.json:
        print(json.dumps(report))
    else:
        print(f"{args.part}: {report['points']} points from {options.views} views "
              f"({', '.join(map(str, per_view))}), {report['outliers']} outliers -> {out}")
    return 0

"""Build the shipped example: a flanged angle bracket (STEP) and a simulated scan of it (PLY).

The part is an ordinary machine bracket, about 64 x 44 x 48 mm, not one of the synthetic
training parts: a base plate with two countersunk screw holes and a slot, an upright flange
with a chamfered through bore and two M5 clearance holes, a triangular stiffening rib, a
fillet along the inner corner and chamfers on the outer edges.

Outputs (the part's own millimetre coordinates):

- ``part.step``: the solid, written with OCC's STEP writer (status checked, atomic replace).
- ``scan.ply``: 16384 points sampled area-uniformly on the tessellation of the solid as read
  back from ``part.step`` (``converters.step.mesh.mesh_shape``), seeded, Gaussian noise sigma
  0.02 mm; binary float32 PLY (~200 KB).

Usage:
    python examples/make_example.py [--out examples] [--points 16384] [--noise 0.02]
    nerve-cad inspect examples/part.step
    nerve-cad inspect examples/scan.ply
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # run from a checkout without installing

SEED = 2023
POINTS = 16384
NOISE_MM = 0.02
LINEAR_DEFLECTION_MM = 0.02
ANGULAR_DEFLECTION = 0.2


def build_bracket():
    """The bracket as one cadquery Solid (mm); every cut placed in global coordinates."""
    import cadquery as cq

    length, depth, plate = 64.0, 44.0, 8.0  # base plate along x, y; thickness z
    height, web = 48.0, 8.0  # upright flange: top height and thickness, at the back (y max)
    y_web = depth / 2 - web  # the flange's front face
    bore_z, bore_d, hole_d = 32.0, 14.0, 5.5

    def near(x, y, z, tol=0.5):  # edges whose centre lies in a small box around a point
        return cq.selectors.BoxSelector((x - tol, y - tol, z - tol), (x + tol, y + tol, z + tol))

    base = cq.Workplane("XY").box(length, depth, plate, centered=(True, True, False))
    flange = cq.Workplane("XY").box(length, web, height, centered=(True, False, False))
    body = base.union(flange.translate((0, y_web, 0)))
    body = body.edges(near(0, y_web, plate)).fillet(5.0)  # inner corner, along x

    # Triangular stiffening rib in the middle (YZ plane, 6 mm thick), below the bore.
    rib = (
        cq.Workplane("YZ")
        .polyline([(y_web, plate), (y_web, 20.0), (y_web - 12.0, plate)])
        .close()
        .extrude(3.0, both=True)
    )
    body = body.union(rib)

    solid = body.val()
    cut = []
    # Through bore and two clearance holes in the flange, along y.
    for x, d in ((0.0, bore_d), (-22.0, hole_d), (22.0, hole_d)):
        cut.append(
            cq.Solid.makeCylinder(
                d / 2, web + 2.0, cq.Vector(x, y_web - 1.0, bore_z), cq.Vector(0, 1, 0)
            )
        )
    # Two countersunk M6 holes in the plate: 6.6 through, 12.4 x 90 degrees at the top.
    for x in (-20.0, 20.0):
        cut.append(cq.Solid.makeCylinder(3.3, plate + 2.0, cq.Vector(x, -4.0, -1.0)))
        cut.append(
            cq.Solid.makeCone(6.7, 3.3, 3.4, cq.Vector(x, -4.0, plate + 0.5), cq.Vector(0, 0, -1))
        )
    for c in cut:
        solid = solid.cut(c)
    # An adjustment slot near the front of the plate.
    slot = cq.Workplane("XY", origin=(0, -12.0, -1.0)).slot2D(16.0, 6.0).extrude(plate + 2.0)
    body = cq.Workplane("XY").add(solid.cut(slot.val()))

    # Chamfers: the bore's back rim, the flange's top back edge, the plate's front top edge.
    body = body.edges(near(0, depth / 2, bore_z)).chamfer(1.0)
    body = body.edges(near(0, depth / 2, height)).chamfer(2.0)
    body = body.edges(near(0, -depth / 2, plate)).chamfer(1.5)
    return body


def write_step_shape(shape, path: Path) -> None:
    """Write an OCC shape to STEP (AP214, mm), checking the writer's status; atomic."""
    from OCP.IFSelect import IFSelect_ReturnStatus
    from OCP.Interface import Interface_Static
    from OCP.STEPControl import STEPControl_AsIs, STEPControl_Writer

    from converters.occ import quiet

    with quiet():
        writer = STEPControl_Writer()
        Interface_Static.SetCVal_s("write.step.unit", "MM")
        Interface_Static.SetCVal_s("write.step.schema", "AP214IS")
        status = writer.Transfer(shape, STEPControl_AsIs)
    if status != IFSelect_ReturnStatus.IFSelect_RetDone:
        raise RuntimeError(f"STEP transfer of the bracket failed: {status}")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        with quiet():
            status = writer.Write(tmp)
        if status != IFSelect_ReturnStatus.IFSelect_RetDone:
            raise RuntimeError(f"writing {path} failed: {status}")
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)  # mkstemp makes 0600
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=HERE, help="output folder")
    parser.add_argument("--points", type=int, default=POINTS)
    parser.add_argument("--noise", type=float, default=NOISE_MM, help="sigma in mm")
    parser.add_argument("--seed", type=int, default=SEED)
    args = parser.parse_args(argv)

    from converters.points import save_points
    from converters.step.mesh import mesh_shape
    from converters.step.read import read_step
    from nerve_cad.data.sampling import sample_surface

    args.out.mkdir(parents=True, exist_ok=True)
    solid = build_bracket().val()
    if not solid.isValid():
        raise RuntimeError("the bracket solid is not valid")
    step_path = args.out / "part.step"
    write_step_shape(solid.wrapped, step_path)

    shape = read_step(step_path)  # sample what the file holds, in its coordinates
    mesh = mesh_shape(
        shape, linear_deflection=LINEAR_DEFLECTION_MM, angular_deflection=ANGULAR_DEFLECTION
    )
    pts = sample_surface(mesh.vertices, mesh.faces, args.points, seed=args.seed, noise=args.noise)
    scan_path = save_points(pts, args.out / "scan.ply")

    lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
    print(f"{step_path}: {step_path.stat().st_size} bytes, bbox {lo.round(3)} .. {hi.round(3)}")
    print(f"{scan_path}: {len(pts)} points, {scan_path.stat().st_size} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Seeded random mechanical parts for a synthetic CAD corpus (the one core module using cadquery).

``make_part(seed, index)`` builds one valid solid from a random recipe: a base body (plate,
block, disc, shaft, L-bracket, shelled housing, revolved spline profile, loft, polygon or
spline extrusion) followed by a few features (through, blind, countersunk and counterbored
holes, pockets, slots, bosses, ribs, steps, elliptic, polygon and spline cuts, fillets,
chamfers). Parts are axis-aligned and scaled to an overall size between 1 mm and 500 mm.

``make_part(..., mix="real-misses")`` draws from a second table that adds what the model
misses on real ABC parts (docs/training.md): flanges with bolt circles, thin bent sheets and
covers with hole rows, grooved and chamfered shafts (close parallel circle pairs), hole
patterns, parallel slot arrays, hexagonal recesses, grooves. The default mix is untouched:
its draws, and so its parts, are the same byte for byte. That mix's kinds and generators are
in synth_miss.py; the default kinds, their weights and the draw helpers both mixes use are
in synth_common.py; this module draws the default kinds, runs the draw and checks the part.

The recipe is drawn from ``numpy.random.default_rng([seed, index, attempt])`` (another mix
appends its position in MIXES: a stream of its own); a draw that gives an invalid or
multi-solid shape (BRepCheck) is redrawn with the next ``attempt``, so the same
``(seed, index)`` always yields the same part.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..constants import ABC_MESH_ANGULAR_DEFLECTION, ABC_MESH_DEFLECTION_FRACTION
from .synth_common import _BASE_WEIGHTS, _FEATURE_WEIGHTS, BASE_KINDS, FEATURE_KINDS, _points, _u
from .synth_miss import (
    _MISS_BASE_WEIGHTS,
    _MISS_FEATURE_WEIGHTS,
    _MISS_FINAL_FILLET_P,
    MISS_BASE_KINDS,
    MISS_FEATURE_KINDS,
    _miss_base,
    _miss_feature,
)

__all__ = [
    "PartSpec", "make_part", "BASE_KINDS", "FEATURE_KINDS", "MAX_ATTEMPTS", "MIXES",
    "MISS_BASE_KINDS", "MISS_FEATURE_KINDS",
]  # fmt: skip

#: Redraws before make_part gives up on an index.
MAX_ATTEMPTS = 8
#: Overall part size range (largest bounding-box side), millimetres, drawn log-uniformly.
SIZE_RANGE_MM = (1.0, 500.0)
# Number of drawn features per part: geometric with this success probability (mean 1/p),
# capped; ABC's parts range from a few to hundreds of sharp curves.
_FEATURE_COUNT_P = 0.22
_MAX_FEATURES = 14
# Chance of a final fillet after the drawn features.
_FINAL_FILLET_P = 0.35
# Nominal modelling size: bodies are built about this big, then scaled.
_NOMINAL = 100.0

#: Named draw tables for make_part(mix=...) and ``nerve-cad synth --mix``.
MIXES = ("default", "real-misses")


@dataclass(frozen=True)
class PartSpec:
    """The recipe of one synthetic part.

    Attributes:
        seed, index: what make_part was called with.
        attempt: which redraw gave a valid solid (0 = first draw).
        base: one of BASE_KINDS (or MISS_BASE_KINDS).
        features: the features applied, in order (a feature that OCC refused is left out).
        size_mm: largest bounding-box side of the final part.
        mix: the draw table (one of MIXES); base and features come from its kinds.
    """

    seed: int
    index: int
    attempt: int
    base: str
    features: tuple[str, ...]
    size_mm: float
    mix: str = "default"

    @property
    def name(self) -> str:
        """Short readable name, e.g. ``plate+through_hole+fillet@37.2mm``."""
        return "+".join((self.base, *self.features)) + f"@{self.size_mm:.3g}mm"


# ----------------------------------------------------------------------------- base bodies


def _base(cq, rng, kind: str):
    """Return (workplane with one solid, has_flat_top)."""
    W = cq.Workplane
    if kind == "plate":
        L, B = _u(rng, 60, 100), _u(rng, 30, 90)
        return W("XY").box(L, B, _u(rng, 4, 15)), True
    if kind == "block":
        return W("XY").box(_u(rng, 40, 100), _u(rng, 40, 100), _u(rng, 30, 90)), True
    if kind == "disc":
        return W("XY").circle(_u(rng, 25, 50)).extrude(_u(rng, 5, 30)), True
    if kind == "shaft":
        n = int(rng.integers(2, 5))
        z, pts = 0.0, [(0.0, 0.0)]
        for _ in range(n):
            r = _u(rng, 6, 25)
            pts.append((r, z))
            z += _u(rng, 15, 40)
            pts.append((r, z))
        pts.append((0.0, z))
        return W("XZ").polyline(pts).close().revolve(360, (0, 0, 0), (0, 1, 0)), True
    if kind == "bracket":
        L, H, t = _u(rng, 40, 100), _u(rng, 30, 90), _u(rng, 4, 15)
        pts = [(0, 0), (L, 0), (L, t), (t, t), (t, H), (0, H)]
        return W("XZ").polyline(pts).close().extrude(-_u(rng, 20, 80)), False
    if kind == "housing":
        L, B, H = _u(rng, 50, 100), _u(rng, 40, 100), _u(rng, 25, 70)
        t = _u(rng, 2, 6)
        body = W("XY").box(L, B, H)
        if rng.random() < 0.5:
            body = body.edges("|Z").fillet(_u(rng, t + 1, min(L, B) * 0.2))
        return body.faces(">Z").shell(-t), False
    if kind == "revolve_spline":
        n = int(rng.integers(3, 6))
        h = _u(rng, 40, 100)
        zs = np.linspace(0, h, n)
        rs = [_u(rng, 10, 35) for _ in zs]
        prof = [(r, float(z)) for r, z in zip(rs, zs, strict=True)]
        wp = W("XZ").moveTo(0, 0).lineTo(*prof[0]).spline(prof[1:], includeCurrent=True)
        return wp.lineTo(0, h).close().revolve(360, (0, 0, 0), (0, 1, 0)), True
    if kind == "loft":
        h = _u(rng, 30, 90)
        a, b = _u(rng, 40, 90), _u(rng, 40, 90)
        top = rng.integers(3)
        wp = W("XY").rect(a, b).workplane(offset=h)
        if top == 0:
            wp = wp.circle(_u(rng, 10, min(a, b) / 2))
        elif top == 1:
            wp = wp.rect(_u(rng, 10, a), _u(rng, 10, b))
        else:
            wp = wp.ellipse(_u(rng, 15, a / 2), _u(rng, 8, b / 3))
        return wp.loft(ruled=bool(rng.random() < 0.4)), True
    if kind == "polygon_prism":
        return W("XY").polygon(int(rng.integers(3, 9)), _u(rng, 50, 100)).extrude(
            _u(rng, 8, 60)
        ), True
    if kind == "spline_prism":
        n = int(rng.integers(5, 9))
        ang = np.linspace(0, 2 * np.pi, n, endpoint=False) + rng.uniform(-0.2, 0.2, n)
        rad = rng.uniform(30, 50, n)
        pts = [
            (float(r * math.cos(a)), float(r * math.sin(a))) for r, a in zip(rad, ang, strict=True)
        ]
        return W("XY").spline(pts, periodic=True).close().extrude(_u(rng, 8, 50)), True
    raise ValueError(f"unknown base kind {kind!r}")


# ----------------------------------------------------------------------------- features


def _top(wp):
    """Workplane on the highest planar face, origin at the face's centre, plus its half sizes."""
    face = wp.faces(">Z")
    bb = face.val().BoundingBox()
    plane = face.workplane(centerOption="CenterOfBoundBox")
    return plane, 0.5 * bb.xlen, 0.5 * bb.ylen


def _blob_outline(rng, hx, hy, small, *, margin: float, max_swell: float) -> list:
    """4-6 (x, y) points around a random centre on the top face, for a periodic spline.

    Radius r in [0.15, 0.4] * small, the centre at least ``margin * r`` inside the face,
    each point's distance r * U(0.6, max_swell).
    """
    r = _u(rng, 0.15, 0.4) * small
    (p,) = _points(rng, hx, hy, margin * r, 1)
    n = int(rng.integers(4, 7))
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    rad = r * rng.uniform(0.6, max_swell, n)
    return [
        (float(p[0] + q * math.cos(a)), float(p[1] + q * math.sin(a)))
        for q, a in zip(rad, ang, strict=True)
    ]


def _feature(cq, wp, rng, kind: str):
    """Apply one feature; return the new workplane (raises on OCC failure).

    Long on purpose: one short branch per feature kind, read as a table of the corpus's
    features; each branch draws its own sizes from ``rng`` in a fixed order (the corpus is
    reproducible byte for byte, so a branch's draws must not move)."""
    bb = wp.val().BoundingBox()
    zsize = bb.zlen
    if kind == "fillet":
        sel = ("|Z", ">Z", "<Z", "|X", "|Y")[int(rng.integers(5))]
        return wp.edges(sel).fillet(_u(rng, 0.5, 4.0))
    if kind == "chamfer":
        sel = ("|Z", ">Z", "<Z", ">X")[int(rng.integers(4))]
        return wp.edges(sel).chamfer(_u(rng, 0.5, 3.0))
    if kind == "cross_hole":  # horizontal drill: BSpline where it meets curved faces
        along_x = rng.random() < 0.5
        span = bb.ylen if along_x else bb.xlen
        r = _u(rng, 0.05, 0.2) * min(span, zsize)
        c_side = _u(rng, -0.5, 0.5) * (span - 2.5 * r)
        cz = bb.zmin + _u(rng, 0.3, 0.7) * zsize
        length = 4 * max(bb.xlen, bb.ylen, zsize)
        if along_x:
            base = cq.Vector(bb.center.x - length / 2, bb.center.y + c_side, cz)
            axis = cq.Vector(1, 0, 0)
        else:
            base = cq.Vector(bb.center.x + c_side, bb.center.y - length / 2, cz)
            axis = cq.Vector(0, 1, 0)
        return wp.cut(cq.Solid.makeCylinder(r, length, base, axis))
    if kind == "angled_hole":  # tilted drill: ellipses on planar faces
        a = math.radians(_u(rng, 15, 55)) * (1 if rng.random() < 0.5 else -1)
        axis = (
            cq.Vector(math.sin(a), 0, math.cos(a))
            if rng.random() < 0.5
            else cq.Vector(0, math.sin(a), math.cos(a))
        )
        r = _u(rng, 0.04, 0.15) * min(bb.xlen, bb.ylen)
        p = cq.Vector(
            bb.center.x + _u(rng, -0.3, 0.3) * bb.xlen,
            bb.center.y + _u(rng, -0.3, 0.3) * bb.ylen,
            bb.zmax,
        )
        length = 4 * max(bb.xlen, bb.ylen, zsize)
        if rng.random() < 0.5:  # through
            return wp.cut(cq.Solid.makeCylinder(r, length, p - axis * (length / 2), axis))
        depth = zsize * _u(rng, 0.2, 0.6)
        return wp.cut(cq.Solid.makeCylinder(r, length, p - axis * depth, axis))
    if kind == "bevel_cut":  # slanted plane across a corner or a rim
        a = _u(rng, 20, 65)
        big = 4 * max(bb.xlen, bb.ylen, zsize)
        rot_axis = (0, 1, 0) if rng.random() < 0.5 else (1, 0, 0)
        sign = 1 if rng.random() < 0.5 else -1
        px = bb.center.x + sign * _u(rng, 0.15, 0.45) * bb.xlen
        py = bb.center.y + sign * _u(rng, 0.15, 0.45) * bb.ylen
        pz = bb.zmax - _u(rng, 0.1, 0.4) * zsize
        cutter = cq.Solid.makeBox(big, big, big, cq.Vector(-big / 2, -big / 2, 0))
        ang = sign * a if rot_axis == (0, 1, 0) else -sign * a
        cutter = cutter.rotate(cq.Vector(0, 0, 0), cq.Vector(*rot_axis), ang)
        return wp.cut(cutter.translate(cq.Vector(px, py, pz)))
    if kind == "step":
        sx, sy = bb.xlen * _u(rng, 0.2, 0.5), bb.ylen * _u(rng, 0.2, 1.01)
        depth = zsize * _u(rng, 0.2, 0.6)
        cx = bb.xmax - sx / 2 if rng.random() < 0.5 else bb.xmin + sx / 2
        cy = bb.ymax - sy / 2 if rng.random() < 0.5 else bb.ymin + sy / 2
        cutter = (
            cq.Workplane("XY").box(sx, sy, depth).translate((cx, cy, bb.zmax - depth / 2 + 1e-3))
        )
        return wp.cut(cutter)
    plane, hx, hy = _top(wp)
    small = min(hx, hy)
    if small < 3:
        raise ValueError("top face too small")
    depth = zsize * _u(rng, 0.15, 0.6)
    if kind in ("through_hole", "blind_hole", "csk_hole", "cbore_hole"):
        d = _u(rng, 0.08, 0.3) * small
        k = int(rng.integers(1, 5)) if rng.random() < 0.8 else int(rng.integers(5, 10))
        pts = plane.pushPoints(_points(rng, hx, hy, 1.6 * d, k))
        blind = None if kind == "through_hole" or rng.random() < 0.5 else depth
        if kind == "blind_hole":
            return pts.hole(d, depth)
        if kind == "csk_hole":
            return pts.cskHole(
                d, d * _u(rng, 1.5, 2.2), float(rng.choice([82.0, 90.0, 100.0])), blind
            )
        if kind == "cbore_hole":
            return pts.cboreHole(d, d * _u(rng, 1.4, 2.0), min(depth, zsize) * 0.4, blind)
        return pts.hole(d)
    if kind == "pocket":
        a, b = _u(rng, 0.2, 0.8) * hx, _u(rng, 0.2, 0.8) * hy
        (p,) = _points(rng, hx, hy, max(a, b) * 0.6 + 1, 1)
        return plane.center(*p).rect(2 * a * 0.7, 2 * b * 0.7).cutBlind(-depth)
    if kind == "slot":
        d = _u(rng, 0.1, 0.3) * small
        (p,) = _points(rng, hx, hy, small * 0.5, 1)
        ang = float(rng.choice([0.0, 90.0, _u(rng, 0, 180)]))
        return plane.center(*p).slot2D(_u(rng, 2.0, 4.0) * d, d, ang).cutBlind(-depth)
    if kind == "ellipse_cut":
        a = _u(rng, 0.15, 0.45) * small
        b = a * _u(rng, 0.3, 0.8)
        (p,) = _points(rng, hx, hy, a + 1, 1)
        ang = float(rng.choice([0.0, 90.0, _u(rng, 0, 180)]))
        return plane.center(*p).ellipse(a, b, ang).cutBlind(-depth)
    if kind == "polygon_cut":
        d = _u(rng, 0.2, 0.6) * small
        (p,) = _points(rng, hx, hy, d, 1)
        return plane.center(*p).polygon(int(rng.integers(3, 9)), d).cutBlind(-depth)
    if kind == "spline_cut":
        sp = _blob_outline(rng, hx, hy, small, margin=1.5, max_swell=1.3)
        return plane.spline(sp, periodic=True).close().cutBlind(-depth)
    if kind == "spline_boss":
        sp = _blob_outline(rng, hx, hy, small, margin=1.4, max_swell=1.2)
        return plane.spline(sp, periodic=True).close().extrude(_u(rng, 0.1, 0.5) * zsize + 2)
    if kind == "boss":
        r = _u(rng, 0.1, 0.35) * small
        k = int(rng.integers(1, 4))
        return (
            plane.pushPoints(_points(rng, hx, hy, r + 1, k))
            .circle(r)
            .extrude(_u(rng, 0.1, 0.5) * zsize + 2)
        )
    if kind == "rib":
        t = _u(rng, 0.05, 0.15) * small
        along_x = rng.random() < 0.5
        length = 2 * (hx if along_x else hy) * _u(rng, 0.5, 0.95)
        (p,) = _points(rng, hx, hy, t + 1, 1)
        p = (0.0, p[1]) if along_x else (p[0], 0.0)
        size = (length, t) if along_x else (t, length)
        return plane.center(*p).rect(*size).extrude(_u(rng, 0.1, 0.6) * zsize + 2)
    raise ValueError(f"unknown feature kind {kind!r}")


# ----------------------------------------------------------------------------- checks


def _z_cylinders(shape) -> list:
    """(x, y, z0, z1, r, outside) of the full cylindrical faces of ``shape`` about Z axes.

    For the real-misses groove (synth_miss.py); here as this is the one module allowed OCP.
    """
    from OCP.BRepAdaptor import BRepAdaptor_Surface
    from OCP.GeomAbs import GeomAbs_Cylinder

    out = []
    for f in shape.Faces():
        s = BRepAdaptor_Surface(f.wrapped)
        if s.GetType() != GeomAbs_Cylinder:
            continue
        cyl = s.Cylinder()
        ax, r = cyl.Axis(), cyl.Radius()
        if abs(abs(ax.Direction().Z()) - 1) > 1e-9:
            continue
        fb = f.BoundingBox()
        x, y = ax.Location().X(), ax.Location().Y()
        if (
            min(fb.xlen, fb.ylen) < 1.99 * r
            or abs(fb.center.x - x) + abs(fb.center.y - y) > 1e-6 * r
        ):
            continue  # a partial cylinder (fillet, slot end): no ring fits
        p = f.positionAt(0.5, 0.5)
        nrm = f.normalAt(p)
        outside = nrm.x * (p.x - x) + nrm.y * (p.y - y) > 0
        out.append((x, y, fb.zmin, fb.zmax, r, outside))
    return out


def _single_valid_solid(shape) -> bool:
    from OCP.BRepCheck import BRepCheck_Analyzer

    solids = shape.Solids()
    if len(solids) != 1:
        return False
    if not BRepCheck_Analyzer(shape.wrapped).IsValid():
        return False
    return solids[0].Volume() > 0


def _meshes_whole(solid) -> bool:
    """True when BRepMesh, as the ABC writer runs it, gives every face triangles.

    Checked for the new mixes only (the default's draws must not move): their small holes
    and slots crossing other cuts can leave sliver faces the mesher skips, and the features
    YAML of such a part does not load (build-dataset refuses it).
    """
    from OCP.Bnd import Bnd_Box
    from OCP.BRep import BRep_Tool
    from OCP.BRepBndLib import BRepBndLib
    from OCP.BRepMesh import BRepMesh_IncrementalMesh
    from OCP.BRepTools import BRepTools
    from OCP.IMeshTools import IMeshTools_Parameters
    from OCP.TopLoc import TopLoc_Location

    box = Bnd_Box()
    BRepBndLib.Add_s(solid.wrapped, box)
    diag = float(np.linalg.norm(np.subtract(box.CornerMax().Coord(), box.CornerMin().Coord())))
    params = IMeshTools_Parameters()
    params.Deflection = ABC_MESH_DEFLECTION_FRACTION * diag
    params.Angle = ABC_MESH_ANGULAR_DEFLECTION
    params.Relative = False
    params.InParallel = False
    try:
        if not BRepMesh_IncrementalMesh(solid.wrapped, params).IsDone():
            return False
        for f in solid.Faces():
            tri = BRep_Tool.Triangulation_s(f.wrapped, TopLoc_Location())
            if tri is None or tri.NbTriangles() == 0:
                return False
        return True
    finally:
        BRepTools.Clean_s(solid.wrapped)  # no triangulation left: bounding boxes stay exact


def _mix_table(mix: str):
    """(base kinds, their weights, feature kinds, their weights, final fillet chance)."""
    if mix == "default":
        return BASE_KINDS, _BASE_WEIGHTS, FEATURE_KINDS, _FEATURE_WEIGHTS, _FINAL_FILLET_P
    if mix == "real-misses":
        return (
            BASE_KINDS + MISS_BASE_KINDS, _MISS_BASE_WEIGHTS,
            FEATURE_KINDS + MISS_FEATURE_KINDS, _MISS_FEATURE_WEIGHTS, _MISS_FINAL_FILLET_P,
        )  # fmt: skip
    raise ValueError(f"unknown mix {mix!r}; choose from {', '.join(MIXES)}")


def _draw(cq, seed: int, index: int, attempt: int, mix: str = "default"):
    bases, base_w, feats, feat_w, fillet_p = _mix_table(mix)
    # The default mix keeps its historic seed; another mix gets a stream of its own.
    key = [seed, index, attempt] + ([] if mix == "default" else [MIXES.index(mix)])
    rng = np.random.default_rng(key)
    wb = np.array([base_w[k] for k in bases])
    base = bases[int(rng.choice(len(bases), p=wb / wb.sum()))]
    make_base = _miss_base if base in MISS_BASE_KINDS else _base
    wp, _flat = make_base(cq, rng, base)
    if not _single_valid_solid(wp.val()):
        raise ValueError(f"base {base} is not one valid solid")
    n_feat = min(int(rng.geometric(_FEATURE_COUNT_P)), _MAX_FEATURES)  # 1, 2, ... heavy tail
    done: list[str] = []
    w = np.array([feat_w[k] for k in feats])
    picks = rng.choice(len(feats), size=n_feat, p=w / w.sum())
    kinds = [feats[int(k)] for k in picks]
    if rng.random() < fillet_p:  # fillets are common on real parts: often one more
        kinds.append("fillet")
    for kind in kinds:
        sub = np.random.default_rng(rng.integers(2**63))  # one feature's draws don't shift the rest
        apply = _miss_feature if kind in MISS_FEATURE_KINDS else _feature
        try:
            nxt = apply(cq, wp, sub, kind)
            shape = nxt.val()
            ok = isinstance(shape, cq.Shape) and _single_valid_solid(nxt.findSolid())
        except Exception:  # OCC refused this feature: skip it
            ok = False
        if ok:
            wp = nxt
            done.append(kind)
    solid = wp.findSolid()
    if isinstance(solid, cq.Compound):
        solids = solid.Solids()
        if len(solids) != 1:
            raise ValueError("result is not one solid")
        solid = solids[0]
    bb = solid.BoundingBox()
    size = float(np.exp(rng.uniform(*np.log(SIZE_RANGE_MM))))
    factor = size / max(bb.xlen, bb.ylen, bb.zlen)
    c = bb.center
    solid = solid.translate(cq.Vector(-c.x, -c.y, -c.z)).scale(factor)
    if not _single_valid_solid(solid):
        raise ValueError("scaled part is not one valid solid")
    if mix != "default" and not _meshes_whole(solid):
        raise ValueError("a face of the part gets no mesh triangles")
    spec = PartSpec(seed, index, attempt, base, tuple(done), round(size, 6), mix)
    return solid, spec


def make_part(
    seed: int | np.random.Generator,
    index: int,
    *,
    max_attempts: int = MAX_ATTEMPTS,
    first_attempt: int = 0,
    mix: str = "default",
):
    """Build synthetic part ``index`` of the corpus with seed ``seed``.

    Args:
        seed: corpus seed (int); a Generator is accepted and one int is drawn from it.
        index: part number (>= 0).
        max_attempts: redraws before giving up.
        first_attempt: first draw to try (a caller whose later step failed on draw k asks
            for k + 1; still deterministic).
        mix: draw table, one of MIXES: "default" (the historic corpus, unchanged) or
            "real-misses" (adds MISS_BASE_KINDS and MISS_FEATURE_KINDS: the patterns the
            model misses on real parts).

    Returns:
        (solid, spec): a ``cadquery.Solid`` (valid by BRepCheck, centred at the origin,
        largest side ``spec.size_mm``) and its PartSpec.

    Raises:
        ValueError: unknown mix or negative index.
        RuntimeError: no valid solid within max_attempts draws (names seed, index and the
            last error).
    """
    import cadquery as cq

    if isinstance(seed, np.random.Generator):
        seed = int(seed.integers(2**31))
    if index < 0:
        raise ValueError(f"index must be >= 0, got {index}")
    _mix_table(mix)  # an unknown mix is refused, not redrawn
    last = None
    for attempt in range(first_attempt, first_attempt + max_attempts):
        try:
            return _draw(cq, int(seed), int(index), attempt, mix)
        except Exception as err:  # invalid draw: redraw deterministically
            last = err
    raise RuntimeError(
        f"synth: no valid part for seed {seed} index {index} after "
        f"{max_attempts} draws (last error: {last})"
    )

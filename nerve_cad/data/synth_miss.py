"""The "real-misses" mix of the synthetic corpus: ``make_part(..., mix="real-misses")``.

What the model misses on real ABC parts (docs/training.md): small holes in patterns on thin
flanges, parallel slots close together, close parallel circle pairs on revolved parts,
polygonal recesses with short sides, thin sheet-like parts. This mix draws the default kinds
at lower weight beside base bodies and features aimed at those patterns: flanges with bolt
circles, thin bent sheets and covers with hole rows, grooved and chamfered shafts (bases);
hole patterns, parallel slot arrays, hexagonal recesses, grooves, O-ring grooves (features).
Each generator draws its sizes as fractions of the part's largest side (_HOLE_D, _GAP, _THIN)
so they stay resolvable. nerve_cad/data/synth.py picks the mix's table and runs the draw; the
kernel query ``_z_cylinders`` (OCP) stays there, the one module allowed OCP
(tests/test_layers.py), and is imported at call time (synth.py imports this module).
"""

from __future__ import annotations

import math

import numpy as np

from .synth_common import _BASE_WEIGHTS, _FEATURE_WEIGHTS, _points, _u

__all__ = ["MISS_BASE_KINDS", "MISS_FEATURE_KINDS"]

#: Base bodies only the "real-misses" mix draws.
MISS_BASE_KINDS = ("flange", "sheet", "grooved_shaft", "cover")
#: Features only the "real-misses" mix draws.
MISS_FEATURE_KINDS = ("hole_pattern", "slot_array", "hex_recess", "groove", "ring_groove")
# "real-misses": the old kinds at 0.4 of their weight (fillets 0.25: they round small holes
# and thin edges away), the new ones heavy, so most parts carry one of the missed patterns.
_MISS_BASE_WEIGHTS = {
    **{k: 0.4 * w for k, w in _BASE_WEIGHTS.items()},
    "flange": 1.6, "sheet": 1.6, "grooved_shaft": 1.6, "cover": 1.2,
}  # fmt: skip
_MISS_FEATURE_WEIGHTS = {
    **{k: 0.4 * w for k, w in _FEATURE_WEIGHTS.items()}, "fillet": 0.25,
    "hole_pattern": 2.5, "slot_array": 1.8, "hex_recess": 1.4, "groove": 1.4, "ring_groove": 1.2,
}  # fmt: skip
_MISS_FINAL_FILLET_P = 0.15
# Small-feature sizes of the new kinds, as fractions of the part's largest side: at least
# ~1.5% (one 64^3 cube), so r = 64 resolves them and r = 32 sometimes does.
_HOLE_D = (0.025, 0.06)  # small hole diameters
_GAP = (0.015, 0.06)  # gaps between close parallel edges (slot widths, walls, grooves)
_THIN = (0.02, 0.045)  # sheet and cover wall thickness


def _cylinders(cq, centres, d: float, z0: float, length: float, axis=(0, 0, 1)):
    """One compound of cylinders of diameter d, from each (x, y, z0) along ``axis``."""
    ax = cq.Vector(*axis)
    return cq.Compound.makeCompound(
        [cq.Solid.makeCylinder(d / 2, length, cq.Vector(*c), ax) for c in centres]
    )


def _grid(rng, u: tuple, v: tuple, d: float) -> list:
    """Centres of a row or grid of holes of diameter d inside the rectangle u x v (ranges)."""
    span_u, span_v = u[1] - u[0] - 2 * d, v[1] - v[0] - 2 * d
    if span_u < 0 or span_v < 0:
        return []
    pitch = d * _u(rng, 1.8, 3.5)
    nu = min(int(span_u // pitch) + 1, int(rng.integers(2, 9)))
    nv = min(int(span_v // pitch) + 1, 1 if rng.random() < 0.5 else int(rng.integers(2, 4)))
    cu, cv = 0.5 * (u[0] + u[1]), 0.5 * (v[0] + v[1])
    return [
        (cu + (i - (nu - 1) / 2) * pitch, cv + (j - (nv - 1) / 2) * pitch)
        for i in range(nu)
        for j in range(nv)
    ]


def _miss_base(cq, rng, kind: str):
    """Return (workplane with one solid, True) for a MISS_BASE_KINDS body."""
    W = cq.Workplane
    if kind == "flange":  # thin round or square flange, hub, bore, bolt circle or corner holes
        R = _u(rng, 35, 50)
        tf = _u(rng, 0.04, 0.12) * 2 * R
        square = rng.random() < 0.35
        body = W("XY").rect(2 * R, 2 * R) if square else W("XY").circle(R)
        body = body.extrude(tf)
        if square and rng.random() < 0.5:
            body = body.edges("|Z").fillet(_u(rng, 2, 0.2 * R))
        rh, hh = _u(rng, 0.25, 0.5) * R, _u(rng, 0.1, 0.4) * 2 * R
        body = body.faces(">Z").workplane().circle(rh).extrude(hh)
        body = body.faces(">Z").workplane().hole(2 * rh * _u(rng, 0.4, 0.8))
        S = max(2 * R, tf + hh)
        d = _u(rng, *_HOLE_D) * S
        if square:
            c = R - _u(rng, 1.2, 2.0) * d
            pts = [(sx * c, sy * c) for sx in (-1, 1) for sy in (-1, 1)]
            if rng.random() < 0.4:
                pts += [(0, c), (0, -c), (c, 0), (-c, 0)]
        else:
            rb = _u(rng, rh + d, R - d)
            n = min(int(rng.integers(4, 13)), int(math.pi * rb / d))  # pitch at least 2 d
            ph = _u(rng, 0, 2 * math.pi / n)
            pts = [
                (rb * math.cos(ph + 2 * math.pi * k / n), rb * math.sin(ph + 2 * math.pi * k / n))
                for k in range(n)
            ]
        body = body.cut(_cylinders(cq, [(x, y, -1) for x, y in pts], d, -1, tf + 2))
        if rng.random() < 0.4:  # hub down: the flange face is the top for later features
            body = body.rotate((0, 0, 0), (1, 0, 0), 180)
        return body, True
    if kind == "sheet":  # bent sheet: L, U or Z profile, optional bend radii, rows of holes
        a, h, D = _u(rng, 40, 100), _u(rng, 25, 80), _u(rng, 30, 100)
        S = max(a, h, D)
        t = _u(rng, *_THIN) * S
        shape = ("L", "U", "Z")[int(rng.integers(3))]
        if shape == "L":
            pts = [(0, 0), (a, 0), (a, t), (t, t), (t, h), (0, h)]
            bends = [((0, 0), (t, t))]  # (outer corner, inner corner)
            legs = [("z", (t, a)), ("x0", (t, h))]
        elif shape == "U":
            pts = [(0, 0), (a, 0), (a, h), (a - t, h), (a - t, t), (t, t), (t, h), (0, h)]
            bends = [((0, 0), (t, t)), ((a, 0), (a - t, t))]
            legs = [("z", (t, a - t)), ("x0", (t, h)), ("x1", (t, h))]
        else:
            b = _u(rng, 0.3, 0.6) * a
            pts = [(0, 0), (a, 0), (a, t), (t, t), (t, h), (t - b, h), (t - b, h - t), (0, h - t)]
            bends = [((0, 0), (t, t)), ((t, h), (0, h - t))]
            legs = [("z", (t, a)), ("x0", (t, h - t))]
        body = W("XZ").polyline(pts).close().extrude(-D)
        ri = 0.0 if rng.random() < 0.3 else _u(rng, 0.5, 2.0) * t
        if ri > 0:
            for outer, inner in bends:
                for (x, z), r in ((outer, ri + t), (inner, ri)):
                    sel = cq.selectors.NearestToPointSelector((x, D / 2, z))
                    body = body.edges(sel).fillet(r)
        cut = []
        for leg, (lo, hi) in legs:
            d = _u(rng, *_HOLE_D) * S
            grid = _grid(rng, (lo + ri + t, hi), (0, D), d)
            if leg == "z":
                cut += [_cylinders(cq, [(x, y, -t) for x, y in grid], d, -t, 3 * t)]
            else:
                x0 = -t if leg == "x0" else a - 2 * t
                cut += [_cylinders(cq, [(x0, y, z) for z, y in grid], d, 0, 3 * t, (1, 0, 0))]
        body = body.cut(cq.Compound.makeCompound(cut))
        if rng.random() < 0.6:  # upside down: a leg or the web is the top for later features
            body = body.rotate((0, 0, 0), (1, 0, 0), 180)
        return body, True
    if kind == "cover":  # shelled box open below: thin top plate and walls, holes in walls
        L, B, H = _u(rng, 40, 100), _u(rng, 40, 100), _u(rng, 15, 60)
        S = max(L, B, H)
        t = _u(rng, *_THIN) * S
        body = W("XY").box(L, B, H)
        if rng.random() < 0.5:
            body = body.edges("|Z").fillet(_u(rng, t + 1, min(L, B) * 0.2))
        body = body.faces("<Z").shell(-t)
        if rng.random() < 0.5:  # a row of holes through the two X walls
            d = _u(rng, *_HOLE_D) * S
            grid = _grid(rng, (-B / 2 + 3 * t, B / 2 - 3 * t), (-H / 2, H / 2 - t), d)
            ctr = [(-L, y, z) for y, z in grid]
            body = body.cut(_cylinders(cq, ctr, d, 0, 2 * L, (1, 0, 0)))
        return body, True
    if kind == "grooved_shaft":  # steps, chamfered shoulders, grooves: close circle pairs
        n = int(rng.integers(2, 6))
        rs = [_u(rng, 8, 25)]
        for _ in range(n - 1):
            if rng.random() < 0.35:  # a small step
                rs.append(max(rs[-1] + _u(rng, 1.5, 3.0) * (1 if rng.random() < 0.5 else -1), 5))
            else:
                rs.append(_u(rng, 8, 25))
        ls = [_u(rng, 12, 35) for _ in rs]
        S = max(sum(ls), 2 * max(rs))
        bore = _u(rng, 0.2, 0.6) * min(rs) if rng.random() < 0.3 else 0.0
        zb = np.concatenate([[0.0], np.cumsum(ls)])
        R = [bore, *rs, bore]  # radius below and above each shoulder j at height zb[j]
        cs = []  # chamfer on the convex corner of each shoulder
        for j in range(n + 1):
            c = _u(rng, *_GAP) * S * 0.6 if rng.random() < 0.6 else 0.0
            near = [ls[k] for k in (j - 1, j) if 0 <= k < n]
            c = min(c, 0.4 * abs(R[j + 1] - R[j]), 0.25 * min(near))
            cs.append(c if c > 0.2 else 0.0)
        prof: list = []
        for j in range(n + 1):
            a, b, z, c = R[j], R[j + 1], float(zb[j]), cs[j]
            if c == 0:
                prof += [(a, z), (b, z)]
            elif b > a:
                prof += [(a, z), (b - c, z), (b, z + c)]
            else:
                prof += [(a, z - c), (a - c, z), (b, z)]
            if j == n:
                break
            w, g = _u(rng, *_GAP) * S, _u(rng, *_GAP) * S
            dd = min(_u(rng, 0.015, 0.035) * S, 0.3 * (b - bore))
            zg = z + (c if b > a else 0.0) + g
            z_end = float(zb[j + 1]) - (cs[j + 1] if R[j + 2] < b else 0.0) - g
            for _ in range(int(rng.integers(0, 4))):  # grooves in this segment
                if zg + w > z_end:
                    break
                prof += [(b, zg), (b - dd, zg), (b - dd, zg + w), (b, zg + w)]
                zg += w + g
        body = W("XZ").polyline(prof).close().revolve(360, (0, 0, 0), (0, 1, 0))
        return body, True
    raise ValueError(f"unknown base kind {kind!r}")


def _top_face(wp):
    """(cx, cy, z, hx, hy) of the highest face, which must be a horizontal plane."""
    face = wp.faces(">Z").val()
    if face.geomType() != "PLANE" or abs(face.normalAt().z) < 1 - 1e-6:
        raise ValueError("top face is not a horizontal plane")
    fb = face.BoundingBox()
    return fb.center.x, fb.center.y, fb.zmax, 0.5 * fb.xlen, 0.5 * fb.ylen


def _miss_feature(cq, wp, rng, kind: str):
    """Apply one MISS_FEATURE_KINDS feature; return the new workplane (raises on failure)."""
    from .synth import _z_cylinders  # at call time: synth imports this module

    bb = wp.val().BoundingBox()
    S, zsize = max(bb.xlen, bb.ylen, bb.zlen), bb.zlen
    W = cq.Workplane
    if kind == "groove":  # 1-3 ring grooves on an outer or bore cylinder about Z
        k = int(rng.integers(1, 4))
        w, g = _u(rng, *_GAP) * S, _u(rng, *_GAP) * S
        cyls = [c for c in _z_cylinders(wp.val()) if c[3] - c[2] > 3 * w]
        if not cyls:
            raise ValueError("no cylinder about Z long enough for a groove")
        x, y, z0, z1, r, outside = cyls[int(rng.integers(len(cyls)))]
        k = max(min(k, int((z1 - z0 - 2 * w + g) // (w + g))), 1)  # as many as fit
        dd = min(_u(rng, 0.015, 0.035) * S, 0.3 * r)
        span = k * w + (k - 1) * g
        zs = _u(rng, z0 + w, z1 - w - span)
        lo, hi = (r - dd, r + 0.5 * dd) if outside else (r - 0.5 * dd, r + dd)
        rings = [
            cq.Solid.makeCylinder(hi, w, cq.Vector(x, y, zs + i * (w + g))).cut(
                cq.Solid.makeCylinder(lo, w, cq.Vector(x, y, zs + i * (w + g)))
            )
            for i in range(k)
        ]
        return wp.cut(cq.Compound.makeCompound(rings))
    cx, cy, ztop, hx, hy = _top_face(wp)
    small = min(hx, hy)
    eps = 1e-3 * S
    top = W("XY", origin=(cx, cy, ztop + eps))
    if kind == "hole_pattern":  # bolt circle, row or grid of small holes
        d = _u(rng, *_HOLE_D) * S
        if rng.random() < 0.4:
            rb = _u(rng, 0.4, 0.9) * (small - d)
            n = min(int(rng.integers(4, 13)), int(math.pi * rb / d))
            if n < 3:
                raise ValueError("top face too small for a bolt circle")
            ph = _u(rng, 0, 2 * math.pi / n)
            a = [ph + 2 * math.pi * i / n for i in range(n)]
            pts = [(rb * math.cos(t), rb * math.sin(t)) for t in a]
        else:
            ex, ey = _u(rng, 0.4, 1.0) * hx, _u(rng, 0.4, 1.0) * hy
            (p,) = _points(rng, hx, hy, 0, 1)
            px, py = (max(min(p[0], hx - ex), ex - hx), max(min(p[1], hy - ey), ey - hy))
            pts = [(px + u, py + v) for u, v in _grid(rng, (-ex, ex), (-ey, ey), d)]
        if len(pts) < 2:
            raise ValueError("top face too small for a hole pattern")
        depth = zsize + 2 * eps if rng.random() < 0.7 else _u(rng, 0.03, 0.6) * zsize
        return wp.cut(top.pushPoints(pts).circle(d / 2).extrude(-depth - eps))
    if kind == "slot_array":  # 2-5 parallel slots, narrow walls between them
        k = int(rng.integers(2, 6))
        w, g = _u(rng, 0.02, 0.05) * S, _u(rng, *_GAP) * S
        length = _u(rng, 4, 12) * w
        along_x = rng.random() < 0.5
        width = k * w + (k - 1) * g
        ex, ey = (length / 2, width / 2) if along_x else (width / 2, length / 2)
        if ex > 0.95 * hx or ey > 0.95 * hy:
            raise ValueError("top face too small for the slots")
        (p,) = _points(rng, hx - ex, hy - ey, 0, 1)
        off = [(i - (k - 1) / 2) * (w + g) for i in range(k)]
        pts = [(p[0], p[1] + o) if along_x else (p[0] + o, p[1]) for o in off]
        sk = top.pushPoints(pts)
        if rng.random() < 0.5:
            sk = sk.slot2D(length, w, 0 if along_x else 90)
        else:
            sk = sk.rect(length, w) if along_x else sk.rect(w, length)
        depth = zsize + 2 * eps if rng.random() < 0.5 else _u(rng, 0.05, 0.6) * zsize
        return wp.cut(sk.extrude(-depth - eps))
    if kind == "hex_recess":  # 1-4 hexagonal (or 5-, 8-gonal) pockets with short sides
        n = 6 if rng.random() < 0.7 else int(rng.choice([5, 8]))
        side = _u(rng, 0.03, 0.08) * S
        D = side / math.sin(math.pi / n)  # circumscribed diameter
        margin = D / 2 + 0.02 * S
        if margin > 0.95 * small:
            raise ValueError("top face too small for the recess")
        pts: list = []
        for _ in range(int(rng.integers(1, 5))):
            (p,) = _points(rng, hx, hy, margin, 1)
            if all(math.dist(p, q) > D + 0.03 * S for q in pts):
                pts.append(p)
        depth = min(_u(rng, 0.03, 0.15) * S, 0.6 * zsize)
        out = wp.cut(top.pushPoints(pts).polygon(n, D).extrude(-depth - eps))
        if rng.random() < 0.5:  # a nut trap: a through bore in each recess
            bore = top.pushPoints(pts).circle(_u(rng, 0.2, 0.35) * D).extrude(-zsize - 3 * eps)
            out = out.cut(bore)
        return out
    if kind == "ring_groove":  # an O-ring groove (or two, concentric) in the top face
        w = _u(rng, *_GAP) * S
        R = _u(rng, 0.25, 0.9) * small
        if R < 3 * w:
            raise ValueError("top face too small for a ring groove")
        (p,) = _points(rng, hx, hy, R, 1)
        depth = min(_u(rng, 0.015, 0.05) * S, 0.5 * zsize)
        rings = [R]
        if rng.random() < 0.4 and R - 2 * w - _GAP[1] * S > w:
            rings.append(R - w - _u(rng, *_GAP) * S)
        out = wp
        for q in rings:
            out = out.cut(top.center(*p).circle(q).circle(q - w).extrude(-depth - eps))
        return out
    raise ValueError(f"unknown feature kind {kind!r}")

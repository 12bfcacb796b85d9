"""Forward+backward time of one training step per cloud: sparse vs dense, 1 and 2 threads.

Clouds: synthetic parts (nerve_cad.synth.make_part) sampled on their surface, and a box that
fills the frame (the worst case for the sparse path: the most surface cubes).

    python benchmarks/network.py [--points 16384] [--resolution 32] [--reps 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch


def _clouds(n: int):
    import cadquery as cq

    from nerve_cad.frame import Frame
    from nerve_cad.sampling import sample_surface
    from nerve_cad.synth import make_part

    shapes = [("box 3x2x1", cq.Workplane().box(3, 2, 1).val())]
    for i in (0, 1):
        solid, spec = make_part(0, i)
        shapes.append((f"synth {spec.base}+{len(spec.features)}", solid))
    out = []
    for name, solid in shapes:
        verts, tris = solid.tessellate(0.01 * solid.BoundingBox().DiagonalLength)
        v = np.array([[p.x, p.y, p.z] for p in verts])
        pts = sample_surface(v, np.array(tris), n, seed=0)
        out.append((name, torch.from_numpy(Frame.from_points(pts).to_frame(pts)).float()))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=16384)
    ap.add_argument("--resolution", type=int, default=32)
    ap.add_argument("--reps", type=int, default=3)
    args = ap.parse_args()

    from nerve_cad.model.network import NerveConfig, NerveNet
    from nerve_cad.model.sparse import dilate, linear_index
    from nerve_cad.model.train import nerve_loss, training_candidates

    torch.manual_seed(0)
    cfg = NerveConfig(resolution=args.resolution)
    model = NerveNet(cfg)
    r = cfg.resolution
    print(f"N={args.points} r={r} width={cfg.width} reps={args.reps} (median s per cloud)")
    for name, pts in _clouds(args.points):
        p = torch.unique(linear_index(torch.floor((pts + 1) / (2 / r)).long().clamp(0, r - 1), r))
        d = dilate(p, r, 1)
        # a fake GT: 300 point cubes (only the loss's shape matters for timing)
        gt = torch.stack((p[:300] // (r * r), (p[:300] // r) % r, p[:300] % r), 1)
        faces = torch.zeros(gt.shape, dtype=torch.bool)
        local = torch.zeros(gt.shape)
        print(f"{name}: point cubes {p.numel()}, decoded {d.numel()}, grid {r**3}")
        for threads in (1, 2):
            torch.set_num_threads(threads)
            for mode in ("sparse", "dense"):
                model.mode = mode
                times = []
                for rep in range(args.reps + 1):
                    t0 = time.perf_counter()
                    out = model(pts, training_candidates(pts, gt, cfg))
                    loss, _ = nerve_loss(out, gt, faces, local, resolution=r)
                    model.zero_grad()
                    loss.backward()
                    if rep:  # the first call warms up
                        times.append(time.perf_counter() - t0)
                print(
                    f"  threads={threads} {mode:6s} fwd+bwd {statistics.median(times):.2f} s "
                    f"(min {min(times):.2f})"
                )
        with torch.no_grad():
            model.mode = "sparse"
            torch.set_num_threads(1)
            t0 = time.perf_counter()
            model(pts)
            print(f"  threads=1 sparse inference {time.perf_counter() - t0:.2f} s")


if __name__ == "__main__":
    main()

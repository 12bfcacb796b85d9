"""Time of one training step of the NerVE network on the CPU.

Default mode: forward+backward per cloud, sparse vs dense, 1 and 2 threads, on synthetic
parts (nerve_cad.data.synth.make_part) sampled on their surface and a box that fills the frame
(the worst case for the sparse path: the most surface cubes).

    python benchmarks/network.py [--points 16384] [--resolution 32] [--reps 3]

``--item`` mode: the full training step on one real dataset item (forward over
``training_candidates``, ``nerve_loss``, backward, Adam step; sparse path, one thread) for
each width and point count, and ``predict_grid`` (inference) time. ``--baseline REV`` also
times the network of git revision REV (its nerve_cad/model/{network,sparse}.py, loaded with
the same weights) interleaved with the working tree's, so that both see the same load.

    python benchmarks/network.py --item ds/00000010.npz --widths 64,128 \
        --points-list 8192,16384 --reps 3 [--baseline e6fa96d]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch


def _clouds(n: int):
    import cadquery as cq

    from nerve_cad.data.sampling import sample_surface
    from nerve_cad.data.synth import make_part
    from nerve_cad.values.frame import Frame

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


def _revision_network(rev: str):
    """nerve_cad.model.network as of git revision ``rev`` (with its own sparse.py)."""
    import importlib.util
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    folder = Path(tempfile.mkdtemp(prefix="nerve_bench_"))
    mods = {}
    for name in ("sparse", "network"):
        text = subprocess.run(
            ["git", "show", f"{rev}:nerve_cad/model/{name}.py"],
            cwd=root,
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        text = text.replace("from ..grid", "from nerve_cad.values.grid")
        text = text.replace("from .sparse", "from _baseline_sparse")
        path = folder / f"_baseline_{name}.py"
        path.write_text(text)
        spec = importlib.util.spec_from_file_location(f"_baseline_{name}", path)
        mods[name] = importlib.util.module_from_spec(spec)
        sys.modules[f"_baseline_{name}"] = mods[name]
        spec.loader.exec_module(mods[name])
    return mods["network"]


def _item_mode(args) -> None:
    from nerve_cad.model import network
    from nerve_cad.model.loss import nerve_loss, training_candidates
    from nerve_cad.model.predict import predict_grid

    torch.set_num_threads(1)
    d = np.load(args.item)
    r = args.resolution
    all_pts = torch.from_numpy(d["points"]).float()
    gt = torch.from_numpy(d[f"r{r}_cubes"]).long()
    faces = torch.from_numpy(d[f"r{r}_faces"])
    local = torch.from_numpy(d[f"r{r}_points"]).float()
    nets = {"now": network}
    if args.baseline:
        nets = {args.baseline: _revision_network(args.baseline), "now": network}

    def step(model, opt, pts):
        t0 = time.perf_counter()
        out = model(pts, training_candidates(pts, gt, model.config))
        loss, _ = nerve_loss(out, gt, faces, local, resolution=r)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return time.perf_counter() - t0, float(loss.detach()), out.cubes.shape[0]

    print(f"item {args.item}: {all_pts.shape[0]} points, {gt.shape[0]} GT cubes, r={r}, threads=1")
    for width in [int(w) for w in args.widths.split(",")]:
        for n in [int(x) for x in args.points_list.split(",")]:
            g = torch.Generator().manual_seed(0)
            pts = all_pts[torch.randperm(all_pts.shape[0], generator=g)[:n]]
            torch.manual_seed(0)
            models, opts = {}, {}
            for name, mod in nets.items():
                model = mod.NerveNet(mod.NerveConfig(resolution=r, width=width))
                if models:  # the same weights in every version
                    model.load_state_dict(next(iter(models.values())).state_dict())
                models[name] = model
                opts[name] = torch.optim.Adam(models[name].parameters(), lr=1e-3)
            steps = {name: [] for name in nets}
            infer = {name: [] for name in nets}
            for rep in range(args.reps + 1):  # the first round warms up
                for name in nets:
                    t, loss, m = step(models[name], opts[name], pts)
                    if rep:
                        steps[name].append(t)
                    t0 = time.perf_counter()
                    predict_grid(models[name], pts.numpy())
                    models[name].train()
                    if rep:
                        infer[name].append(time.perf_counter() - t0)
            for name in nets:
                print(
                    f"  width={width} points={n} [{name}] decoded {m}: step "
                    f"{statistics.median(steps[name]):.2f} s (min {min(steps[name]):.2f}), "
                    f"predict_grid {statistics.median(infer[name]):.2f} s "
                    f"(min {min(infer[name]):.2f})",
                    flush=True,
                )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=16384)
    ap.add_argument("--resolution", type=int, default=32)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--item", help="a dataset item (.npz): time the full training step on it")
    ap.add_argument("--widths", default="64,128", help="--item mode: network widths")
    ap.add_argument("--points-list", default="8192,16384", help="--item mode: point counts")
    ap.add_argument("--baseline", help="--item mode: also time this git revision's network")
    args = ap.parse_args()
    if args.item:
        _item_mode(args)
        return

    from nerve_cad.model.loss import nerve_loss, training_candidates
    from nerve_cad.model.network import NerveConfig, NerveNet
    from nerve_cad.model.sparse import dilate, linear_index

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

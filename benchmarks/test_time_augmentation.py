"""Test-time augmentation of occupancy: R_o / P_o / C_e on a split, 1 to 4 passes.

The occupancy probability is averaged over the identity and up to three exact axis
flips/permutations of the cloud (the grid maps onto itself under them); faces and points
come from the identity pass. Mean over parts, at several thresholds.

    python benchmarks/test_time_augmentation.py DATASET [--split test] [--passes 1 2 4]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nerve_cad.grid import NerveGrid  # noqa: E402
from nerve_cad.model.data import NerveDataset  # noqa: E402
from nerve_cad.model.metrics import grid_counts  # noqa: E402
from nerve_cad.model.sparse import linear_index  # noqa: E402
from nerve_cad.model.train import load_model  # noqa: E402

#: (axis permutation, signs): the identity first.
TRANSFORMS = [((0, 1, 2), (1, 1, 1)), ((0, 1, 2), (-1, 1, 1)), ((1, 0, 2), (1, 1, -1)),
              ((2, 1, 0), (-1, -1, 1))]


def _probability(model, pts: torch.Tensor, passes: int):
    """(identity NerveOutput, occupancy probability averaged over ``passes`` transforms)."""
    r = model.config.resolution
    base = model(pts)
    lin0 = linear_index(base.cubes, r)
    total = torch.sigmoid(base.occupancy_logits).clone()
    count = torch.ones_like(total)
    for perm, signs in TRANSFORMS[1:passes]:
        out = model(pts[:, list(perm)] * torch.tensor(signs, dtype=pts.dtype))
        cubes = out.cubes.clone()
        for a in range(3):
            if signs[a] < 0:
                cubes[:, a] = r - 1 - cubes[:, a]
        back = torch.empty_like(cubes)
        for a in range(3):
            back[:, perm[a]] = cubes[:, a]
        lin = linear_index(back, r)
        order = torch.argsort(lin)
        lin_s, p_s = lin[order], torch.sigmoid(out.occupancy_logits)[order]
        pos = torch.searchsorted(lin_s, lin0).clamp(max=len(lin_s) - 1)
        hit = lin_s[pos] == lin0
        total[hit] += p_s[pos[hit]]
        count[hit] += 1
    return base, total / count


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--split", default="test")
    ap.add_argument("--model", help="model file (default: the shipped model)")
    ap.add_argument("--passes", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--thresholds", type=float, nargs="+", default=[0.6, 0.7, 0.75, 0.8])
    args = ap.parse_args()
    torch.set_num_threads(2)
    model = load_model(args.model, device="cpu")
    r = model.config.resolution
    ds = NerveDataset(args.dataset, split=args.split, resolution=r, augment=False,
                      max_points=16384)
    print("| passes | threshold | R_o | P_o | C_e |\n|---|---|---|---|---|")
    for passes in args.passes:
        rows = {t: [] for t in args.thresholds}
        with torch.no_grad():
            for i in range(len(ds)):
                item = ds[i]
                base, prob = _probability(model, item["points"], passes)
                gt = NerveGrid(r, item["cubes"].numpy(), item["faces"].numpy(),
                               item["local"].numpy())
                for t in args.thresholds:
                    m = grid_counts(base.grid(prob > t, r), gt).metrics()
                    rows[t].append((m.recall, m.precision, m.face_accuracy))
        for t in args.thresholds:
            ro, po, ce = np.nanmean(np.array(rows[t]), axis=0)
            print(f"| {passes} | {t} | {ro:.3f} | {po:.3f} | {ce:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

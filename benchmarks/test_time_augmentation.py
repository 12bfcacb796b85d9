"""Test-time augmentation of occupancy: R_o / P_o / C_e on a split, 1 to 4 passes.

The network's output is averaged over the identity and up to three exact axis
flips/permutations of the cloud (``nerve_cad.model.predict.averaged_occupancy``, what
``extract --passes`` runs: occupancy everywhere, faces and points on the likely cubes).
Mean over parts, at several thresholds.

    python benchmarks/test_time_augmentation.py DATASET [--split test] [--passes 1 2 4]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nerve_cad.model import load_model  # noqa: E402
from nerve_cad.model.data import NerveDataset  # noqa: E402
from nerve_cad.model.metrics import grid_counts  # noqa: E402
from nerve_cad.model.network import knn_offsets  # noqa: E402
from nerve_cad.model.predict import averaged_occupancy  # noqa: E402
from nerve_cad.values.grid import NerveGrid  # noqa: E402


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
                pts = item["points"]
                base, prob = averaged_occupancy(
                    model, pts, knn_offsets(pts, model.config.k, r), passes
                )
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

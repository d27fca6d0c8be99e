"""Compare two navigation datasets in OGBench's file format by where they go and how they act.

For checking `coghp datagen` against another generator (e.g. OGBench's own `generate_locomaze.py`,
run outside this project): the total-variation distance between the two x-y occupancy histograms,
next to the same distance between the two halves of each file (what sampling noise alone gives);
occupancy per maze-sized cell; action statistics.

    .venv/bin/python benchmarks/compare_datasets.py data/pointmaze-medium-navigate-v0.npz OTHER.npz
"""
from __future__ import annotations

import argparse

import numpy as np


def occupancy(xy: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Normalised 2-D histogram of positions (N, 2) over square bins with the given edges."""
    h, _, _ = np.histogram2d(xy[:, 0], xy[:, 1], bins=[edges, edges])
    return h / h.sum()


def tv(p: np.ndarray, q: np.ndarray) -> float:
    """Total-variation distance between two normalised histograms."""
    return 0.5 * float(np.abs(p - q).sum())


def half_split_tv(xy: np.ndarray, edges: np.ndarray) -> float:
    """TV between the first and second half of one dataset: the noise floor for `tv` at this size."""
    half = len(xy) // 2
    return tv(occupancy(xy[:half], edges), occupancy(xy[half:], edges))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("a", help="first .npz (observations, actions, terminals)")
    p.add_argument("b", help="second .npz")
    p.add_argument("--bin", type=float, default=1.0, help="histogram bin size in maze units")
    p.add_argument("--cell", type=float, default=4.0, help="maze cell size for the per-cell table (4 for OGBench)")
    args = p.parse_args()
    a, b = np.load(args.a), np.load(args.b)
    xa, xb = a["observations"][:, :2], b["observations"][:, :2]
    lo = np.floor(min(xa.min(), xb.min())) - args.bin
    hi = np.ceil(max(xa.max(), xb.max())) + args.bin
    edges = np.arange(lo, hi + args.bin, args.bin)
    print(f"transitions {len(xa)} / {len(xb)}, episodes {int(a['terminals'].sum())} / {int(b['terminals'].sum())}")
    print(f"occupancy TV between the files {tv(occupancy(xa, edges), occupancy(xb, edges)):.4f}; "
          f"between halves of each: {half_split_tv(xa, edges):.4f} / {half_split_tv(xb, edges):.4f}")
    cells = np.arange(lo, hi + args.cell, args.cell)
    np.set_printoptions(linewidth=160)
    for name, xy in ((args.a, xa), (args.b, xb)):
        print(f"occupancy per mille by {args.cell:g}-unit cell (rows: y from the top), {name}:")
        print((1000 * occupancy(xy, cells)).round(1).T[::-1])
    for name, d in ((args.a, a), (args.b, b)):
        act = d["actions"]
        print(f"{name}: action mean {act.mean(0).round(4)}, std {act.std(0).round(4)}, "
              f"saturated {(np.abs(act) >= 0.999).mean():.4f}, mean norm {np.linalg.norm(act, axis=1).mean():.4f}")


if __name__ == "__main__":
    main()

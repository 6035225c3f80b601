"""What the non-floor cells of M_eval are, and how far floor lies from what the camera saw:
the data's side of the free-space target (README "Free-space calibration").

For each data folder (a packed store or a release) and every ``--every``-th observation:

- the share of the valid cells observed, and the floor share of M_eval = U & V
  (All-Floor's free precision);
- of the non-floor cells of M_eval, the share within 1, 3 and 8 cells (0.04, 0.12 and
  0.31 m) of true floor: walls and furniture, which a map marking that floor free must
  leave out to the cell;
- M_eval by distance from the observed floor F_obs (0.5 m bands): each band's floor share
  and the precision and recall of marking free every cell up to that band.

Run::

    python benchmarks/reproduce/unseen_nonfloor.py work/data/kth work/data/kth_mv2 --every 2
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable
from typing import Any

import numpy as np
from scipy import ndimage

from flatlands.grid import CELLS_PER_METRE
from flatlands.io.data import open_observations
from flatlands.observation import Observation

NEAR_CELLS = (1, 3, 8)
BAND_M = (0.0, 0.5, 1.0, 2.0, 3.0, 5.0, float("inf"))


def statistics(observations: Iterable[Observation]) -> dict[str, Any]:
    """The counts, summed over ``observations``: ``observed`` (share of the valid cells),
    ``nonfloor`` (non-floor cells of M_eval), ``near`` (of those, within each of
    :data:`NEAR_CELLS` of true floor), ``band_cells`` and ``band_floor`` (M_eval's cells and
    floor cells per band of :data:`BAND_M` from F_obs)."""
    near = np.zeros(len(NEAR_CELLS))
    band_floor = np.zeros(len(BAND_M) - 1)
    band_cells = np.zeros(len(BAND_M) - 1)
    nonfloor = 0
    used = 0
    seen = valid = 0
    for obs in observations:
        region = obs.unobserved & obs.valid
        off_floor = region & ~obs.floor
        nonfloor += int(off_floor.sum())
        seen += int((obs.valid & ~obs.unobserved).sum())
        valid += int(obs.valid.sum())
        to_floor = ndimage.distance_transform_edt(~obs.floor)
        near += [(off_floor & (to_floor <= cells)).sum() for cells in NEAR_CELLS]
        to_seen = ndimage.distance_transform_edt(~obs.observed_floor) / CELLS_PER_METRE
        band = np.searchsorted(np.asarray(BAND_M), to_seen[region], side="right") - 1
        band_cells += np.bincount(band, minlength=len(band_cells))
        band_floor += np.bincount(band, weights=obs.floor[region], minlength=len(band_cells))
        used += 1
    return {"observations": used, "observed": seen / valid, "nonfloor": nonfloor, "near": near,
            "band_floor": band_floor, "band_cells": band_cells}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("data", nargs="+", help="packed store or release folders")
    parser.add_argument("--every", type=int, default=1, help="every N-th observation")
    args = parser.parse_args()
    for path in args.data:
        observations = open_observations(path)
        stats = statistics(observations[index]
                           for index in range(0, len(observations), args.every))
        cells = stats["band_cells"].sum()
        floor = stats["band_floor"].sum()
        print(f"== {path}: {stats['observations']} observations, {stats['observed']:.1%} of "
              f"the valid cells observed, M_eval {int(cells)} cells, floor share "
              f"{floor / cells:.3f}")
        print("non-floor cells of M_eval within "
              + ", ".join(f"{n} cells of true floor: {share:.3f}" for n, share in zip(
                  NEAR_CELLS, stats["near"] / max(stats["nonfloor"], 1), strict=True)))
        print("| distance from F_obs (m) | share of M_eval | floor share | marking it and "
              "nearer free: precision / recall |")
        print("|---|---|---|---|")
        for band in range(len(BAND_M) - 1):
            upto = slice(0, band + 1)
            marked, correct = stats["band_cells"][upto].sum(), stats["band_floor"][upto].sum()
            share = stats["band_floor"][band] / max(stats["band_cells"][band], 1)
            print(f"| {BAND_M[band]:g}–{BAND_M[band + 1]:g} | "
                  f"{stats['band_cells'][band] / cells:.3f} | {share:.3f} | "
                  f"{correct / max(marked, 1):.3f} / {correct / floor:.3f} |")


if __name__ == "__main__":
    main()

"""How evenly the envelope's draws cover it: the worst pairwise correlation of a draw's axes and
its centred discrepancy, for the plain scrambled Sobol sequence and for tuning.envelope.spread
(the same points with their axes decorrelated), over seeds and sizes. docs/robust_tuning.md
quotes its medians.

    python experiments/envelope_correlation.py [--seeds 50]
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.stats import qmc

from tuning import envelope

DIMS = len(envelope.CONTINUOUS) + 2  # the continuous axes, the sensor preset and the fault set


def worst_pair(u: np.ndarray) -> float:
    r = np.corrcoef(u.T)
    return float(np.abs(r - np.eye(len(r))).max())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50)
    args = parser.parse_args()
    print("| draws | Sobol worst |r| | spread worst |r| (max) | values moved | CD Sobol / spread |")
    print("|---|---|---|---|---|")
    for n in (16, 32, 64, 128, 256, 1024):
        rows = []
        for seed in range(args.seeds):
            sobol = qmc.Sobol(DIMS, scramble=True, seed=np.random.default_rng([seed, 0]))
            u = sobol.random_base2(int(np.ceil(np.log2(n))))[:n]
            v = envelope.spread(n, DIMS, np.random.default_rng([seed, 0]))
            cd = qmc.discrepancy(u, method="CD"), qmc.discrepancy(v, method="CD")
            rows.append((worst_pair(u), worst_pair(v), float((u != v).mean()), *cd))
        a = np.array(rows)
        med = np.median(a, axis=0)
        print(
            f"| {n} | {med[0]:.3f} | {med[1]:.4f} ({a[:, 1].max():.4f}) | {med[2]:.0%} | "
            f"{med[3]:.2e} / {med[4]:.2e} |"
        )


if __name__ == "__main__":
    main()

"""How often a *consistent* filter's per-run ANEES falls inside the band
:func:`testbed.scoring.consistency.nees_stats` gives it, for error processes of known
correlation: the size of the battery's "ANEES inside the 95 % band" test.  Two sample counts:
the run's own (:func:`~testbed.scoring.consistency.effective_sample_count`, the band a
filter with ``nees_model`` off gets) and the model's
(:func:`~testbed.scoring.consistency.model_sample_count` with the correlation the process
has, as the EKF records it from its own transition).

    python bench/anees_band.py [--runs 400] [--epochs 600] [--seed 100]

Each synthetic run: 9 whitened error components, each a unit-variance first-order
Gauss-Markov sequence at 1 Hz with the stated correlation time (the NEES of a filter whose
covariance is exactly right), NEES = sum of squares.  A band of the right size holds ~95 %
of them.  The battery's runs are 8-15 min at 1 Hz ticks, and the ekf's position error is
dominated by the receiver's correlated error (Gauss-Markov, 600 s in the GNSS model): the
first rows are what that looks like.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

#: (label, correlation times [s] of the 9 components)
CASES = (("3 x 600 s (position) + 6 x 30 s", [600.0] * 3 + [30.0] * 6),
         ("3 x 600 s (position) + 6 x 5 s", [600.0] * 3 + [5.0] * 6),
         ("9 x 600 s", [600.0] * 9),
         ("9 x 60 s", [60.0] * 9),
         ("9 x 5 s", [5.0] * 9))


def gauss_markov(n: int, tau_s: float, rng: np.random.Generator) -> np.ndarray:
    """A stationary unit-variance first-order Gauss-Markov sequence at 1 Hz, (n,)."""
    a = np.exp(-1.0 / tau_s)
    w = rng.normal(size=n) * np.sqrt(1.0 - a * a)
    x = np.empty(n)
    x[0] = rng.normal()
    for k in range(1, n):
        x[k] = a * x[k - 1] + w[k]
    return x


def main(argv=None) -> int:
    from testbed.scoring.consistency import effective_sample_count, model_sample_count, nees_stats
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=400)
    ap.add_argument("--epochs", type=int, default=600)
    ap.add_argument("--seed", type=int, default=100)
    a = ap.parse_args(argv)
    rng = np.random.default_rng(a.seed)
    print(f"{'components':36s} {'inside: own count':>17s} {'model count':>12s} "
          f"{'median n_eff':>13s} {'model n_eff':>12s}")
    lag = np.arange(1, a.epochs)
    for label, taus in CASES:
        rho2 = sum(np.exp(-2.0 * lag / t) for t in taus)    # the whitened lag-covariance
        c = np.concatenate([[0.0], np.cumsum(rho2)])         # sum over the epochs before
        inside, inside_m, neff = 0, 0, []
        for _ in range(a.runs):
            z = np.array([gauss_markov(a.epochs, t, rng) for t in taus])
            x = (z * z).sum(axis=0)
            s = nees_stats(x, len(taus), n_eff=effective_sample_count(x))
            n_m = model_sample_count(x, c, len(taus))
            inside += s["inside"]
            inside_m += nees_stats(x, len(taus), n_eff=n_m)["inside"]
            neff.append(s["n_eff"])
        print(f"{label:36s} {inside / a.runs:17.3f} {inside_m / a.runs:12.3f} "
              f"{np.median(neff):13.1f} {n_m:12.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

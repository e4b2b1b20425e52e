"""Morris screening and Sobol indices (SALib) of the peak occupant acceleration over
the gas-bag parameters in the ranges of crashdae.app.study.sensitivity.RANGES (test 1).

    python studies/global_sensitivity.py OUT_DIR
"""
import sys
from pathlib import Path

from crashdae.app.study.sensitivity import morris, plot_global, sobol

if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/global")
    mo, so = morris(out, workers=2, trajectories=12), sobol(out, workers=2, base_samples=128)
    plot_global(mo, so, out / "global_sensitivity.png")
    for name, mu, st in zip(mo["names"], mo["mu_star"], so["ST"]):
        print(f"{name:34s} Morris mu* {mu:7.2f} g   Sobol ST {st:6.3f}")

"""Calibrate the EH101 structure to the paper's Test 1 without airbags (Table 6, row 1).

    python studies/calibrate_eh101.py [--maxfev N]

The only calibration the project allows (issue: 'structural stiffness and
damping may be tuned, and only against Test 1 without airbags'): the four
multipliers of the [calibration] section of models/eh101.toml are fitted by
Nelder-Mead on log(multiplier) to minimise sum(log(peak / paper)^2) over the
pilot, passenger and engine peaks (-71, -140, -56 g).  The result is printed;
copying it into models/eh101.toml is a deliberate, reviewed step.
"""
import argparse
import math

import numpy as np
from scipy.optimize import minimize

from crashdae import crash

TARGETS = {"pilot": -71.0, "passenger": -140.0, "engine": -56.0}   # paper Table 6
KEYS = ("calibration.belly_force_scale", "calibration.pilot_seat_stiffness_scale",
        "calibration.engine_mount_stiffness_scale", "calibration.structural_damping_ratio")


def objective(log_values, history):
    overrides = [f"{k}={math.exp(v):.6g}" for k, v in zip(KEYS, log_values)]
    run = crash.simulate(crash.load("models/eh101.toml", test=1, airbags="none",
                                    overrides=overrides))
    peaks = run.summary()["peaks_g"]
    err = sum(math.log(peaks[k] / TARGETS[k]) ** 2 for k in TARGETS)
    history.append((overrides, peaks, err))
    print(f"{len(history):3d} err {err:.5f} " + " ".join(o.split('=')[-1] for o in overrides)
          + " | " + " ".join(f"{k} {v:.1f}" for k, v in peaks.items()), flush=True)
    return err


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maxfev", type=int, default=80)
    ap.add_argument("--start", type=float, nargs=4, default=[1.0, 1.0, 1.0, 0.05])
    args = ap.parse_args()
    history = []
    x0 = np.log(args.start)
    simplex = np.vstack([x0] + [x0 + 0.25 * np.eye(4)[i] for i in range(4)])  # +28% steps
    minimize(objective, x0, args=(history,), method="Nelder-Mead",
             options={"maxfev": args.maxfev, "xatol": 1e-3, "fatol": 1e-5,
                      "initial_simplex": simplex})
    best = min(history, key=lambda h: h[2])
    print("\nbest:", "\n  ".join(best[0]), "\npeaks:", best[1], "objective:", best[2])

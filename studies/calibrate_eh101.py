"""Calibrate the baseline EH101 on the paper's no-airbag evidence (issue 10).

    python studies/calibrate_eh101.py [--out docs/calibration] [--write]
                                      [--screen N] [--max-nfev N]

The same as ``crashdae study calibration``; the steps are in
crashdae/app/study/calibration.py, the targets in crashdae/workflows/calibration/targets.py,
the parameters in crashdae/cases/eh101/calibration_ranges.py.  Nothing from a run with
airbags is read; no airbag or bag-model number changes.
"""
import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from crashdae.app.study import calibration  # noqa: E402

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/calibration")
    ap.add_argument("--screen", type=int, default=256, help="Sobol screening points (power of 2)")
    ap.add_argument("--max-nfev", type=int, default=40)
    ap.add_argument("--write", action="store_true",
                    help="write the calibrated multipliers into models/eh101.toml")
    args = ap.parse_args()
    print("wrote", calibration.run(args.out, n_screen=args.screen, max_nfev=args.max_nfev,
                                    write=args.write))

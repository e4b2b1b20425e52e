"""Peak occupant acceleration over bag height x initial pressure (test 1, gas bags),
through `crashdae.sweep` (resumable, parallel), with the paper's designs marked.

    python studies/sweep_height_pressure.py OUT_DIR
"""
import sys
from pathlib import Path

import numpy as np

from crashdae.app.study.sensitivity import height_pressure, plot_height_pressure

if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/height_pressure")
    hp = height_pressure(out, workers=2, heights=np.linspace(0.35, 0.9, 12),
                         pressures=np.geomspace(10, 8000, 8))
    plot_height_pressure(hp, out / "height_pressure.png")
    print(f"wrote {out / 'height_pressure.png'}")

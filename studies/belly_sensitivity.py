"""How much do the no-airbag peaks depend on the assumed belly bottoming branch?

    python studies/belly_sensitivity.py [OUT_DIR]

The belly crush curves of models/eh101.toml are assumed (the paper gives none):
a plateau to 0.15 m and a stiff bottoming branch from 0.15 to 0.18 m, whose
slope continues beyond.  This scales that branch's force rise (the 0.18 m
point: F(0.15) + s (F(0.18) - F(0.15)), s = 0.25 ... 2) and runs Test 1 (the
calibration case, 11 m/s) and Test 2 (15 m/s) without airbags.  Nothing is
tuned or kept: it shows which peaks the calibration data can constrain.
Writes belly_sensitivity.md and .png to OUT_DIR (default out/belly).
"""
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from crashdae import crash  # noqa: E402
from crashdae.cases import eh101 as aircraft

MODEL = Path(__file__).resolve().parents[1] / "models" / "eh101.toml"
SCALES = (0.25, 0.5, 1.0, 2.0)
PAPER = {1: {"pilot": -71, "passenger": -140, "engine": -56},
         2: {"pilot": -160, "passenger": -225, "engine": -58}}   # Tables 6-7, no airbags


def overrides(scale: float) -> list[str]:
    flat = aircraft.load_aircraft(MODEL)           # dotted keys, as --set takes them
    out = []
    for key in [k for k in flat if k.startswith("belly.") and k.endswith(".force_N")]:
        f = list(flat[key])
        f[-1] = f[-2] + scale * (f[-1] - f[-2])
        out.append(f"{key}=[{', '.join(f'{v:g}' for v in f)}]")
    return out


def main(out_dir: Path) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    rows, peaks = [], {}
    for test in (1, 2):
        for s in SCALES:
            run = crash.simulate(crash.load(MODEL, test, "none", overrides=overrides(s)))
            pk = run.summary()["peaks_g"]
            peaks[test, s] = pk
            rows.append(f"| {test} | {s:g} | " + " | ".join(
                f"{pk[k]:.1f} ({100 * (pk[k] / PAPER[test][k] - 1):+.0f}%)" for k in crash.ROLES) + " |")
            print(rows[-1], flush=True)
    md = ["# Belly bottoming branch: sensitivity of the no-airbag peaks", "",
          "Scale s of the force rise from 0.15 to 0.18 m (s = 1: models/eh101.toml). "
          "Peaks in g, deviation from the paper's Tables 6-7 in brackets.", "",
          "| test | s | pilot | passenger | engine |", "|---|---:|---:|---:|---:|", *rows, ""]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8))
    for ax, role in zip(axes, crash.ROLES):
        for test, marker in ((1, "o-"), (2, "s-")):
            ax.plot(SCALES, [peaks[test, s][role] for s in SCALES], marker, label=f"test {test}")
            ax.axhline(PAPER[test][role], ls=":", color="C0" if test == 1 else "C1")
        ax.set(xscale="log", xlabel="bottoming force scale s", ylabel="peak (g)", title=role)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_dir / "belly_sensitivity.png", dpi=100)
    md.append("![sensitivity](belly_sensitivity.png)")
    path = out_dir / "belly_sensitivity.md"
    path.write_text("\n".join(md) + "\n")
    return path


if __name__ == "__main__":
    print(main(Path(sys.argv[1] if len(sys.argv) > 1 else "out/belly")))

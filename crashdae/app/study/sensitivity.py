"""The sensitivity study: which bag parameters drive occupant loads, and how much.

Four parts, each also a short script in ``studies/``:

* local sensitivities (``crashdae.sensitivity``) of designs 1-3 in tests 1-2,
  both airbag representations: elasticities of the occupant peaks;
* one- and two-parameter sweeps (``crashdae.sweep``) of the peak occupant
  acceleration over bag height x initial pressure, contour plot with the
  paper's three designs marked;
* global sensitivity over the gas-bag parameters in physical ranges (``RANGES``):
  Morris screening and Sobol indices with confidence intervals, sampled and
  estimated by SALib;
* the paper's conclusions restated from these numbers.

Sweeps and samples are run through ``crashdae.sweep`` into DIR/runs/*, so an
interrupted study resumes without redoing runs.  ``crashdae study sensitivity``.
"""
from __future__ import annotations

from crashdae.core.files import MODELS_DIR

import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from crashdae import crash
from crashdae.workflows import sweep  # noqa: E402
from crashdae.workflows.sensitivity import sensitivities  # noqa: E402

AIRCRAFT = str(MODELS_DIR / "eh101.toml")
DESIGNS = ("design1", "design2", "design3")
#: the gas-bag parameters and their ranges for the global analysis, with the reason
RANGES = {
    "airbag.bag.semi_axis_x_m": (0.5, 0.7, "bag footprint: 1.0-1.4 m diameter under a "
                                           "fuselage about 1.4 m wide at the bag rows"),
    "airbag.bag.semi_axis_y_m": (0.4, 0.9, "bag height 0.8-1.8 m: from below the 1 m ground "
                                           "clearance to above design 2 (1.5 m)"),
    "airbag.bag.p0_gauge_Pa": (10.0, 8000.0, "initial gauge pressure from design 3 (about "
                                             "atmospheric) to twice design 1"),
    "airbag.bag.vent.rate_Pa_per_s": (10e3, 800e3, "vent rate from design 3 (10 kPa/s) to "
                                                   "twice design 1"),
    "airbag.bag.stretch_m2_per_N": (1e-6, 4e-6, "fabric stretch factor half to twice the "
                                                "Nieboer value of all designs"),
}
#: the paper's designs in the height x pressure plane (Y, p0) (models/airbags/*.toml)
DESIGN_POINTS = {"design1": (0.5, 4000.0), "design2": (0.75, 4000.0), "design3": (0.5, 10.0)}
OCCUPANTS = ("pilot", "passenger")


# -- 1: local sensitivities -------------------------------------------------------------
def local_table(tests=(1, 2), representations=("gas", "spring")) -> list[dict]:
    """Elasticities of the occupant peaks to each design's default parameters."""
    rows = []
    for test in tests:
        for rep in representations:
            for design in DESIGNS:
                sens = sensitivities(crash.load(AIRCRAFT, test, design, rep))
                for prm in sens.parameters:
                    row = {"test": test, "airbags": design, "model": rep, "parameter": prm,
                           "value": sens.values[prm]}
                    for role in OCCUPANTS:
                        key = f"peaks_g.{role}"
                        row[f"{role}_peak_g"] = sens.results[key].value
                        row[f"{role}_elasticity"] = sens.elasticity(key, prm)
                        row[f"{role}_note"] = sens.results[key].note
                    rows.append(row)
    return rows


def format_local(rows) -> str:
    lines = ["| test | airbags | model | parameter | value | pilot peak (g) | pilot elasticity "
             "| passenger peak (g) | passenger elasticity |", "|---|---|---|---|---|---|---|---|---|"]
    fmt = lambda e: "not differentiable" if e is None else f"{e:+.3f}"
    for r in rows:
        lines.append(f"| {r['test']} | {r['airbags']} | {r['model']} | "
                     f"`{r['parameter'].replace('airbag.', '')}` | {r['value']:.4g} | "
                     f"{r['pilot_peak_g']:.1f} | {fmt(r['pilot_elasticity'])} | "
                     f"{r['passenger_peak_g']:.1f} | {fmt(r['passenger_elasticity'])} |")
    return "\n".join(lines)


# -- 2: sweeps ---------------------------------------------------------------------------
def _run(out: Path, name: str, keys, rows, workers: int, test: int = 1, design="design1",
         progress=True) -> list[dict]:
    spec = sweep.SweepSpec(AIRCRAFT, {"test": str(test), "airbags": design, "airbag_model": "gas"},
                           solver="native", keys=list(keys),
                           rows=[[repr(float(v)) for v in row] for row in rows])
    sweep.run(spec, out / "runs" / name, workers=workers, progress=progress)
    return sweep.read_runs(out / "runs" / name)


def _occupant_peak(row) -> float:
    """The larger magnitude of the pilot and passenger peaks (g), NaN if the run failed."""
    if row["status"] != "ok":
        return float("nan")
    return max(abs(float(row["peaks_g.pilot"])), abs(float(row["peaks_g.passenger"])))


def height_pressure(out: Path, workers: int, heights, pressures, progress=True) -> dict:
    """One-parameter sweeps (height, pressure) and the two-parameter grid, test 1."""
    one_h = _run(out, "height", ["airbag.bag.semi_axis_y_m"], [[y] for y in heights], workers,
                 progress=progress)
    one_p = _run(out, "pressure", ["airbag.bag.p0_gauge_Pa"], [[p] for p in pressures],
                 workers, progress=progress)
    grid = _run(out, "height_pressure", ["airbag.bag.semi_axis_y_m", "airbag.bag.p0_gauge_Pa"],
                [[y, p] for y in heights for p in pressures], workers, progress=progress)
    Z = np.array([_occupant_peak(r) for r in grid]).reshape(len(heights), len(pressures))
    return {"heights": np.array(heights), "pressures": np.array(pressures),
            "height_peak": np.array([_occupant_peak(r) for r in one_h]),
            "pressure_peak": np.array([_occupant_peak(r) for r in one_p]), "grid": Z}


def plot_height_pressure(hp: dict, path: Path) -> None:
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    H, P = 2 * hp["heights"], hp["pressures"]
    axes[0].plot(H, hp["height_peak"], "o-")
    axes[0].set_xlabel("bag height 2Y (m)")
    axes[0].set_ylabel("peak occupant acceleration (g)")
    axes[0].set_title("height (p0 = 4 kPa)")
    axes[1].semilogx(P, hp["pressure_peak"], "o-")
    axes[1].set_xlabel("initial gauge pressure p0 (Pa)")
    axes[1].set_title("pressure (height 1 m)")
    ax = axes[2]
    cs = ax.contourf(P, H, hp["grid"], levels=14, cmap="viridis")
    ax.contour(P, H, hp["grid"], levels=[25], colors="w", linewidths=1.5)
    fig.colorbar(cs, ax=ax, label="peak occupant acceleration (g)")
    for name, (y, p0) in DESIGN_POINTS.items():
        ax.plot(p0, 2 * y, "r*", ms=12)
        ax.annotate(name, (p0, 2 * y), textcoords="offset points", color="r",
                    xytext=(-58, 6) if p0 > 1e3 else (6, 6))
    ax.set_xscale("log")
    ax.set_xlabel("initial gauge pressure p0 (Pa)")
    ax.set_ylabel("bag height 2Y (m)")
    ax.set_title("test 1, gas bags, vent 400 kPa/s (white: 25 g)")
    for a in axes[:2]:
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# -- 3: global sensitivity (SALib) --------------------------------------------------------
def _problem() -> dict:
    return {"num_vars": len(RANGES), "names": list(RANGES),
            "bounds": [[lo, hi] for lo, hi, _ in RANGES.values()]}


def morris(out: Path, workers: int, trajectories: int, seed: int = 1, progress=True) -> dict:
    from SALib.analyze import morris as morris_analyze
    from SALib.sample import morris as morris_sample
    problem = _problem()
    X = morris_sample.sample(problem, trajectories, num_levels=4, seed=seed)
    rows = _run(out, "morris", problem["names"], X, workers, progress=progress)
    Y = np.array([_occupant_peak(r) for r in rows])
    res = morris_analyze.analyze(problem, X, Y, num_levels=4, seed=seed, print_to_console=False)
    return {"names": problem["names"], "mu_star": np.array(res["mu_star"]),
            "mu_star_conf": np.array(res["mu_star_conf"]), "sigma": np.array(res["sigma"]),
            "runs": len(Y), "failed": int(np.sum(~np.isfinite(Y)))}


def sobol(out: Path, workers: int, base_samples: int, seed: int = 1, progress=True) -> dict:
    from SALib.analyze import sobol as sobol_analyze
    from SALib.sample import sobol as sobol_sample
    problem = _problem()
    X = sobol_sample.sample(problem, base_samples, calc_second_order=False, seed=seed)
    rows = _run(out, "sobol", problem["names"], X, workers, progress=progress)
    Y = np.array([_occupant_peak(r) for r in rows])
    if not np.all(np.isfinite(Y)):
        raise RuntimeError(f"{int(np.sum(~np.isfinite(Y)))} Sobol runs failed (DIR/runs/sobol)")
    res = sobol_analyze.analyze(problem, Y, calc_second_order=False, seed=seed,
                                print_to_console=False)
    return {"names": problem["names"], "S1": np.array(res["S1"]),
            "S1_conf": np.array(res["S1_conf"]), "ST": np.array(res["ST"]),
            "ST_conf": np.array(res["ST_conf"]), "runs": len(Y)}


def plot_global(mo: dict, so: dict, path: Path) -> None:
    short = [n.replace("airbag.bag.", "") for n in mo["names"]]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    ax = axes[0]
    ax.errorbar(mo["mu_star"], mo["sigma"], xerr=mo["mu_star_conf"], fmt="o")
    for x, y, n in zip(mo["mu_star"], mo["sigma"], short):
        ax.annotate(n, (x, y), textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.set_xlabel("Morris mu* (g)")
    ax.set_ylabel("Morris sigma (g)")
    ax.set_title(f"Morris screening ({mo['runs']} runs)")
    ax = axes[1]
    idx = np.arange(len(short))
    ax.bar(idx - 0.2, so["S1"], 0.4, yerr=so["S1_conf"], label="first order S1")
    ax.bar(idx + 0.2, so["ST"], 0.4, yerr=so["ST_conf"], label="total ST")
    ax.set_xticks(idx, short, rotation=20, fontsize=8)
    ax.set_ylabel("Sobol index (95% confidence)")
    ax.set_title(f"Sobol indices of the peak occupant acceleration ({so['runs']} runs)")
    ax.legend()
    for a in axes:
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# -- 4: the paper's conclusions, from our numbers -------------------------------------------
def conclusions(local_rows, mo: dict, so: dict) -> list[str]:
    names = [n.replace("airbag.bag.", "") for n in so["names"]]
    order = np.argsort(-so["ST"])
    top = names[order[0]]
    height_first = top == "semi_axis_y_m"
    i_p0, i_y = names.index("p0_gauge_Pa"), names.index("semi_axis_y_m")
    lines = [
        f"* **Bag height matters most** (paper): {'holds' if height_first else 'does not hold'}. "
        f"Largest total Sobol index: {top} (ST = {so['ST'][order[0]]:.2f} "
        f"+- {so['ST_conf'][order[0]]:.2f}); bag height ST = {so['ST'][i_y]:.2f}, "
        f"Morris mu* {mo['mu_star'][i_y]:.1f} g.",
        f"* **Initial pressure matters little** (paper): "
        f"{'holds' if so['ST'][i_p0] < 0.1 else 'does not hold'}: ST(p0) = {so['ST'][i_p0]:.3f} "
        f"+- {so['ST_conf'][i_p0]:.3f}, Morris mu* {mo['mu_star'][i_p0]:.2f} g over 10 Pa-8 kPa.",
    ]
    peaks = {}
    for r in local_rows:
        peaks[(r["test"], r["model"], r["airbags"])] = (r["pilot_peak_g"], r["passenger_peak_g"])
    for model in ("gas", "spring"):
        diffs = []
        for test in (1, 2):
            if (test, model, "design1") in peaks and (test, model, "design3") in peaks:
                a, b = peaks[(test, model, "design1")], peaks[(test, model, "design3")]
                diffs += [abs(x - y) / abs(x) for x, y in zip(a, b)]
        if diffs:
            lines.append(f"* **Design 3 ~ design 1** (paper), {model} bags: the occupant peaks of "
                         f"tests 1-2 differ by at most {100 * max(diffs):.1f}%: "
                         f"{'holds' if max(diffs) < 0.1 else 'does not hold'} (bound 10%).")
    return lines


def run(out_dir, quick: bool = False, progress: bool = True, jobs: int = 2) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    tests = (1,) if quick else (1, 2)
    local = local_table(tests=tests)
    heights = np.linspace(0.35, 0.9, 4 if quick else 12)
    pressures = np.geomspace(10, 8000, 3 if quick else 8)
    hp = height_pressure(out, jobs, heights, pressures, progress)
    plot_height_pressure(hp, out / "height_pressure.png")
    mo = morris(out, jobs, 2 if quick else 12, progress=progress)
    so = sobol(out, jobs, 8 if quick else 128, progress=progress)
    plot_global(mo, so, out / "global_sensitivity.png")
    short = [n.replace("airbag.bag.", "") for n in so["names"]]
    lines = ["# Sensitivity of occupant loads to the bag parameters", "",
             "Generated by `crashdae study sensitivity`" + (" --quick" if quick else "") +
             f" in {time.perf_counter() - t0:.0f} s.  Peak occupant acceleration = the larger "
             "magnitude of the pilot and passenger peaks before rebound (g).", "",
             "## Conclusions of the paper, from these numbers", "",
             *conclusions(local, mo, so), "",
             "## Local sensitivities (IDAS forward sensitivities)", "",
             "Elasticity: % change of the peak per % change of the parameter (a negative "
             "elasticity of a negative peak: its magnitude falls).  Spring bags: the bag height "
             "and the KRASH spring values the model uses.", "", format_local(local), "",
             "## Height and pressure sweeps (test 1, gas bags)", "",
             "![height and pressure](height_pressure.png)", "",
             f"Heights 2Y = {', '.join(f'{2 * y:.2f}' for y in heights)} m; pressures "
             f"{', '.join(f'{p:.0f}' for p in pressures)} Pa; the vent rate is design 1's, so "
             "design 3 (10 kPa/s) is marked at its height and pressure only.", "",
             "## Global sensitivity (SALib), test 1, gas bags", "",
             "| parameter | range | reason | Morris mu* (g) | sigma (g) | Sobol S1 | Sobol ST |",
             "|---|---|---|---|---|---|---|"]
    for i, (name, (lo, hi, why)) in enumerate(RANGES.items()):
        lines.append(f"| `{short[i]}` | {lo:g} - {hi:g} | {why} | {mo['mu_star'][i]:.2f} +- "
                     f"{mo['mu_star_conf'][i]:.2f} | {mo['sigma'][i]:.2f} | {so['S1'][i]:.3f} +- "
                     f"{so['S1_conf'][i]:.3f} | {so['ST'][i]:.3f} +- {so['ST_conf'][i]:.3f} |")
    lines += ["", f"Morris: {mo['runs']} runs ({mo['failed']} failed); Sobol (Saltelli, first "
              f"and total order): {so['runs']} runs; 95% confidence intervals by SALib's "
              "bootstrap.", "", "![global](global_sensitivity.png)", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path

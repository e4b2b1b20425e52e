"""The occupant study (issue 12): does the crew survive without spinal injury?

For the paper's tests 1-3 and the 13 m/s requirement crash (gear up and down),
without airbags and with designs 1-3 (gas bags), with the paper's rigid seats and
with stroking seats: each occupant's DRI, lumbar load and seat-pan peak against
their limits, the seat stroke used and left, and the paper's closing claim (bags
plus stroking seats bring the occupants to an acceptable level) as yes or no per
case.  It opens with the DRI model's checks against its analytic solution.  Writes
report.md with figures; runs go to a process pool.
"""
from __future__ import annotations

from crashdae.core.files import MODELS_DIR

import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from crashdae import crash  # noqa: E402
from crashdae.components.spine import G_DRI  # noqa: E402
from crashdae.workflows.occupant import DRI_LIMIT, LUMBAR_LIMIT_N, PEAK_LIMIT_G, exact_pulse_dri, pulse_dri, short_pulse_factor
from crashdae.app.study.pool import run_all

MODELS = MODELS_DIR
AIRCRAFT = str(MODELS / "eh101.toml")
SCENARIOS = {"test 1": "1", "test 2": "2", "test 3": "3",
             "13 m/s gear up": str(MODELS / "scenarios" / "requirement_gear_up.toml"),
             "13 m/s gear down": str(MODELS / "scenarios" / "requirement_gear_down.toml")}
DESIGNS = ("none", "design1", "design2", "design3")
SEATS = ("rigid", "stroking")
OCCUPANTS = crash.OCCUPANTS
#: the issue's bound on the DRI against its analytic solution
DRI_CHECK_BOUND = 0.01
DRI_CHECKS = (("half_sine", 20.0, 0.05), ("half_sine", 40.0, 0.02), ("rectangular", 10.0, 0.05),
              ("rectangular", 25.0, 0.01))
SHORT_PULSE = ("rectangular", 100.0, 0.0005)      # 0.5 ms: 1/50 of the spine's quarter period
HISTORY = tuple(f"{occ}_{s}" for occ in OCCUPANTS for s in ("seat_accel_g", "dri"))


def specs(quick: bool = False) -> list[tuple]:
    scenarios = ("test 1", "13 m/s gear down") if quick else tuple(SCENARIOS)
    designs = ("none", "design2") if quick else DESIGNS
    return [(sc, d, seat) for sc in scenarios for d in designs for seat in SEATS]


def run_one(spec) -> dict:
    scenario, design, seats = spec
    t0 = time.perf_counter()
    run = crash.simulate(crash.load(AIRCRAFT, SCENARIOS[scenario], design, "gas", seats=seats))
    r = run.result
    step = max(1, len(r.t) // 5000)
    hist = {"t": r.t[::step], **{n: r[n][::step] for n in HISTORY}}
    return {"key": spec, "summary": run.summary(), "hist": hist, "rebound": rebound(run),
            "wall_s": time.perf_counter() - t0}


def rebound(run) -> dict:
    """What follows the airframe's rebound: the largest kinetic energy after it (as a
    fraction of the impact's), and each stroking seat's stroke rate at it (the bucket's
    speed down the frame: what the stroke left must still absorb)."""
    r, t_reb = run.result, run.t_rebound
    if t_reb is None:
        return {"ke_fraction": None, "stroke_rate_mps": {}}
    i = int(np.searchsorted(r.t, t_reb))
    ke = r["kinetic_energy_J"]
    rates = {occ: float(np.gradient(r[f"{occ}_seat.stroke_used_m"], r.t)[i])
             for occ in OCCUPANTS if f"{occ}_seat.stroke_used_m" in r.signals}
    return {"ke_fraction": float(np.max(ke[i:]) / ke[0]), "stroke_rate_mps": rates}


def dri_checks() -> list[dict]:
    """The DRI model (IDAS) against the exact matrix-exponential solution, and the
    short-pulse limit 3.96 dv."""
    rows = []
    for shape, amp, dur in DRI_CHECKS:
        got, want = pulse_dri(shape, amp, dur), exact_pulse_dri(shape, amp, dur)
        rows.append({"case": f"{shape.replace('_', '-')} {amp:g} g, {dur * 1e3:g} ms",
                     "model": got, "exact": want, "dev": got / want - 1})
    shape, amp, dur = SHORT_PULSE
    dv = amp * G_DRI * dur
    got = pulse_dri(shape, amp, dur)
    rows.append({"case": f"short pulse: {amp:g} g for {dur * 1e3:g} ms (dv {dv:.3f} m/s)",
                 "model": got, "exact": 3.96 * dv, "dev": got / (3.96 * dv) - 1})
    return rows


def run(out_dir, quick: bool = False, progress: bool = True, jobs: int = 2) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    checks = dri_checks()
    todo = specs(quick)
    occ = lambda res: res["summary"]["occupants"]
    done = run_all(run_one, todo, jobs, "occupant", progress,
                   lambda res: f"{' '.join(res['key'])}: DRI pilot {occ(res)['pilot']['dri']:.1f}, "
                               f"passenger {occ(res)['passenger']['dri']:.1f}")
    results = {res["key"]: res for res in done}
    figures = [_plot_criteria(out, results, sc) for sc in _scenarios(results)]
    figures.append(_plot_histories(out, results, _scenarios(results)[0], "design2"))
    path = out / "report.md"
    path.write_text(report(results, checks, figures, time.perf_counter() - start))
    return path


def _scenarios(results) -> list[str]:
    return [sc for sc in SCENARIOS if any(k[0] == sc for k in results)]


def _designs(results) -> list[str]:
    return [d for d in DESIGNS if any(k[1] == d for k in results)]


# -- the report --------------------------------------------------------------------------
#: the two windows each criterion is read over: the whole run, and up to the
#: airframe's rebound (the paper's window)
WINDOWS = {"run": ("dri", "lumbar_load_N", "peak_g", "passes"),
           "to rebound": ("dri_to_rebound", "lumbar_load_to_rebound_N", "peak_to_rebound_g",
                          "passes_to_rebound")}


def acceptable(summary: dict, window: str = "run") -> bool:
    """Every occupant within every limit (DRI, lumbar load, seat-pan peak) over ``window``."""
    key = WINDOWS[window][3]
    return all(all(o[key].values()) for o in summary["occupants"].values())


def _cell(o: dict, window: str) -> str:
    dri, lumbar, peak, passes = WINDOWS[window]
    mark = lambda ok: "" if ok else " **F**"
    ok = o[passes]
    text = (f"{o[dri]:.1f}{mark(ok['dri'])} / {o[lumbar] / 1e3:.2f}{mark(ok['lumbar_load'])} / "
            f"{o[peak]:.1f}{mark(ok['peak_g'])}")
    if o["stroke_used_m"] is not None:
        if window == "run":
            text += (f" / {o['stroke_used_m']:.3f} m" +
                     (" BOTTOMED" if o["bottomed"] else f" ({o['stroke_margin_m']:.3f} left)"))
        else:
            text += f" / {o['stroke_to_rebound_m']:.3f} m"
    return text


def _scenario_table(results, scenario) -> list[str]:
    L = [f"| {scenario} | seats | window | pilot: DRI / lumbar kN / peak g / stroke | passenger | "
         "all within limits | time beyond 25 g, pilot / passenger |", "|---|---|---|---|---|---|---|"]
    for design in _designs(results):
        for seats in SEATS:
            s = results[(scenario, design, seats)]["summary"]
            occ = s["occupants"]
            beyond = " / ".join(f"{1e3 * occ[o]['time_beyond_25g_s']:.1f}" for o in OCCUPANTS)
            for window in WINDOWS:
                L.append(f"| {design} | {seats} | {window} | {_cell(occ['pilot'], window)} | "
                         f"{_cell(occ['passenger'], window)} | "
                         f"{'yes' if acceptable(s, window) else 'no'} | "
                         f"{beyond + ' ms' if window == 'run' else ''} |")
    return L


def _claim_rows(results) -> list[str]:
    """The paper's claim, case by case: airbags plus stroking seats acceptable?"""
    L = ["| case | acceptable over the run? | worst DRI / lumbar kN / peak g | a seat bottoms | "
         "acceptable up to rebound? | worst DRI / lumbar kN / peak g | KE after rebound / "
         "impact KE | stroke rate at rebound, pilot / passenger |",
         "|---|---|---|---|---|---|---:|---|"]
    worst = lambda occ, w: (f"{max(o[WINDOWS[w][0]] for o in occ):.1f} / "
                            f"{max(o[WINDOWS[w][1]] for o in occ) / 1e3:.2f} / "
                            f"{min(o[WINDOWS[w][2]] for o in occ):.1f}")
    for scenario in _scenarios(results):
        for design in [d for d in _designs(results) if d != "none"]:
            s = results[(scenario, design, "stroking")]["summary"]
            occ = list(s["occupants"].values())
            reb = results[(scenario, design, "stroking")]["rebound"]
            ke = "-" if reb["ke_fraction"] is None else f"{reb['ke_fraction']:.2f}"
            rates = " / ".join(f"{reb['stroke_rate_mps'][o]:.1f}" for o in OCCUPANTS
                               if o in reb["stroke_rate_mps"]) or "-"
            L.append(f"| {scenario}, {design} | **{'yes' if acceptable(s) else 'no'}** | "
                     f"{worst(occ, 'run')} | {'yes' if any(o['bottomed'] for o in occ) else 'no'} | "
                     f"**{'yes' if acceptable(s, 'to rebound') else 'no'}** | "
                     f"{worst(occ, 'to rebound')} | {ke} | {rates} m/s |")
    return L


def _count(results, seats, bags: bool, window: str) -> tuple[int, int]:
    keys = [k for k in results if k[2] == seats and (k[1] != "none") == bags]
    return sum(acceptable(results[k]["summary"], window) for k in keys), len(keys)


def report(results, checks, figures, elapsed) -> str:
    L = ["# Occupant injury: rigid and stroking seats, with and without airbags", "",
         "Generated by `crashdae study occupant` (crashdae/app/study/occupant.py). Criteria and "
         "limits: docs/models/occupants.md. Every run is a prediction: nothing here was "
         "calibrated on occupant data (the seats' numbers are public design values).", "",
         f"Limits: DRI <= {DRI_LIMIT:g}; lumbar load <= {LUMBAR_LIMIT_N / 1e3:.2f} kN "
         f"(1500 lbf); seat-pan peak within {PEAK_LIMIT_G:g} g. Each criterion is read over "
         "two windows: the whole run (0.25 s; the spine lags the pulse, and a stroking seat "
         "goes on stroking after the airframe rebounds) and up to the airframe's rebound, the "
         "window in which the paper reads its peaks (it ignores later results). Airbags: the "
         "gas-dynamic bag model.", "",
         "## The DRI model against its analytic solution", "",
         "| pulse | model (IDAS) | exact | deviation | within 1% |", "|---|---:|---:|---:|---|"]
    for c in checks:
        L.append(f"| {c['case']} | {c['model']:.5f} | {c['exact']:.5f} | {c['dev']:+.2e} | "
                 f"{'yes' if abs(c['dev']) <= DRI_CHECK_BOUND else 'no'} |")
    L += ["", f"Exact: the matrix exponential of the linear spine (occupant.exact_pulse_dri); the "
              f"short-pulse reference is 3.96 dv (the impulse response's factor is "
              f"{short_pulse_factor():.4f} s/m).", "",
          "## Every case", "",
          "Cells: DRI / lumbar load (kN) / seat-pan peak (g, paper's sign) / seat stroke used "
          "(stroking seats); **F** marks a value beyond its limit.", ""]
    for scenario in _scenarios(results):
        L += _scenario_table(results, scenario) + [""]
    L += ["## The paper's claim: bags plus stroking seats bring the occupants to an acceptable "
          "level", "",
          "Stroking seats, each design with gas bags. The window up to rebound ends while the "
          "seats are still stroking (their rate there is in the last column), so it is the "
          "paper's reading, not the occupant's whole crash; the verdict over the run includes "
          "what the stroke left must absorb after the airframe rebounds with the kinetic "
          "energy given.", ""] + _claim_rows(results) + [""]
    for seats in SEATS:
        for bags in (False, True):
            (ok, n), (ok_r, _) = (_count(results, seats, bags, w) for w in WINDOWS)
            L.append(f"* {seats} seats, {'with' if bags else 'without'} airbags: every occupant "
                     f"within every limit in {ok} of {n} cases over the run, {ok_r} of {n} up "
                     "to rebound")
    L += ["", "## Figures", ""] + [f"![{f.stem}]({f.name})" for f in figures]
    drift = {seats: max(r["summary"]["energy"]["max_drift_rel"] for k, r in results.items()
                        if k[2] == seats) for seats in SEATS}
    L += ["", "Energy audit (absorbers' work included): largest drift "
              + ", ".join(f"{drift[s]:.1e} of the impact energy with {s} seats" for s in SEATS)
              + " (bound 1e-4)."]
    walls = [r["wall_s"] for r in results.values()]
    L += ["", f"{len(results)} crash runs ({sum(walls):.0f} s of runs, slowest {max(walls):.1f} s); "
              f"study {elapsed:.0f} s.", ""]
    return "\n".join(L)


# -- figures -----------------------------------------------------------------------------
def _plot_criteria(out, results, scenario) -> Path:
    """DRI, lumbar load and seat-pan peak per design, rigid vs stroking, over the run
    (bars) and up to rebound (black ticks); limits dashed."""
    designs = _designs(results)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    x = np.arange(len(designs))
    quantities = (("dri", "DRI", DRI_LIMIT, 1), ("lumbar_load_N", "lumbar load (kN)",
                                                 LUMBAR_LIMIT_N / 1e3, 1e-3),
                  ("peak_g", "seat-pan peak |g|", PEAK_LIMIT_G, -1))
    for ax, (key, label, limit, scale) in zip(axes, quantities):
        before = WINDOWS["to rebound"][WINDOWS["run"].index(key)]
        for j, (occ, seats) in enumerate((o, s) for o in OCCUPANTS for s in SEATS):
            occupants = [results[(scenario, d, seats)]["summary"]["occupants"][occ] for d in designs]
            ax.bar(x + (j - 1.5) * 0.2, [scale * o[key] for o in occupants], 0.2,
                   label=f"{occ}, {seats}", hatch="//" if seats == "stroking" else None,
                   color="C0" if occ == "pilot" else "C1", alpha=0.5 if seats == "rigid" else 0.9)
            ax.plot(x + (j - 1.5) * 0.2, [scale * o[before] for o in occupants], "k_", ms=11,
                    label="up to rebound" if j == 0 else None)
        ax.axhline(limit, color="k", ls="--", lw=1)
        ax.set_xticks(x, designs)
        ax.set_ylabel(label)
        ax.set_yscale("log")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"{scenario}: occupant criteria over the run (bars) and up to rebound "
                 "(ticks); dashed: limit")
    fig.tight_layout()
    path = out / f"occupants_{scenario.replace(' ', '_').replace('/', '')}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_histories(out, results, scenario, design) -> Path:
    """Seat-pan acceleration and DRI(t) of both occupants, rigid vs stroking."""
    fig, axes = plt.subplots(2, 2, figsize=(12, 6), sharex=True)
    for col, occ in enumerate(OCCUPANTS):
        for seats in SEATS:
            h = results[(scenario, design, seats)]["hist"]
            axes[0, col].plot(h["t"], h[f"{occ}_seat_accel_g"], label=seats)
            axes[1, col].plot(h["t"], h[f"{occ}_dri"], label=seats)
        axes[0, col].axhline(-PEAK_LIMIT_G, color="k", ls="--", lw=1)
        axes[1, col].axhline(DRI_LIMIT, color="k", ls="--", lw=1)
        axes[0, col].set_title(f"{occ}: seat pan (g, paper's sign)")
        axes[1, col].set_title(f"{occ}: DRI(t)")
        axes[1, col].set_xlabel("t (s)")
    axes[0, 0].legend()
    fig.suptitle(f"{scenario}, {design}: rigid and stroking seats")
    fig.tight_layout()
    path = out / f"histories_{scenario.replace(' ', '_')}_{design}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

"""The paper study: everything the paper shows, side by side with ours.

Bag validation (Figs 4-5), spring fits beside Tables 2-4 and Fig 10 (from
``bag_validation``), the 4 x 3 crash matrix with both airbag representations,
Tables 6-7 with deviations, Test 3's findings in numbers, time histories like
Figs 12-14, the oleo/airbag loads of Fig 15, checks of regularisation and
output-grid independence, energy audits and solver effort.  Writes report.md
and PNG figures.  Crash runs go to a process pool (one model build per
process and structure).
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
from crashdae.cases.eh101.paper_tables import PAPER  # noqa: E402,F401
from crashdae.app.study import bag_validation  # noqa: E402
from crashdae.cases.eh101 import load_aircraft
from crashdae.workflows.calibration.fit import Problem, exclude_cut_values
from crashdae.workflows.occupant import DRI_LIMIT, LUMBAR_LIMIT_N
from crashdae.app.study.pool import beside, run_all

AIRCRAFT = str(MODELS_DIR / "eh101.toml")
DESIGNS = ("none", "design1", "design2", "design3")
REPRESENTATIONS = ("spring", "gas")
ROLES = crash.ROLES
TABLE_TOL = 0.35          # issue: each prediction within 35% of the paper
TABLE_TOL_TIGHT = 0.25    # and the count within 25%
LAG_TARGET_S, LAG_TOL_S = 0.03, 0.01   # "delayed by around 0.03 s" (Fig 14), read +- 10 ms
SETTLE_FRACTION = 0.05    # the oleo load is "reduced to zero": last time above 5% of its maximum
REGULARISATION_KEYS = ("regularisation.contact_m", "regularisation.plastic_time_s",
                       "regularisation.failure_time_s", "regularisation.vent_cutoff_Pa")
HISTORY = ("pilot_accel_g", "passenger_accel_g", "engine_accel_g", "oleo_force_total_N",
           "cabin_airbag_force_N", "kinetic_energy_J")


def _key(test, design, rep, tag=""):
    return (test, design, "none" if design == "none" else rep, tag)


def matrix_specs() -> list[tuple]:
    specs = []
    for test in (1, 2, 3):
        for design in DESIGNS:
            for rep in (REPRESENTATIONS if design != "none" else ("none",)):
                specs.append((_key(test, design, rep), []))
    return specs


def check_specs() -> list[tuple]:
    """Regularisation scales x0.5 and x2, and a finer output grid."""
    specs = []
    for base in (_key(3, "none", "none"), _key(1, "design1", "gas")):
        for factor in (0.5, 2.0):
            over = [f"{k}={v}" for k, v in _scaled_regularisation(factor).items()]
            specs.append(((*base[:3], f"reg x{factor:g}"), over))
    specs.append(((1, "none", "none", "grid 2.5e-6 s"), ["scenario.output_step_s=2.5e-6"]))
    return specs


def _scaled_regularisation(factor):
    base = load_aircraft(AIRCRAFT)
    return {k: base[k] * factor for k in REGULARISATION_KEYS}


#: the backend of the crash runs: the compiled model (IDAS + KLU), 6-10x faster than
#: CasADi's IDAS with peaks within 3.7e-5 of it (docs/validation.md); ``--solver idas``
#: gives the CasADi runs
SOLVER = "native"


def run_one(spec) -> dict:
    (test, design, rep, tag), overrides, solver = spec
    t0 = time.perf_counter()
    run = crash.simulate(crash.load(AIRCRAFT, test, design,
                                    rep if rep != "none" else "gas", overrides), solver)
    summary = run.summary()
    r = run.result
    step = max(1, len(r.t) // 6000)            # plots need no more points than this
    hist = {"t": r.t[::step]}
    for name in HISTORY:
        hist[name] = r[name][::step]
    return {"key": (test, design, rep, tag), "summary": summary, "hist": hist,
            "total_s": time.perf_counter() - t0}


def _dev(ours, paper):
    return ours / paper - 1


def compile_one(spec) -> str:
    """Build (or find) the compiled library of a spec's structure: a 0.1 ms run."""
    (test, design, rep, _), overrides, solver = spec
    case = crash.load(AIRCRAFT, test, design, rep if rep != "none" else "gas",
                      overrides + ["scenario.t_end_s=1e-4"])
    crash.simulate(case, solver)
    return f"test {test} {design} {rep}"


def _one_per_structure(specs) -> list:
    """One spec of each model structure, so that the pool compiles each library once."""
    seen = {}
    for spec in specs:
        (test, design, rep, _), overrides, _ = spec
        key = crash.load(AIRCRAFT, test, design, rep if rep != "none" else "gas",
                         overrides).structure_key()
        seen.setdefault(key, spec)
    return list(seen.values())


def run(out_dir, progress: bool = True, jobs: int = 2, solver: str = SOLVER) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    # the bag validation (one process, 3 s) beside the crash runs' compile and pool
    bag_report = beside(bag_validation.run, out / "bag", progress=False)
    specs = [(*spec, solver) for spec in matrix_specs() + check_specs()]
    if solver == "native":       # first use of a structure: one compile each, side by side
        run_all(compile_one, _one_per_structure(specs), jobs, "compile", progress, str)
    # most expensive first (gas bags), for an even load on the pool
    specs.sort(key=lambda s: (s[0][2] != "gas", s[0][3] != ""))
    done = run_all(run_one, specs, jobs, "crash", progress,
                   lambda res: "test {} {} {} {}: ".format(*res["key"]) + ", ".join(
                       f"{role} {g:.1f} g" for role, g in res["summary"]["peaks_g"].items()))
    results = {res["key"]: res for res in done}
    _draw_figures(out, results, jobs)
    report = _report(results, bag_report(), calibration_rows(), time.perf_counter() - start,
                     solver)
    path = out / "report.md"
    path.write_text(report)
    return path


# ---------------------------------------------------------------------------------
def peak(results, test, design, rep, role):
    return results[_key(test, design, rep)]["summary"]["peaks_g"][role]


def _table(results, test, rep) -> list[str]:
    lines = [f"| Test {test}, {rep} | pilot | paper | dev | passenger | paper | dev | "
             "engine | paper | dev |", "|---|" + "---:|" * 9]
    for design in DESIGNS:
        r = "none" if design == "none" else rep
        cells = []
        for j, role in enumerate(ROLES):
            ours, ref = peak(results, test, design, r, role), PAPER[test][design][j]
            cells += [f"{ours:.1f} g", f"{ref} g", f"{100 * _dev(ours, ref):+.0f}%"]
        lines.append(f"| {design} | " + " | ".join(cells) + " |")
    return lines


def _filtered_table(results, test, rep):
    lines = [f"| Test {test}, {rep} | pilot raw / CFC180 / CFC60 | passenger | engine |",
             "|---|---:|---:|---:|"]
    for design in DESIGNS:
        s = results[_key(test, design, "none" if design == "none" else rep)]["summary"]
        cells = [f"{s['peaks_g'][r]:.1f} / {s['filtered_peaks_g']['CFC180'][r]:.1f} / "
                 f"{s['filtered_peaks_g']['CFC60'][r]:.1f}" for r in ROLES]
        lines.append(f"| {design} | " + " | ".join(cells) + " |")
    return lines


def _lag(results, a, b, rep, role="passenger"):
    """Time shift (s) of design b's history behind design a's (cross-correlation)."""
    ha, hb = results[_key(3, a, rep)]["hist"], results[_key(3, b, rep)]["hist"]
    dt = 1e-4
    t = np.arange(0, 0.2, dt)
    xa = np.interp(t, ha["t"], ha[f"{role}_accel_g"])
    xb = np.interp(t, hb["t"], hb[f"{role}_accel_g"])
    lags = np.arange(-int(0.06 / dt), int(0.06 / dt) + 1)
    score = [np.dot(xa[max(0, -k):len(t) - max(0, k)], xb[max(0, k):len(t) - max(0, -k)])
             for k in lags]
    return float(lags[int(np.argmax(score))] * dt)


def _oleo_settle_time(hist) -> float:
    """Last time the total oleo load exceeds SETTLE_FRACTION of its maximum (s)."""
    load = np.asarray(hist["oleo_force_total_N"])
    above = np.flatnonzero(np.abs(load) > SETTLE_FRACTION * np.max(load))
    return float(hist["t"][above[-1]]) if len(above) else float("nan")


def _calibration_section(rows) -> list[str]:
    """The calibration targets on this run of the study (workflows/calibration/fit.py rows)."""
    L = ["### Calibrated: the baseline aircraft on the paper's no-airbag evidence", "",
         "The [calibration] multipliers of models/eh101.toml were fitted by "
         "`studies/calibrate_eh101.py` (bounded least squares with forward sensitivities) "
         "on these twelve numbers, and on nothing with airbags (docs/models/eh101.md). "
         "A residual is the deviation in tolerances: met when |residual| <= 1.", "",
         "| target | ours | paper / target | tolerance | residual | met |",
         "|---|---:|---:|---:|---:|---|"]
    for r in rows:
        fitted = "" if r.fitted else f" (not fitted: {r.note})"
        value = "-" if r.value is None else f"{r.value:.4g}"
        L.append(f"| {r.name}{fitted} | {value} | {r.target:.4g} | {r.tolerance:.3g} | "
                 f"{r.residual:+.2f} | {'yes' if r.met else 'no'} |")
    peaks = [r for r in rows if r.name.endswith("_peak_g")]
    timeline = [r for r in rows if r.name.startswith("test3.")]
    L += ["", f"Six no-airbag peaks within 10%: **{sum(r.met for r in peaks)} of 6**; Test 3 "
              f"gear timeline: **{sum(r.met for r in timeline)} of {len(timeline)}** targets "
              "met.", ""]
    return L


def calibration_rows():
    """The twelve calibration targets on the shipped model (native runs of tests 1-3)."""
    problem = Problem(AIRCRAFT, (), {})
    first = problem.evaluate(np.zeros(0))
    exclude_cut_values(problem, first)
    return first.rows


def _cut_table(results) -> list[str]:
    """Which peaks are the signal's own extremum and which the last sample before the
    rebound cut, and how each moves with the cut (CrashRun.cut_dependence)."""
    shift = crash.CUT_SHIFT_S * 1e3
    L = ["### Peaks and the before-rebound cut", "",
         f"*interior*: the signal's own minimum; **cut**: the last sample before rebound of "
         f"a signal still deepening (then where it turns).  Peak with the cut moved by "
         f"-{shift:g} / +{shift:g} ms.", "",
         "| test | airbags | t_rebound | pilot | passenger | engine |", "|---|---|---:|---|---|---|"]
    for test in (1, 2):
        for design in DESIGNS:
            for rep in (("none",) if design == "none" else REPRESENTATIONS):
                s = results[_key(test, design, rep)]["summary"]
                cells = []
                for role in ROLES:
                    c = s["peak_cut"][role]
                    if c["on_cut"] is None:
                        cells.append("no rebound")
                        continue
                    kind = ("interior" if not c["on_cut"] else
                            f"**cut** (turns at {c['own_peak_g']:.0f} g, "
                            f"{1e3 * c['own_peak_t_s']:.0f} ms)" if c["own_peak_g"] is not None
                            else "**cut**")
                    cells.append(f"{s['peaks_g'][role]:.0f} g {kind}; {c['minus_shift_g']:.0f} / "
                                 f"{c['plus_shift_g']:.0f} g")
                reb = s["t_rebound_s"]
                label = design if design == "none" else f"{design} ({rep})"
                L.append(f"| {test} | {label} | {'-' if reb is None else f'{1e3 * reb:.1f} ms'} | "
                         + " | ".join(cells) + " |")
    return L + [""]


def _occupant_section(results) -> list[str]:
    """The occupants' injury criteria on the paper's rigid seats (crash.occupant_rules);
    stroking seats and the requirement crash: `crashdae study occupant`."""
    L = ["### Occupant injury criteria (rigid seats, as in the paper)", "",
         f"DRI (limit {DRI_LIMIT:g}) and lumbar load (limit {LUMBAR_LIMIT_N / 1e3:.2f} kN) of "
         "the seat-pan acceleration, pilot / passenger, over the run and, in brackets, up to "
         "rebound (docs/models/occupants.md). With stroking seats and at the 13 m/s "
         "requirement: `crashdae study occupant`.", "",
         "| test | airbags | DRI | lumbar load (kN) |", "|---|---|---|---|"]
    for key, res in sorted(results.items(), key=lambda kv: str(kv[0])):
        if key[3]:
            continue
        occ = res["summary"]["occupants"]
        dri = " / ".join(f"{occ[o]['dri']:.1f} ({occ[o]['dri_to_rebound']:.1f})" for o in occ)
        lumbar = " / ".join(f"{occ[o]['lumbar_load_N'] / 1e3:.2f} "
                            f"({occ[o]['lumbar_load_to_rebound_N'] / 1e3:.2f})" for o in occ)
        L.append(f"| {key[0]} | {key[1]} {key[2] if key[1] != 'none' else ''} | {dri} | {lumbar} |")
    return L + [""]


def _history_figure(test, rep) -> str:
    return f"test{test}_{rep}.png"


def _loads_figure(rep) -> str:
    return f"fig15_{rep}.png"


def _figures() -> list[tuple]:
    """The report's figures: (draw function, its arguments after ``out`` and ``results``)."""
    return ([(_plot_histories, (test, rep)) for rep in REPRESENTATIONS for test in (1, 2, 3)]
            + [(_plot_loads, (rep,)) for rep in REPRESENTATIONS])


#: the figures the forked processes of ``_draw_figures`` draw (set before they fork: the
#: runs' histories are not pickled to them)
_TO_DRAW: list = []


def _draw_figures(out, results, jobs: int) -> None:
    """The report's figures, independent of each other (0.5-0.8 s of matplotlib each, 8 of
    them), drawn side by side in ``jobs`` forked processes."""
    _TO_DRAW[:] = [(draw, (out, results, *args)) for draw, args in _figures()]
    try:
        run_all(_draw_one, range(len(_TO_DRAW)), jobs, "figures", False, str)
    finally:
        _TO_DRAW.clear()


def _draw_one(index: int) -> str:
    draw, args = _TO_DRAW[index]
    return draw(*args)


def _plot_histories(out, results, test, rep):
    fig, axes = plt.subplots(3, 1, figsize=(7, 9), sharex=True)
    for design in DESIGNS:
        h = results[_key(test, design, "none" if design == "none" else rep)]["hist"]
        for ax, role in zip(axes, ROLES):
            ax.plot(h["t"], h[f"{role}_accel_g"], lw=0.8, label=design)
    for ax, role, letter in zip(axes, ROLES, "abc"):
        ax.set(ylabel="vertical acceleration (g)", title=f"{letter}) {role}")
        ax.grid(alpha=0.3)
    axes[0].legend(ncol=4, fontsize=8)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"Test {test}, airbags as {rep} (cf. paper Fig {11 + test})")
    fig.tight_layout()
    name = _history_figure(test, rep)
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def _plot_loads(out, results, rep):
    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    for ax, design, letter in zip(axes, ("none", "design1", "design2"), "abc"):
        h = results[_key(3, design, "none" if design == "none" else rep)]["hist"]
        ax.plot(h["t"], h["oleo_force_total_N"] / 1e3, label="oleo (3 legs)")
        if design != "none":
            ax.plot(h["t"], h["cabin_airbag_force_N"] / 1e3, label="airbag near cabin centre")
        ax.set(ylabel="vertical load (kN)", title=f"{letter}) {design}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"Test 3: oleo and airbag loads, airbags as {rep} (cf. paper Fig 15)")
    fig.tight_layout()
    name = _loads_figure(rep)
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def _report(results, bag_report, calibration_rows, elapsed, solver=SOLVER) -> str:
    L = ["# crashdae paper study", "",
         "Generated by `crashdae study paper`. Calibrated: the baseline EH101 (structure, "
         "belly and gear multipliers) on the paper's results without airbags: the six "
         "no-airbag peaks of Tables 6-7 and the Test 3 gear timeline (docs/models/eh101.md). "
         "Everything with airbags is a prediction.", "",
         f"Wall time of the whole study: {elapsed:.0f} s; crash runs on the `{solver}` "
         "backend.", ""]
    bag_text = Path(bag_report).read_text().split("\n", 1)[1]
    bag_text = bag_text.replace("](", "](bag/")
    L += ["## Part 1: the bag model", bag_text, ""]

    L += ["## Part 2: crash matrix", ""] + _calibration_section(calibration_rows)
    for rep in REPRESENTATIONS:
        L += _tables_section(results, rep)
    L += _cut_table(results)
    L += ["### Test 3 (15 m/s, gear down): the paper's findings checked", ""]
    for rep in REPRESENTATIONS:
        L += _test3_section(results, rep)
    L += _occupant_section(results)
    L += _regularisation_section(results) + _effort_section(results)
    return "\n".join(L) + "\n"


def _tables_section(results, rep) -> list[str]:
    """Tables 6 and 7 with the airbags as ``rep``: peaks, deviations, filtered peaks, plots."""
    L = [f"### Tables 6 and 7, airbags as `{rep}`", ""]
    for test in (1, 2):
        L += _table(results, test, rep) + [""]
    airbag_devs = []
    for test in (1, 2):
        for design in DESIGNS[1:]:
            for j, role in enumerate(ROLES):
                airbag_devs.append(_dev(peak(results, test, design, rep, role), PAPER[test][design][j]))
    within = sum(abs(d) <= TABLE_TOL for d in airbag_devs)
    within25 = sum(abs(d) <= TABLE_TOL_TIGHT for d in airbag_devs)
    lowest = all(peak(results, test, "design2", rep, role) >= max(
        peak(results, test, d, rep, role) for d in ("design1", "design3"))
        for test in (1, 2) for role in ROLES)
    L += [f"Predictions (no number was changed after seeing them), airbags as `{rep}`:", "",
          f"- Airbag peaks (18 of Tables 6-7) within {TABLE_TOL:.0%} of the paper: "
          f"**{within} of {len(airbag_devs)}**, within {TABLE_TOL_TIGHT:.0%}: "
          f"**{within25} of {len(airbag_devs)}**; mean |deviation| "
          f"{100 * np.mean(np.abs(airbag_devs)):.0f}%, max "
          f"{100 * max(abs(d) for d in airbag_devs):.0f}%.",
          f"- Design 2 gives the lowest peak at every point in tests 1 and 2 (paper): "
          f"**{'yes' if lowest else 'no'}**.", ""]
    L += [f"Peaks are unfiltered; beside them SAE J211 CFC 180 and CFC 60 (`{rep}`):", ""]
    for test in (1, 2, 3):
        L += _filtered_table(results, test, rep) + [""]
    for test in (1, 2, 3):
        L += [f"![Test {test} {rep}]({_history_figure(test, rep)})", ""]
    return L


def _test3_section(results, rep) -> list[str]:
    """Test 3's findings (paper section on gear down) with the airbags as ``rep``."""
    L = []
    red_up = np.mean([1 - peak(results, 2, d, rep, r) / peak(results, 2, "none", "none", r)
                      for d in DESIGNS[1:] for r in ROLES])
    red_down = np.mean([1 - peak(results, 3, d, rep, r) / peak(results, 3, "none", "none", r)
                        for d in DESIGNS[1:] for r in ROLES])
    lag21 = _lag(results, "design1", "design2", rep)
    lag23 = _lag(results, "design3", "design2", rep)
    lag_ok = all(abs(lag - LAG_TARGET_S) <= LAG_TOL_S for lag in (lag21, lag23))
    oleo_none = results[_key(3, "none", "none")]["summary"]["oleo_peak_N"]
    oleo = {d: results[_key(3, d, rep)]["summary"]["oleo_peak_N"] for d in DESIGNS[1:]}
    settle = {d: _oleo_settle_time(results[_key(3, d, "none" if d == "none" else rep)]["hist"])
              for d in DESIGNS}
    oleo_ok = (all(v < oleo_none for v in oleo.values())
               and all(settle[d] < settle["none"] for d in DESIGNS[1:]))
    tp = {d: results[_key(3, d, "none" if d == "none" else rep)]["summary"]["t_peak_s"]["passenger"]
          for d in DESIGNS}
    L += [f"Predictions, airbags as `{rep}`:", "",
          f"1. Mean peak reduction by the airbags (3 designs x 3 points): gear up (test 2) "
          f"{100 * red_up:.0f}%, gear down (test 3) {100 * red_down:.0f}%. Paper: airbags "
          f"reduce peaks far less with the gear down: **{'yes' if red_down < red_up else 'no'}**.",
          f"2. Design 2's passenger history lags design 1's by {1e3 * lag21:.0f} ms and design "
          f"3's by {1e3 * lag23:.0f} ms (cross-correlation). Paper: about 30 ms (read "
          f"+-{1e3 * LAG_TOL_S:.0f} ms): **{'yes' if lag_ok else 'no'}**. Passenger peak "
          f"times: " + ", ".join(f"{d} {1e3 * v:.0f} ms" for d, v in tp.items()) + ".",
          f"3. Oleo peak load (3 legs): without airbags {oleo_none / 1e3:.0f} kN; with "
          + ", ".join(f"{d} {v / 1e3:.0f} kN" for d, v in oleo.items())
          + ". The load is last above 5% of its maximum at: "
          + ", ".join(f"{d} {1e3 * v:.0f} ms" for d, v in settle.items())
          + f". Paper: lower with airbags, and down to zero earlier (0.12 s against 0.15 s): "
            f"**{'yes' if oleo_ok else 'no'}**.", ""]
    L += [f"![Fig 15 {rep}]({_loads_figure(rep)})", ""]
    return L


def _regularisation_section(results) -> list[str]:
    """Every regularisation variant against its base case."""
    L = ["### Regularisation and output-grid independence", "",
          "Every regularisation scale (contact smoothing, plastic and failure relaxation times, "
          "vent cut-off) multiplied by 0.5 and 2; and a 4x finer output grid:", "",
          "| case | variant | pilot | passenger | engine | max change |", "|---|---|---:|---:|---:|---:|"]
    for key, res in sorted(results.items(), key=lambda kv: str(kv[0])):
        if not key[3]:
            continue
        base = results[_key(*key[:3])]["summary"]["peaks_g"]
        pk = res["summary"]["peaks_g"]
        change = max(abs(pk[r] / base[r] - 1) for r in ROLES)
        L.append(f"| test {key[0]} {key[1]} {key[2]} | {key[3]} | " +
                 " | ".join(f"{pk[r]:.2f} g ({base[r]:.2f})" for r in ROLES) + f" | {100 * change:.2f}% |")
    return L


def _effort_section(results) -> list[str]:
    """Energy drift and solver effort per run."""
    L = ["", "### Energy audit and solver effort per run", "",
          "| run | energy drift / KE0 | steps | residual evals | Jacobian evals | solver wall (s) | run total (s) |",
          "|---|---:|---:|---:|---:|---:|---:|"]
    for key, res in sorted(results.items(), key=lambda kv: str(kv[0])):
        s = res["summary"]
        sv = s["solver"]
        L.append(f"| test {key[0]} {key[1]} {key[2]} {key[3]} | {s['energy']['max_drift_rel']:.1e} | "
                 f"{sv['steps']} | {sv['residual_evals']} | {sv['jacobian_evals']} | {sv['wall_s']:.2f} | "
                 f"{res['total_s']:.2f} |")
    return L

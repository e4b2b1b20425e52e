"""The calibration study: the baseline aircraft fitted on the paper's no-airbag
evidence (``crashdae study calibration``, ``studies/calibrate_eh101.py``).

1. evaluate the start (``START``); peaks that lie on the before-rebound cut there
   are left out of the objective (``calibration/fit.exclude_cut_values``);
2. screen ``n_screen`` scrambled-Sobol points of the log box with plain runs (the
   objective has kinks where a peak switches extrema), seed fixed;
3. bounded least squares from the best point, Jacobian from the forward
   sensitivities (``calibration/fit.fit``);
4. singular values of the scaled Jacobian at the optimum; the parameter of the
   weakest undetermined direction is fixed at its start value and the fit
   repeated, until every direction is determined;
5. DIR/report.md and DIR/fit.json; with ``write`` the multipliers go into the
   [calibration] section of the aircraft file.
"""
from __future__ import annotations

from tqdm import tqdm
import json
import re
import time
from pathlib import Path

import numpy as np

from crashdae.core.files import MODELS_DIR
from crashdae.workflows.calibration.fit import IDENTIFIABLE_SIGMA, Problem, exclude_cut_values, fit, identifiability
from crashdae.cases.eh101.calibration_ranges import BY_KEY, PARAMETERS
from crashdae.core.files import atomic_write_text
from crashdae.core.result import SolverError

AIRCRAFT = str(MODELS_DIR / "eh101.toml")
#: the start: the earlier Test 1-only calibration (Nelder-Mead on the Test 1 peaks),
#: the multipliers added for this calibration at 1.  That calibration's global
#: belly_force_scale (1.07025) stays in the file as the base of the regional ones.
START = {"calibration.pilot_seat_stiffness_scale": 0.889726,
         "calibration.engine_mount_stiffness_scale": 0.0329082,
         "calibration.structural_damping_ratio": 0.0872884}
SEED = 20261216


def start_values() -> dict[str, float]:
    return {p.key: START.get(p.key, 1.0) for p in PARAMETERS}


def screen(problem: Problem, n: int, seed: int = SEED):
    """Scrambled-Sobol points of the log box, plain runs: [(cost, x)], best first, and
    the number of points whose runs failed."""
    from scipy.stats import qmc
    lo, hi = problem.bounds()
    pts = qmc.scale(qmc.Sobol(len(lo), scramble=True, seed=seed).random(n), lo, hi)
    found, failed = [], 0
    for x in tqdm(pts, desc="screen", unit="point", leave=False):
        try:
            found.append((problem.evaluate(x).cost, x))
        except (SolverError, RuntimeError, ValueError):
            failed += 1
    found.sort(key=lambda c: c[0])
    return found, failed


def run(out_dir, n_screen: int = 256, max_nfev: int = 40, write: bool = False,
        aircraft_file: str = AIRCRAFT, max_rounds: int = 12, n_starts: int = 3) -> Path:
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    start = start_values()
    problem = Problem(aircraft_file, tuple(start), start)
    first = problem.evaluate(problem.x0())
    excluded = exclude_cut_values(problem, first)
    print(f"start: cost {first.cost:.3f}; not fitted (on the cut): {', '.join(excluded) or '-'}")
    seeds, screened, failed = [problem.x0()], [], 0
    if n_screen:
        screened, failed = screen(problem, n_screen)
        seeds = [x for _, x in screened[:n_starts]]
        print(f"screen: {len(screened)} points ({failed} failed), best cost "
              f"{screened[0][0]:.3f}" if screened else "screen: no point solved")
    # multi-start: a local fit from each of the best screened points, the best kept
    starts = []
    for x in seeds or [problem.x0()]:
        sub = Problem(aircraft_file, problem.keys, start, excluded=set(excluded))
        starts.append((sub, fit(sub, x0=x, max_nfev=max_nfev)))
        print(f"start {len(starts)}: cost {starts[-1][1].start.cost:.3f} -> "
              f"{starts[-1][1].end.cost:.3f}")
    best = min(starts, key=lambda sr: sr[1].end.cost)[1]
    x_seed = best.end.x
    rounds, fixed = [], []
    keys = list(problem.keys)
    x_full = dict(zip(keys, x_seed))
    while True:
        sub = Problem(aircraft_file, tuple(k for k in keys if k not in fixed),
                      {**start, **{k: float(np.exp(v)) for k, v in x_full.items()
                                   if k not in fixed}}, excluded=set(excluded))
        result = fit(sub, max_nfev=max_nfev, reuse=None if fixed else best.end)
        ident = identifiability(result.end, sub.keys)
        rounds.append((sub, result, ident))
        x_full.update(dict(zip(sub.keys, result.end.x)))
        print(f"fit: cost {result.start.cost:.3f} -> {result.end.cost:.3f} "
              f"({result.iterations} evaluations, {result.seconds:.0f} s); "
              f"undetermined: {', '.join(ident.undetermined) or '-'}")
        if not ident.undetermined or len(rounds) >= max_rounds:
            break
        fixed.append(ident.undetermined[-1])       # one at a time, the weakest first
        x_full[fixed[-1]] = float(np.log(start[fixed[-1]]))
    sub, result, ident = rounds[-1]
    calibrated = sub.values(result.end.x)
    summary = _summary(first, screened, failed, rounds, fixed, calibrated,
                       time.perf_counter() - t0, n_screen)
    summary["starts"] = [{"start_cost": r.start.cost, "end_cost": r.end.cost,
                          "evaluations": r.iterations, "seconds": r.seconds}
                         for _, r in starts]
    atomic_write_text(out / "fit.json", json.dumps(summary, indent=2) + "\n")
    atomic_write_text(out / "report.md", "\n".join(report_lines(summary)) + "\n")
    if write:
        write_calibration(aircraft_file, calibrated)
        print(f"wrote the [calibration] section of {aircraft_file}")
    return out / "report.md"


def _rows(ev) -> list[dict]:
    return [{"name": r.name, "value": r.value, "target": r.target, "tolerance": r.tolerance,
             "residual": r.residual, "met": r.met, "fitted": r.fitted, "note": r.note}
            for r in ev.rows]


def _summary(first, screened, failed, rounds, fixed, calibrated, seconds, n_screen) -> dict:
    sub, result, ident = rounds[-1]
    return {
        "parameters": {k: {"start": first_value, "calibrated": calibrated[k],
                           "low": BY_KEY[k].low, "high": BY_KEY[k].high,
                           "fixed": k in fixed,
                           "at_bound": bool(np.isclose(calibrated[k], BY_KEY[k].low, rtol=1e-3)
                                            or np.isclose(calibrated[k], BY_KEY[k].high, rtol=1e-3))}
                       for k, first_value in start_values().items()},
        "start": {"cost": first.cost, "rows": _rows(first)},
        "screen": {"points": n_screen, "solved": len(screened), "failed": failed,
                   "best_cost": screened[0][0] if screened else None},
        "rounds": [{"free": list(s.keys), "start_cost": r.start.cost, "end_cost": r.end.cost,
                    "evaluations": r.iterations, "sensitivity_runs": s.sensitivity_runs,
                    "plain_evaluations": s.evaluations, "seconds": r.seconds,
                    "message": r.message,
                    "singular_values": [float(v) for v in i.singular_values],
                    "undetermined": i.undetermined} for s, r, i in rounds],
        "identifiability": {"threshold": IDENTIFIABLE_SIGMA, "keys": list(ident.keys),
                            "singular_values": [float(v) for v in ident.singular_values],
                            "vectors": [[float(c) for c in v] for v in ident.vectors],
                            "table": ident.lines()},
        "fixed": fixed,
        "end": {"cost": result.end.cost, "rows": _rows(result.end)},
        "determined_by": _determined_by(result.end, sub.keys),
        "seconds": seconds,
    }


def _determined_by(ev, keys, share: float = 0.3) -> dict[str, list[str]]:
    """Per free parameter, the fitted targets that move most with it (|dr/dlog m| at
    least ``share`` of its largest): what it is calibrated on."""
    J = np.abs(ev.jacobian)
    names = [r.name for r in ev.rows]
    out = {}
    for j, k in enumerate(keys):
        col = np.where(ev.fitted, J[:, j], 0.0)
        top = np.flatnonzero(col >= share * col.max()) if col.max() > 0 else []
        out[k] = [names[i] for i in sorted(top, key=lambda i: -col[i])]
    return out


def report_lines(s: dict) -> list[str]:
    end = {r["name"]: r for r in s["end"]["rows"]}
    lines = ["# Calibration of the baseline aircraft (no-airbag evidence)", "",
             "Generated by `studies/calibrate_eh101.py`; targets in "
             "`crashdae/workflows/calibration/targets.py`, parameters in "
             "`crashdae/cases/eh101/calibration_ranges.py`.", "",
             "## Targets: start and calibrated", "",
             "| target | start | calibrated | paper / target | tolerance | residual | met | fitted |",
             "|---|---:|---:|---:|---:|---:|---|---|"]
    for r0 in s["start"]["rows"]:
        r = end[r0["name"]]
        fmt = lambda v: "-" if v is None else f"{v:.4g}"
        lines.append(f"| {r['name']} | {fmt(r0['value'])} | {fmt(r['value'])} | {r['target']:.4g} | "
                     f"{r['tolerance']:.3g} | {r['residual']:+.2f} | {'yes' if r['met'] else 'no'} | "
                     f"{'yes' if r['fitted'] else 'no: ' + r['note']} |")
    n_met = sum(r["met"] for r in s["end"]["rows"])
    lines += ["", f"Met: {n_met} of {len(s['end']['rows'])} (|residual| <= 1, residual in "
                  "tolerances).", "", "## Parameters", "",
              "| multiplier | start | calibrated | range | note | calibrated on (largest "
              "dr/dlog m) |", "|---|---:|---:|---|---|---|"]
    for k, p in s["parameters"].items():
        note = ("fixed: not determined by the targets" if p["fixed"] else
                "at a bound" if p["at_bound"] else "")
        on = ", ".join(s["determined_by"].get(k, [])) or "-"
        lines.append(f"| {k.split('.')[-1]} | {p['start']:.6g} | {p['calibrated']:.6g} | "
                     f"{p['low']:g}-{p['high']:g} | {note} | {on} |")
    lines += ["", "## Identifiability at the optimum", "",
              f"Singular values of the Jacobian of the fitted residuals (in tolerances) "
              f"with respect to log(multiplier); below {s['identifiability']['threshold']} a "
              "direction is not determined.", ""] + s["identifiability"]["table"]
    lines += ["", "## Fit", "",
              f"* start cost {s['start']['cost']:.4g}; screen: {s['screen']['points']} Sobol "
              f"points, {s['screen']['solved']} solved, {s['screen']['failed']} failed, best "
              f"cost {s['screen']['best_cost'] if s['screen']['best_cost'] is None else round(s['screen']['best_cost'], 4)}"]
    for i, r in enumerate(s.get("starts", [])):
        lines.append(f"* local fit from screened point {i + 1}: cost {r['start_cost']:.4g} -> "
                     f"{r['end_cost']:.4g}, {r['evaluations']} evaluations, {r['seconds']:.0f} s")
    for i, r in enumerate(s["rounds"]):
        lines.append(f"* round {i + 1}: {len(r['free'])} free, cost {r['start_cost']:.4g} -> "
                     f"{r['end_cost']:.4g}, {r['evaluations']} evaluations "
                     f"({r['plain_evaluations']} runs of the three tests, "
                     f"{r['sensitivity_runs']} with sensitivities), {r['seconds']:.0f} s; "
                     f"{r['message']}; undetermined: {', '.join(r['undetermined']) or '-'}")
    lines.append(f"* total {s['seconds']:.0f} s")
    return lines


def write_calibration(path, values: dict[str, float]) -> None:
    """Set ``values`` in the [calibration] section of the aircraft file (existing lines
    rewritten in place, new keys appended), keeping every other line; atomic."""
    text = Path(path).read_text()
    m = re.search(r"^\[calibration\][^\n]*\n(.*?)(?=^\[)", text, flags=re.S | re.M)
    if m is None:
        raise ValueError(f"{path}: no [calibration] section")
    header = ("[calibration]                   # calibrated on the paper's no-airbag evidence: "
              "studies/calibrate_eh101.py (docs/models/eh101.md)\n")
    todo = {k.split(".", 1)[1]: v for k, v in values.items()}
    lines = []
    for line in m.group(1).splitlines():
        key = line.split("=", 1)[0].strip()
        if "=" in line and key in todo:
            line = f"{key} = {todo.pop(key):.6g}"
        if line.strip():
            lines.append(line)
    lines += [f"{k} = {v:.6g}" for k, v in todo.items()]
    body = "\n".join(lines) + "\n\n"
    atomic_write_text(path, text[:m.start()] + header + body + text[m.end():])

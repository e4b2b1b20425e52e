"""The landing-bag study (issue 20): which vent keeps a bag off the floor without
throwing the load back, what that does for the crew, and what inflating the bags takes.

1. Vent maps: an orifice vent of area A behind a burst membrane of pressure p_b, for one
   bag of each design under the paper's 1000 kg impactor at 10 m/s, and for design 2
   under one bag's share of the EH101 (14,600 kg / 14 bags) at test 2's 15 m/s: peak
   deceleration, stroke used, bottomed or not, kinetic energy given back on rebound;
   the cells that neither bottom nor give back more than 10%, their lowest peak,
   beside the paper's constant-rate vent.
2. The EH101 with the best vent of the share map, without and with an anti-bottoming
   bag, stroking seats: tests 1-3 and the 13 m/s requirement crashes, each occupant's
   DRI, lumbar load and seat stroke left, the paper's claim per case.
3. Inflation: the gas a generator must deliver to bring each design from folded to its
   4 kPa at contact, at two burn times, with the fire time and the height above ground.

Writes report.md with contour plots; runs go to a process pool.  Every number here is a
prediction; the assumed values (grids, inner bag, generator) are fixed below, before
any run.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from crashdae import bag, crash  # noqa: E402
from crashdae.app.study.occupant import SCENARIOS, acceptable  # noqa: E402
from crashdae.app.study.pool import run_all  # noqa: E402
from crashdae.core.files import MODELS_DIR  # noqa: E402

DESIGNS = ("design1", "design2", "design3")
AREAS_M2 = (0.005, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.08)
BURSTS_PA = (0.0, 5e3, 10e3, 20e3, 40e3)
#: what a vent may give back: the issue's 10% of the impact energy
RETURN_LIMIT = 0.10
#: one bag's share of the EH101 (the paper's 14 bags carry its 14,600 kg) at test 2's speed
SHARE = {"mass_kg": 14600.0 / 14, "velocity_mps": 15.0}
PAPER_IMPACT = {"mass_kg": 1000.0, "velocity_mps": 10.0}
#: the assumed anti-bottoming bag of design 2 (1.2 m x 1.5 m): 1.0 m wide, 0.5 m high,
#: sealed at 30 kPa, 10x stiffer fabric (docs/theory.md)
INNER = {"semi_axis_x_m": 0.5, "semi_axis_y_m": 0.25, "p0_gauge_Pa": 30e3, "stretch_m2_per_N": 2e-7}
#: the assumed generator: gas at 500 K (air's gamma and gas constant), a constant mass
#: flow over the burn, contact SETTLE_S after it ends
GENERATOR_T_K = 500.0
BURN_TIMES_S = (0.1, 0.3)
SETTLE_S = 0.02
SINK_SPEEDS_MPS = (11.0, 13.0, 15.0)       # tests 1, the requirement, tests 2-3
BAGS_ON_EH101 = 14


# -- 1. vent maps ---------------------------------------------------------------------
def _orifice(area, burst, impact) -> list[str]:
    return ["bag.vent.model='orifice'", "bag.vent.rate_Pa_per_s=0", f"bag.vent.area_m2={area}",
            f"bag.vent.burst_gauge_Pa={burst}", "simulation.stop_at_max_compression=false",
            "simulation.t_end_s=0.6", f"impactor.mass_kg={impact['mass_kg']}",
            f"impactor.velocity_mps={impact['velocity_mps']}"]


def bag_cell(spec) -> dict:
    """One bag run of a map: (map, design, area, burst); area None = the paper's vent."""
    name, design, area, burst = spec
    impact = SHARE if name == "share" else PAPER_IMPACT
    source = MODELS_DIR / "airbags" / f"{design}.toml"
    overrides = (_orifice(area, burst, impact) if area is not None else
                 ["simulation.stop_at_max_compression=false", "simulation.t_end_s=0.6",
                  f"impactor.mass_kg={impact['mass_kg']}", f"impactor.velocity_mps={impact['velocity_mps']}"])
    run = bag.simulate(bag.load_case(source, overrides), solver="native")
    s, r = run.summary(), run.result
    height = 2 * run.case.values_by_key["bag.semi_axis_y_m"]
    rebound = min(float(np.min(r["velocity_mps"])), 0.0)       # fastest upward speed
    return {"key": spec, "peak_g": s["peak_deceleration_g"], "stroke": s["max_displacement_m"] / height,
            "bottomed": s["bottomed"]["t_s"] is not None,
            "returned": (rebound / impact["velocity_mps"]) ** 2, "end": s["end_reason"]}


def map_specs(quick: bool) -> list[tuple]:
    areas, bursts = ((0.01, 0.05), (0.0, 20e3)) if quick else (AREAS_M2, BURSTS_PA)
    designs = DESIGNS[:1] if quick else DESIGNS
    maps = [("paper", d) for d in designs] + ([] if quick else [("share", "design2")])
    return [(name, d, a, b) for name, d in maps for a in areas for b in bursts] + \
           [(name, d, None, None) for name, d in maps]


def best_cell(cells: list[dict]) -> dict | None:
    """The lowest peak among the cells that neither bottom nor give back > RETURN_LIMIT."""
    ok = [c for c in cells if not c["bottomed"] and c["returned"] <= RETURN_LIMIT]
    return min(ok, key=lambda c: c["peak_g"]) if ok else None


# -- 2. the EH101 with the best vent ----------------------------------------------------
def crash_cell(spec) -> dict:
    """(scenario, inner bag or not, area, burst): design 2 with that orifice vent on every
    bag, stroking seats."""
    scenario, inner, area, burst, t_end = spec
    overrides = [f"airbag.{o}" for o in _orifice(area, burst, PAPER_IMPACT)[:4]]
    if inner:
        overrides += [f"airbag.bag.anti_bottoming.{k}={v}" for k, v in INNER.items()]
    if t_end:
        overrides.append(f"scenario.t_end_s={t_end}")
    case = crash.load(str(MODELS_DIR / "eh101.toml"), SCENARIOS[scenario], "design2", "gas",
                      overrides=overrides, seats="stroking")
    run = crash.simulate(case, solver="native")
    s = run.summary()
    return {"key": spec, "occupants": s["occupants"], "acceptable": acceptable(s),
            "airbags_bottomed": sum(v["bottomed_t_s"] is not None for v in s.get("airbags", {}).values()),
            "still_changing": s["still_changing_at_end"], "energy_drift": s["energy"]["max_drift_rel"]}


# -- 3. inflation -----------------------------------------------------------------------
def needed_gas_estimate(design: str, T_gas: float) -> float:
    """Closed-form gas mass (kg) to go from folded (1% of the volume at ambient) to the
    design pressure: m c_p T_g = P V / (gamma - 1) - U_pack + p_a (V - V_pack), fabric
    stretch and heat loss left out (the check of the simulated mass)."""
    v = bag.load_case(MODELS_DIR / "airbags" / f"{design}.toml").values_by_key
    gamma, R, p_a = v["bag.gamma"], v["bag.gas_constant_J_per_kgK"], v["environment.p_atm_Pa"]
    X, Y, p0, S = (v[k] for k in ("bag.semi_axis_x_m", "bag.semi_axis_y_m", "bag.p0_gauge_Pa",
                                  "bag.stretch_m2_per_N"))
    V = 4 / 3 * np.pi * X**2 * Y * (1 + S * p0)
    V_pack = 0.01 * 4 / 3 * np.pi * X**2 * Y
    work = (p_a + p0) * V / (gamma - 1) - p_a * V_pack / (gamma - 1) + p_a * (V - V_pack)
    return work / (gamma / (gamma - 1) * R * T_gas)


def inflation_row(spec) -> dict:
    """(design, burn time): the generator mass that gives the design pressure at contact
    (Brent on the simulated gauge at contact, 1 Pa), its mass flow and fire time."""
    from scipy.optimize import brentq     # scipy.optimize: 0.8 s to import, only here
    design, burn = spec
    source = MODELS_DIR / "airbags" / f"{design}.toml"
    p0 = bag.load_case(source).values_by_key["bag.p0_gauge_Pa"]
    fire = burn + SETTLE_S

    def gauge_at_contact(mass):
        flow = mass / burn
        case = bag.load_case(source, [
            "bag.vent.model='orifice'", "bag.vent.rate_Pa_per_s=0", "bag.inflator.kind='generator'",
            f"bag.inflator.fire_before_contact_s={fire}", f"bag.inflator.gas_temperature_K={GENERATOR_T_K}",
            f"bag.inflator.time_s=[{burn / 2}, {burn}, {burn * 1.001}]",
            f"bag.inflator.mass_flow_kg_per_s=[{flow}, {flow}, 0.0]", f"simulation.t_end_s={fire + 1e-3}"])
        return bag.simulate(case, solver="native").summary()["inflation"]
    estimate = needed_gas_estimate(design, GENERATOR_T_K)
    mass = brentq(lambda m: gauge_at_contact(m)["gauge_at_contact_Pa"] - p0, 0.8 * estimate,
                  1.5 * estimate, xtol=1e-6 * estimate, rtol=1e-9)
    state = gauge_at_contact(mass)
    return {"key": spec, "mass_kg": mass, "estimate_kg": estimate, "mass_flow_kg_per_s": mass / burn,
            "fire_s": fire, "gauge_Pa": state["gauge_at_contact_Pa"], "T_K": state["gas_temperature_at_contact_K"],
            "fill": state["fill_fraction_at_contact"]}


# -- the study --------------------------------------------------------------------------
def run(out_dir, quick: bool = False, progress: bool = True, jobs: int = 2) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    cells = run_all(bag_cell, map_specs(quick), jobs, "vent maps", progress,
                    lambda c: f"{c['key'][1]} {c['peak_g']:.1f} g")
    maps = _by_map(cells)
    best = best_cell(maps.get(("share", "design2"), maps[next(iter(maps))])["grid"])
    crash_specs = [] if best is None else [
        (sc, inner, best["key"][2], best["key"][3], 0.05 if quick else None)
        for sc in (("test 1",) if quick else SCENARIOS) for inner in ((False,) if quick else (False, True))]
    crashes = run_all(crash_cell, crash_specs, jobs, "EH101", progress,
                      lambda c: f"{c['key'][0]} {'yes' if c['acceptable'] else 'no'}")
    inflation = run_all(inflation_row, [(d, b) for d in (DESIGNS[:1] if quick else DESIGNS)
                                        for b in (BURN_TIMES_S[:1] if quick else BURN_TIMES_S)],
                        jobs, "inflation", progress, lambda r: f"{r['key'][0]} {r['mass_kg']:.2f} kg")
    figures = [_plot_map(out, key, m) for key, m in maps.items()]
    (out / "results.json").write_text(json.dumps(
        {"maps": [{"key": list(c["key"]), **{k: v for k, v in c.items() if k != "key"}} for c in cells],
         "crashes": [{"key": list(c["key"]), **{k: v for k, v in c.items() if k != "key"}} for c in crashes],
         "inflation": [{"key": list(r["key"]), **{k: v for k, v in r.items() if k != "key"}} for r in inflation]},
        indent=1) + "\n")
    path = out / "report.md"
    path.write_text(report(maps, best, crashes, inflation, figures, quick,
                           time.perf_counter() - start))
    return path


def _by_map(cells) -> dict:
    """(map, design) -> {"grid": cells, "paper": the constant-rate cell}."""
    out = {}
    for c in cells:
        m = out.setdefault(c["key"][:2], {"grid": [], "paper": None})
        if c["key"][2] is None:
            m["paper"] = c
        else:
            m["grid"].append(c)
    return out


def _plot_map(out: Path, key, m) -> str:
    """Peak deceleration over vent area x burst pressure; bottomed cells crossed, the
    10%-returned boundary drawn, the best cell ringed."""
    grid = m["grid"]
    areas = sorted({c["key"][2] for c in grid})
    bursts = sorted({c["key"][3] for c in grid})
    cell = {(c["key"][2], c["key"][3]): c for c in grid}
    A, B = np.meshgrid(areas, np.array(bursts) / 1e3, indexing="ij")
    read = lambda f: np.array([[f(cell[(a, b)]) for b in bursts] for a in areas])
    peak, returned = read(lambda c: c["peak_g"]), read(lambda c: c["returned"])
    bottomed = read(lambda c: c["bottomed"])
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    filled = ax.contourf(A, B, peak, levels=12, cmap="viridis")
    fig.colorbar(filled, ax=ax, label="peak deceleration (g)")
    if len(areas) > 1 and len(bursts) > 1 and returned.min() < RETURN_LIMIT < returned.max():
        ax.contour(A, B, returned, levels=[RETURN_LIMIT], colors="w", linestyles="--")
    ax.plot(A[bottomed], B[bottomed], "rx", label="bottomed")
    best = best_cell(grid)
    if best:
        ax.plot(best["key"][2], best["key"][3] / 1e3, "o", mfc="none", mec="w", ms=14,
                label=f"best: {best['peak_g']:.1f} g")
    ax.set_xlabel("vent area (m^2)")
    ax.set_ylabel("burst pressure (kPa gauge)")
    ax.set_title(f"{key[1]}, {'EH101 share, 1043 kg at 15 m/s' if key[0] == 'share' else '1000 kg at 10 m/s'}"
                 f"\n(dashed: {RETURN_LIMIT:.0%} of the impact energy given back)")
    ax.legend(loc="upper right", fontsize=8)
    name = f"vent_map_{key[0]}_{key[1]}.png"
    fig.tight_layout()
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


# -- the report -------------------------------------------------------------------------
def _map_section(key, m) -> list[str]:
    best, paper = best_cell(m["grid"]), m["paper"]
    what = "one bag's share of the EH101, 1043 kg at 15 m/s" if key[0] == "share" else "1000 kg at 10 m/s"
    row = lambda label, c: (f"| {label} | {c['peak_g']:.2f} | {c['stroke']:.1%} | "
                            f"{'yes' if c['bottomed'] else 'no'} | {c['returned']:.1%} |")
    L = [f"### {key[1]}, {what}", "",
         "| vent | peak deceleration (g) | stroke used (of 2Y) | bottomed | kinetic energy given back |",
         "|---|---:|---:|---|---:|", row("paper's constant-rate vent", paper)]
    if best:
        L.append(row(f"best orifice: {best['key'][2]:g} m^2, burst {best['key'][3] / 1e3:g} kPa", best))
    ok = sum(not c["bottomed"] and c["returned"] <= RETURN_LIMIT for c in m["grid"])
    L += ["", f"{ok} of {len(m['grid'])} cells neither bottom nor give back more than "
              f"{RETURN_LIMIT:.0%}" + ("." if best else ": no vent of the grid does both."), "",
          "| area (m^2) \\ burst (kPa) | " + " | ".join(f"{b / 1e3:g}" for b in sorted({c['key'][3] for c in m['grid']})) + " |",
          "|---|" + "---:|" * len({c['key'][3] for c in m['grid']})]
    for a in sorted({c["key"][2] for c in m["grid"]}):
        cells = sorted((c for c in m["grid"] if c["key"][2] == a), key=lambda c: c["key"][3])
        L.append(f"| {a:g} | " + " | ".join(
            f"{c['peak_g']:.1f} g" + (" B" if c["bottomed"] else f", {c['returned']:.0%}") for c in cells) + " |")
    return L + ["", "(each cell: peak deceleration, then B = bottomed or the share of the impact "
                    "energy given back)", ""]


def _crash_section(best, crashes) -> list[str]:
    if not crashes:
        return ["## 2. The EH101 with the best vent", "",
                "No vent of the map neither bottoms nor gives back more than 10% (or --quick): "
                "no crash run.", ""]
    L = ["## 2. The EH101 with the best vent", "",
         f"Design 2 on every bag with the share map's best orifice ({best['key'][2]:g} m^2, burst "
         f"{best['key'][3] / 1e3:g} kPa), stroking seats, without and with the anti-bottoming bag "
         f"({INNER['semi_axis_x_m'] * 2:g} m wide, {INNER['semi_axis_y_m'] * 2:g} m high, "
         f"{INNER['p0_gauge_Pa'] / 1e3:g} kPa, S_i {INNER['stretch_m2_per_N']:g} m^2/N; assumed). "
         "Limits: DRI 18, lumbar 6.67 kN, seat-pan 25 g; stroke left in m.", "",
         "| scenario | inner bag | pilot DRI / lumbar kN / seat-pan g / stroke left | passenger | "
         "bag parts bottomed | paper's claim (all within limits) | beyond a limit | still changing at the end |",
         "|---|---|---|---|---:|---|---|---|"]
    occ = lambda o: (f"{o['dri']:.2f} / {o['lumbar_load_N'] / 1e3:.2f} / {o['peak_g']:.1f} / "
                     + ("BOTTOMED" if o["bottomed"] else f"{o['stroke_margin_m']:.3f}"))
    beyond = lambda occs: ", ".join(f"{name} {k}" for name, o in occs.items()
                                    for k, ok in o["passes"].items() if not ok) or "-"
    for c in sorted(crashes, key=lambda c: (list(SCENARIOS).index(c["key"][0]), c["key"][1])):
        o = c["occupants"]
        L.append(f"| {c['key'][0]} | {'yes' if c['key'][1] else 'no'} | {occ(o['pilot'])} | "
                 f"{occ(o['passenger'])} | {c['airbags_bottomed']} | **{'yes' if c['acceptable'] else 'no'}** | "
                 f"{beyond(o)} | {', '.join(c['still_changing']) or '-'} |")
    return L + [""]


def _inflation_section(rows) -> list[str]:
    L = ["## 3. Inflation", "",
         f"A generator of gas at {GENERATOR_T_K:g} K (air's gamma and gas constant; assumed) at a constant "
         f"mass flow over the burn time, contact {SETTLE_S * 1e3:g} ms after it ends; the folded bag "
         "holds 1% of its volume of air.  The mass is found by Brent on the simulated gauge pressure "
         "at contact (sealed bag, 4 kPa target); the estimate is the closed-form energy balance "
         "(no fabric stretch).  Heights: the fire time at a constant sink speed.", "",
         "| design | burn (s) | gas per bag (kg) | estimate (kg) | mass flow (kg/s) | gas for 14 bags (kg) | "
         "fire before contact (s) | height at 11 / 13 / 15 m/s (m) | at contact: gauge, T, full |",
         "|---|---:|---:|---:|---:|---:|---:|---|---|"]
    for r in sorted(rows, key=lambda r: r["key"]):
        d, burn = r["key"]
        heights = " / ".join(f"{v * r['fire_s']:.1f}" for v in SINK_SPEEDS_MPS)
        L.append(f"| {d} | {burn:g} | {r['mass_kg']:.3f} | {r['estimate_kg']:.3f} | {r['mass_flow_kg_per_s']:.2f} | "
                 f"{BAGS_ON_EH101 * r['mass_kg']:.1f} | {r['fire_s']:.2f} | {heights} | "
                 f"{r['gauge_Pa']:.0f} Pa, {r['T_K']:.0f} K, {r['fill']:.1%} |")
    return L + [""]


def report(maps, best, crashes, inflation, figures, quick, elapsed) -> str:
    L = ["# Landing bags: vents, the crew, inflation", "",
         "Generated by `crashdae study landing` (crashdae/app/study/landing.py)"
         + (" with --quick (a reduced grid: not the study's answer)" if quick else "")
         + ". Physics: docs/theory.md (vents that open once, anti-bottoming bag, inflation). "
         "Every number is a prediction; the grids, the inner bag and the generator are assumed "
         "values fixed before the runs.", "",
         "## 1. Vent maps", "",
         f"An orifice vent (C_d 0.6) of area A closed by a membrane that bursts at p_b (0: open from "
         f"the start); a vent is acceptable when the bag does not bottom and gives back at most "
         f"{RETURN_LIMIT:.0%} of the impact energy (the impactor's kinetic energy at its fastest rebound).", ""]
    for key, m in maps.items():
        L += _map_section(key, m)
    L += [f"![{f}]({f})" for f in figures] + [""]
    L += _crash_section(best, crashes) + _inflation_section(inflation)
    L.append(f"Study time {elapsed:.0f} s.")
    return "\n".join(L) + "\n"

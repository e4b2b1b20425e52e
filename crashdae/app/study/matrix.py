"""`crashdae study matrix`: every backend on every shipped crash case.

Cases: tests 1-3 and the two 13 m/s requirement scenarios x no airbags / designs 1-3
as KRASH springs and as gas bags x rigid / stroking seats (70 cases), each on the
native, idas, ida and 1e-5 s fixed-step backends.  A run either ends (at t_end or
its terminal event) or fails with the backend's time and cause; a backend may also
refuse a case before solving (``solve.plan_solver``), with the reason.  Each run's
pilot and passenger peaks are compared with IDAS's on the same case: ending is not
agreeing (the ``ida`` backend once ended test 3 with airbags 16% off, its intact
gear legs failed by a rounding error).  ``quick``: every run to 20 ms.  Writes
report.md with one table per scenario.
"""
from __future__ import annotations

import time
from pathlib import Path


from crashdae import cases
from crashdae.core.files import MODELS_DIR
from crashdae.core.result import SolverError
from crashdae.workflows.run import simulate
from crashdae.app.study.pool import run_all

AIRCRAFT = str(MODELS_DIR / "eh101.toml")
SCENARIOS = {"test 1": "1", "test 2": "2", "test 3": "3",
             "13 m/s gear up": str(MODELS_DIR / "scenarios" / "requirement_gear_up.toml"),
             "13 m/s gear down": str(MODELS_DIR / "scenarios" / "requirement_gear_down.toml")}
AIRBAGS = (("none", None),) + tuple((d, m) for d in ("design1", "design2", "design3")
                                    for m in ("spring", "gas"))
SEATS = ("rigid", "stroking")
BACKENDS = ("native", "idas", "ida", "fixed")
QUICK_END_S = 0.02
#: the peaks compared between backends (the occupants' seats)
COMPARED_ROLES = ("pilot", "passenger")
#: largest relative deviation of a run's peaks from IDAS's before the report marks it:
#: 10x the largest the backends study measured between IDAS, IDA and the 1e-5 s fixed
#: step where they agree (0.105%, the fixed step on test 3 without airbags)
PEAK_BOUND = 0.01


def matrix_cases() -> list[tuple[str, str, str | None, str]]:
    """(scenario, airbags, airbag model, seats) of every shipped crash case."""
    return [(sc, design, model, seats) for sc in SCENARIOS for design, model in AIRBAGS
            for seats in SEATS]


def structures() -> list[tuple[str, str, str | None, str]]:
    """One case per model structure (gear up or down x airbag model x seats), the first
    of the matrix that has it: 12 cases that build every model the matrix builds."""
    seen, picked = set(), []
    for key in matrix_cases():
        structure = load(key).structure_key()
        if structure not in seen:
            seen.add(structure)
            picked.append(key)
    return picked


def load(key, t_end_s: float | None = None):
    """The case of a matrix key, optionally cut at ``t_end_s``."""
    scenario, design, model, seats = key
    options = {"test": SCENARIOS[scenario], "airbags": design, "airbag_model": model,
               "seats": seats}
    return cases.load(AIRCRAFT, options, [f"scenario.t_end_s={t_end_s}"] if t_end_s else [])


def run_one(job) -> dict:
    """One case on one backend: how it ended, or why it failed or was refused."""
    key, backend, t_end_s = job
    start = time.perf_counter()
    out = {"key": key, "backend": backend}
    try:
        run = simulate(load(key, t_end_s), solver=backend)
    except SolverError as exc:
        out.update(status="failed", cause=f"at t = {exc.t:.4g} s: {exc.cause}")
    except ValueError as exc:                  # refused before solving
        out.update(status="refused", cause=str(exc))
    else:
        peaks = run.summary()["peaks_g"]
        out.update(status="ok", end=run.result.end_reason, end_s=run.result.t_end,
                   peaks_g={role: peaks[role] for role in COMPARED_ROLES})
    out["wall_s"] = time.perf_counter() - start
    return out


def run(out_dir, quick: bool = False, progress: bool = True, jobs: int = 2) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # the fixed step first: its runs are the longest, for an even load on the pool
    todo = [(key, b, QUICK_END_S if quick else None)
            for b in reversed(BACKENDS) for key in matrix_cases()]
    done = run_all(run_one, todo, jobs, "matrix", progress,
                   lambda r: f"{' '.join(str(k) for k in r['key'])} {r['backend']}: {r['status']}")
    results = {(r["key"], r["backend"]): r for r in done}
    path = out / "report.md"
    path.write_text(report(results, quick))
    return path


def peak_deviation(r: dict, ref: dict | None) -> float | None:
    """Largest relative deviation of the run's pilot and passenger peaks from ``ref``'s
    (None unless both ended)."""
    if r["status"] != "ok" or ref is None or ref["status"] != "ok":
        return None
    return max(abs(r["peaks_g"][k] / ref["peaks_g"][k] - 1) for k in COMPARED_ROLES)


def _cell(r: dict, ref: dict | None) -> str:
    if r["status"] != "ok":
        return f"**{r['status']}** {r['cause']}"
    cell = f"{r['end']} {1e3 * r['end_s']:.0f} ms, {r['peaks_g']['pilot']:.1f} g"
    dev = peak_deviation(r, ref) if r is not ref else None
    if dev is not None:
        shown = f"{100 * dev:.4f}%"
        cell += f", **{shown} off**" if dev > PEAK_BOUND else f", {shown}"
    return cell + f" ({r['wall_s']:.0f} s)"


def report(results: dict, quick: bool) -> str:
    counts = {s: sum(r["status"] == s for r in results.values()) for s in ("ok", "failed", "refused")}
    devs = [peak_deviation(r, results.get((key, "idas"))) for (key, b), r in results.items()
            if b != "idas"]
    compared = [d for d in devs if d is not None]
    off = sum(d > PEAK_BOUND for d in compared)
    L = ["# Every backend on every shipped crash case (crashdae study matrix)", "",
         f"Generated by `crashdae study matrix{' --quick' if quick else ''}`"
         + (f": every run to {1e3 * QUICK_END_S:.0f} ms." if quick else ": every run to its end."),
         f"{len(results)} runs: {counts['ok']} ended, {counts['failed']} failed, "
         f"{counts['refused']} refused before solving.  Against IDAS's pilot and passenger "
         f"peaks on the same case: {len(compared)} runs compared, {off} off by more than "
         f"{100 * PEAK_BOUND:g}%, the largest deviation "
         f"{100 * max(compared, default=0.0):.4f}%.  A cell: how the run ended, at what "
         "time, the pilot's peak (g), the largest deviation of the two peaks from IDAS's "
         "and the run's wall time.", ""]
    for scenario in SCENARIOS:
        keys = [k for k in matrix_cases() if k[0] == scenario
                and any((k, b) in results for b in BACKENDS)]
        if not keys:
            continue
        L += [f"## {scenario}", "", "| airbags | seats | " + " | ".join(BACKENDS) + " |",
              "|---|---|" + "---|" * len(BACKENDS)]
        for key in keys:
            bags = key[1] if key[2] is None else f"{key[1]} {key[2]}"
            ref = results.get((key, "idas"))
            L.append(f"| {bags} | {key[3]} | " + " | ".join(
                _cell(results[key, b], ref) if (key, b) in results else "-"
                for b in BACKENDS) + " |")
        L.append("")
    return "\n".join(L)

"""`crashdae study export`: every case of issue 8 exported, built and compared.

Cases: the three single-bag designs, and tests 1-3 without airbags and with
design 1 both as KRASH springs and as gas bags.  For each (``workflows/verify.py``):
the exported program (IDAS + KLU) against Python idas (peaks; histories at the
case's tolerances and at 100x tighter ones), its ``--fixed 1e-5`` against the
Python fixed step, the native backend against the program, compiler warnings,
build and run times.  Cases run in a process pool; ``quick`` leaves out the
fixed-step comparison of the crash cases (a Python fixed-step crash run takes
about a minute).  Writes report.md.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

from crashdae.core.files import MODELS_DIR
from crashdae.workflows.verify import Case, verify_case
from crashdae.app.study.pool import run_all

CASES = ([Case(f"bag {d}", str(MODELS_DIR / "airbags" / f"{d}.toml"))
          for d in ("design1", "design2", "design3")]
         + [Case(f"test {test} " + ("no airbags" if design == "none" else f"{design} {model}"),
                 str(MODELS_DIR / "eh101.toml"),
                 (("test", str(test)), ("airbags", design))
                 + ((("airbag_model", model),) if design != "none" else ()))
            for test in (1, 2, 3)
            for design, model in (("none", "gas"), ("design1", "spring"), ("design1", "gas"))])
BOUNDS = {"peak_dev": 1e-3, "history_dev": 1e-3, "fixed_peak_dev": 1e-6,
          "fixed_history_dev": 1e-6, "native_dev": 1e-9}


def _one(args):
    case, fixed = args
    with tempfile.TemporaryDirectory() as tmp:
        try:
            return case, verify_case(case, Path(tmp) / "export", fixed=fixed)
        except Exception as exc:                          # reported, the study goes on
            return case, {"case": case.label, "error": f"{type(exc).__name__}: {exc}"}


def plan(quick: bool) -> list[tuple]:
    """(case, whether its fixed step is compared) for every case: all, or with ``quick``
    the single bags only (a Python fixed-step crash run takes about a minute)."""
    return [(c, c.kind == "bag" or not quick) for c in CASES]


def run(out_dir, quick: bool = False, progress: bool = True, jobs: int = 2) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = dict(run_all(_one, plan(quick), jobs, "export", progress,
                           lambda cr: cr[0].label + (f": {cr[1]['error']}" if "error" in cr[1] else "")))
    rows = [results[c] for c in CASES]
    path = out / "report.md"
    path.write_text(report(rows, quick))
    return path


def _fmt(v, bound=None):
    if v is None:
        return "-"
    mark = "" if bound is None or v <= bound else " **over**"
    return f"{v:.1e}{mark}"


def report(rows: list[dict], quick: bool) -> str:
    B = BOUNDS
    lines = ["# Exported C program vs Python (crashdae study export)", "",
             "Deviations are relative: peaks |C/Python - 1| (largest over the case's "
             "summary values), histories max |C - Python| / max |Python| (largest over the "
             f"recorded signals).  Bounds: peaks and histories {B['peak_dev']:g}, fixed step "
             f"{B['fixed_peak_dev']:g}, native vs program {B['native_dev']:g}; the history "
             "deviation at 100x tighter rtol and atol "
             "must be at least 10x smaller (solver error, not a model difference).", "",
             "| case | peaks | histories | at 100x tighter tol | fixed 1e-5: peaks | "
             "histories | native vs C | warnings | build (s) | C / native / idas wall (s) |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['case']} | failed: {r['error']} |" + " |" * 9)
            continue
        w = r["wall_s"]
        shrink = r["history_dev_tight"] <= r["history_dev"] / 10
        lines.append(
            f"| {r['case']} | " + " | ".join(_fmt(r.get(k), B[k]) for k in (
                "peak_dev", "history_dev"))
            + f" ({r['history_worst']}) | {_fmt(r['history_dev_tight'])}"
            f"{'' if shrink else ' **not 10x smaller**'} | " + " | ".join(
                _fmt(r.get(k), B[k]) for k in ("fixed_peak_dev", "fixed_history_dev",
                                               "native_dev"))
            + f" | {r['warnings']} | {r['build_s']:.1f} | "
            f"{w['C program']:.3f} / {w['native']:.3f} / {w['idas']:.3f} |")
    if quick:
        lines += ["", "Quick: no fixed-step comparison for the crash cases."]
    return "\n".join(lines) + "\n"

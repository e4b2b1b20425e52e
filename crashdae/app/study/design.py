"""The design study (issue 21): which bag system keeps the crew uninjured, found by
``crashdae optimize`` and checked.

1. Gradient check: every measure's gradient of ``models/optimisation/test1_vent.toml``
   at three designs (its start and two Latin-hypercube points) against central
   differences of full runs.
2. Multi-start: test1_vent from 8 starts; how many reach the best optimum (1%).
3. The five load cases the issue names (``five_cases.toml``: tests 1-2 gear up, test 3
   gear down, the 13 m/s requirement crash gear up and down, stroking seats), one start,
   timed: the smallest total bag volume meeting every limit, or the binding constraint
   and its miss; and the lowest worst-case DRI the bounds allow.
4. The requirement set (``requirement_cases.toml``: test 1 and the 13 m/s crashes, the
   design requirement's envelope), started from the five cases' optimum (it meets
   these three cases' limits; from design 1, where the seats bottom at 13 m/s, SLSQP
   wandered for 28 iterations to 3x the volume): its smallest bag system and the front
   of bag volume against worst DRI, the paper's designs placed on it.

Every number is a prediction of the shipped model; the specifications (bounds, starts,
limits) are fixed in the files, before any run.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

from crashdae.core.files import MODELS_DIR, atomic_write_text
from crashdae.workflows.optimize.gradcheck import STEPS, gradient_check
from crashdae.workflows.optimize.problem import Evaluator, Problem
from crashdae.workflows.optimize.search import latin_starts
from crashdae.workflows.optimize.spec import load_spec
from crashdae.workflows.optimize.workflow import optimize

SPECS = MODELS_DIR / "optimisation"
STARTS = 8
FRONT_POINTS = 3


def run(out_dir, quick: bool = False, progress: bool = True, jobs: int = 2) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    say = (lambda text: print(text, flush=True)) if progress else (lambda text: None)
    sections = {"gradient_check": _gradients(out / "gradients", 1 if quick else 3, say)}
    say("multi-start of test1_vent")
    sections["multistart"] = _timed(optimize, SPECS / "test1_vent.toml", out / "test1_vent",
                                    workers=1, starts=2 if quick else STARTS)
    if not quick:
        say("five load cases, one start")
        sections["five_cases"] = _timed(optimize, SPECS / "five_cases.toml", out / "five_cases",
                                        workers=jobs)
        lowest = SPECS / "five_cases_lowest_dri.toml"
        say("five load cases: the lowest worst-case DRI")
        sections["five_cases_lowest_dri"] = _timed(optimize, lowest, out / "five_lowest", workers=jobs)
        # warm start: the five cases' optimum meets the limits of these three of them
        say("the requirement cases from the five cases' optimum, with the front")
        sections["requirement"] = _timed(optimize, SPECS / "requirement_cases.toml",
                                         out / "requirement", workers=jobs, front=FRONT_POINTS,
                                         start=sections["five_cases"]["variables"])
    atomic_write_text(out / "results.json", json.dumps(sections, indent=1, default=float) + "\n")
    path = out / "report.md"
    atomic_write_text(path, report(sections, quick))
    return path


def _timed(fn, *args, **kw) -> dict:
    t0 = time.perf_counter()
    doc = fn(*args, **kw)
    doc["study_wall_s"] = time.perf_counter() - t0
    doc["folder"] = str(args[1].name)
    return doc


def _gradients(out: Path, n_points: int, say) -> dict:
    spec = load_spec(SPECS / "test1_vent.toml")
    evaluator = Evaluator(spec, _folder(out))
    points = latin_starts(Problem(spec, evaluator, {}), n_points, seed=7)
    rows = []
    for k, x in enumerate(points):
        say(f"gradient check at design {k + 1} of {n_points}")
        rows += [{"point": k + 1, **r} for r in gradient_check(evaluator, x)]
    # the gradients well above the larger step's noise floor: judged on their relative error
    clear = [r for r in rows if abs(r["exact"]) > 10 * r["floor_0.01"]]
    rel = [min(abs(r["exact"] - r[f"fd_{s:g}"]) for s in STEPS) / abs(r["exact"]) for r in clear]
    return {"rows": rows, "checked": len(rows), "ok": sum(r["ok"] for r in rows),
            "clear": len(clear), "clear_within_1pct": sum(r["within_rel_tol"] for r in clear),
            "largest_relative_error_clear": max(rel, default=0.0),
            "failed": [r for r in rows if not r["ok"]],
            "points": [list(map(float, x)) for x in points]}


def _folder(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    return path


def report(sections: dict, quick: bool) -> str:
    g = sections["gradient_check"]
    lines = ["# Design study: which bag system keeps the crew uninjured", "",
             "Every number is a prediction of the shipped model (`crashdae study design`"
             f"{' --quick' if quick else ''}).", "", "## 1. Gradient check", "",
             f"{g['ok']} of {g['checked']} gradients (every measure x variable x case at "
             f"{len(g['points'])} designs) within 1% of central differences of full runs "
             "(steps 1% and 0.1% of the variable's scale) or within the noise floor "
             f"10 rtol |m| / 2h.  Of the {g['clear']} gradients larger than 10x their floor, "
             f"{g['clear_within_1pct']} are within 1%; the largest relative error among them is "
             f"{g['largest_relative_error_clear']:.2e}.", ""]
    lines += [f"- not within: {r['case']} {r['measure']} by `{r['variable']}`: {r['exact']:.5g} against "
              f"{r['fd_0.01']:.5g} (1%) and {r['fd_0.001']:.5g} (0.1%)" for r in g["failed"]]
    lines += _optimum_lines("## 2. Multi-start (test1_vent)", sections["multistart"])
    for key, title in (("five_cases", "## 3. Five load cases, smallest volume"),
                       ("five_cases_lowest_dri", "## 3b. Five load cases, lowest worst DRI"),
                       ("requirement", "## 4. Requirement cases (test 1, 13 m/s gear up and down)")):
        if key in sections:
            lines += _optimum_lines(title, sections[key])
    return "\n".join(lines) + "\n"


def _optimum_lines(title: str, doc: dict) -> list[str]:
    s = doc["starts"]
    worst = min(doc["constraints"].items(), key=lambda kv: kv[1]) if doc["constraints"] else ("", 0)
    lines = [title, "", f"Objective {doc['objective_kind']} = {doc['objective']:.6g}, "
             f"{'feasible' if doc['feasible'] else 'NOT feasible'}; smallest constraint "
             f"{worst[0]} = {worst[1]:.4g}; KKT residual {doc['kkt_residual']:.2e}; "
             f"{doc['evaluations']} designs ({doc['solved_here']} solved in this run, "
             f"{doc['study_wall_s']:.0f} s) "
             f"(sensitivities {100 * doc['cost']['sensitivity_share']:.0f}% of a case evaluation).", "",
             f"Starts: {s['count']}, reaching the best within 1%: {s['reaching_best']}; objectives "
             f"{s['objective_min']:.6g} to {s['objective_max']:.6g}.", "",
             f"Verification: no feasible neighbour better: "
             f"{doc['verification']['no_better_feasible_neighbour']}; runs' own worst DRI "
             f"{doc['verification']['optimum']['summary']['dri']:.3f}, lumbar "
             f"{doc['verification']['optimum']['summary']['lumbar_load_N']:.0f} N.", ""]
    lines += [f"- `{k}` = {v:.6g}" for k, v in doc["variables"].items()]
    lines += ["", f"Details: [{doc['folder']}/report.md]({doc['folder']}/report.md)", ""]
    return lines

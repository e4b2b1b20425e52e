"""DIR/report.md of an optimisation, with its figures: convergence (objective and
constraint violation per iteration), the optimum's occupant time histories against
the limits case by case (full runs), and the front when one was traced."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from crashdae.cases.eh101.schema import OCCUPANTS
from crashdae.core.files import atomic_write_text
from crashdae.workflows.optimize.problem import load_case
from crashdae.workflows.run import simulate


def write_report(out: Path, spec, problem, chosen, results, checked, traced, doc) -> None:
    import matplotlib
    matplotlib.use("Agg")
    runs = _optimum_runs(spec, problem, chosen)
    doc["cost"] = _cost(problem, runs, doc)
    _plot_convergence(out / "convergence.png", results)
    _plot_occupants(out / "occupants.png", spec, runs)
    if traced:
        _plot_front(out / "front.png", traced, problem.dri_limit)
    lines = _head(spec, chosen, doc) + _starts_table(results) + _verification_table(checked)
    lines += _front_table(traced) if traced else []
    lines += ["", "![convergence](convergence.png)", "", "![occupants](occupants.png)"]
    lines += ["", "![front](front.png)"] if traced else []
    atomic_write_text(out / "report.md", "\n".join(lines) + "\n")


def _optimum_runs(spec, problem, chosen) -> dict:
    """Plain native runs of every case at the optimum (their histories and solver wall)."""
    values = dict(zip(problem.keys, chosen.x))
    return {case.name: simulate(load_case(spec, i, values), solver="native")
            for i, case in enumerate(spec.cases)}


def _cost(problem, runs, doc) -> dict:
    """Evaluations, wall, and the share of a case evaluation spent on sensitivities: its
    solver wall with sensitivities beside a plain run's at the optimum."""
    entries = list(problem.evaluate.seen.values())
    case_walls = [c["wall_s"] for e in entries for c in e["cases"].values() if "wall_s" in c]
    sens_walls = [c["solver_wall_s"] for e in entries for c in e["cases"].values() if "wall_s" in c]
    plain = np.mean([r.result.stats["solver_wall_s"] for r in runs.values()])
    mean_case, mean_sens = float(np.mean(case_walls)), float(np.mean(sens_walls))
    return {"evaluations": len(entries), "case_runs": len(case_walls), "wall_s": doc["wall_s"],
            "mean_case_evaluation_s": mean_case, "mean_solver_with_sensitivities_s": mean_sens,
            "plain_solver_at_optimum_s": float(plain),
            "sensitivity_share": float(max(0.0, mean_sens - plain) / mean_case)}


def _head(spec, chosen, doc) -> list[str]:
    c = doc["cost"]
    lines = [f"# Optimisation: {spec.source}", "", spec.description, "",
             f"Objective **{spec.objective}** = {chosen.objective:.6g} "
             f"({'feasible' if chosen.feasible else 'NOT feasible'}); KKT residual "
             f"{chosen.kkt_residual:.2e}; {chosen.message}", "",
             "| variable | optimum | lower | upper |", "|---|---|---|---|"]
    lines += [f"| `{v.key}` | {x:.6g} | {v.lower:g} | {v.upper:g} |"
              for v, x in zip(spec.variables, chosen.x)]
    lines += ["", "| constraint (>= 0 met, normalised) | value | active |", "|---|---|---|"]
    lines += [f"| {k} | {v:.4g} | {'yes' if k in chosen.active else ''} |"
              for k, v in chosen.constraints.items()]
    lines += ["", f"Cost: {c['evaluations']} designs, {c['case_runs']} case runs, "
                  f"{c['wall_s']:.1f} s wall; a case evaluation {c['mean_case_evaluation_s']:.2f} s "
                  f"(solver with sensitivities {c['mean_solver_with_sensitivities_s']:.2f} s, a plain "
                  f"run's solver {c['plain_solver_at_optimum_s']:.2f} s: sensitivities "
                  f"{100 * c['sensitivity_share']:.0f}% of it)."]
    return lines


def _starts_table(results) -> list[str]:
    lines = ["", "## Starts", "", "| start | design found | objective | feasible | iterations | "
             "evaluations |", "|---|---|---|---|---|---|"]
    for k, r in enumerate(results):
        lines.append(f"| {k + 1} | {', '.join(f'{x:.4g}' for x in r.x)} | {r.objective:.6g} | "
                     f"{r.feasible} | {r.iterations} | {r.evaluations} |")
    return lines


def _verification_table(checked) -> list[str]:
    at = checked["optimum"]
    lines = ["", "## Verification by full runs", "",
             f"At the optimum: objective {at['objective']:.6g}, smallest constraint "
             f"{at['min_constraint']:.4g}, summaries within the limits: "
             f"{at.get('summary_within_limits')} (worst DRI {at['summary']['dri']:.3f}, lumbar "
             f"{at['summary']['lumbar_load_N']:.0f} N).", "",
             f"No feasible neighbour better by more than {checked['tolerance']:.2g}: "
             f"**{checked['no_better_feasible_neighbour']}**", "",
             "| variable | step | objective | smallest constraint | feasible | better |",
             "|---|---|---|---|---|---|"]
    for r in checked["perturbations"]:
        if "skipped" in r:
            lines.append(f"| `{r['variable']}` | {r['step']:+.0%} | {r['skipped']} | | | |")
        else:
            obj = "failed" if r["objective"] is None else f"{r['objective']:.6g}"
            mc = "" if r["min_constraint"] is None else f"{r['min_constraint']:.4g}"
            lines.append(f"| `{r['variable']}` | {r['step']:+.0%} | {obj} | {mc} | {r['feasible']} | "
                         f"{r.get('better_and_feasible', '')} |")
    return lines


def _front_table(traced) -> list[str]:
    lines = ["", "## Front", "", f"| DRI bound | worst DRI | {traced['size']} | feasible |",
             "|---|---|---|---|"]
    lines += [f"| {'none' if p['epsilon_dri'] is None else format(p['epsilon_dri'], '.3f')} | "
              f"{p['worst_dri']:.3f} | {p['size']:.4g} | {p['feasible']} |" for p in traced["points"]]
    lines += ["", "Paper designs (evaluated): " + "; ".join(
        f"{d['design']}: worst DRI {d['worst_dri']:.2f}, {traced['size']} "
        f"{'n/a' if d['size'] is None else format(d['size'], '.4g')}" for d in traced["paper_designs"])]
    return lines


def _plot_convergence(path, results) -> None:
    import matplotlib.pyplot as plt
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
    for k, r in enumerate(results):
        rows = [h for h in r.history if "objective" in h]
        a.plot([h["objective"] for h in rows], marker=".", label=f"start {k + 1}")
        b.semilogy([max(h["max_violation"], 1e-12) for h in rows], marker=".")
    a.set(xlabel="iteration", ylabel="objective (normalised)")
    b.set(xlabel="iteration", ylabel="largest constraint violation")
    if len(results) <= 10:
        a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_occupants(path, spec, runs) -> None:
    import matplotlib.pyplot as plt
    c = spec.constraints
    fig, axes = plt.subplots(2, len(runs), figsize=(3.6 * len(runs), 6), squeeze=False)
    for j, (name, run) in enumerate(runs.items()):
        r = run.result
        for occ in OCCUPANTS:
            axes[0, j].plot(r.t, r[f"{occ}_dri"], label=occ)
            axes[1, j].plot(r.t, np.asarray(r[f"{occ}_lumbar_load_N"]) / 1e3, label=occ)
        if c["dri_max"]:
            axes[0, j].axhline(c["dri_max"], color="r", ls="--", lw=0.8, label="limit")
        if c["lumbar_max_N"]:
            axes[1, j].axhline(c["lumbar_max_N"] / 1e3, color="r", ls="--", lw=0.8, label="limit")
        axes[0, j].set(title=name, ylabel="DRI")
        axes[1, j].set(xlabel="t (s)", ylabel="lumbar load (kN)")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_front(path, traced, limit) -> None:
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4.2))
    pts = sorted(traced["points"], key=lambda p: p["size"])
    ax.plot([p["size"] for p in pts], [p["worst_dri"] for p in pts], "o-", label="front (optimised)")
    dris = [p["worst_dri"] for p in pts]
    for d in traced["paper_designs"]:
        if d["size"] is not None:
            ax.plot(d["size"], d["worst_dri"], "s", label=f"paper {d['design']} (evaluated)")
            dris.append(d["worst_dri"])
    if max(dris) > 3 * min(dris):            # the paper's designs far above: a log axis
        ax.set_yscale("log")
    ax.axhline(limit, color="r", ls="--", lw=0.8, label=f"DRI limit {limit:g}")
    ax.set(xlabel="total bag gas volume (m^3)" if traced["size"] == "volume" else "gas mass (kg)",
           ylabel="worst occupant DRI over the cases")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

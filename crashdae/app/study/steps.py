"""Adaptive vs fixed-step study: the same models through every backend.

Cases: the three single-bag designs; the crash matrix (tests 1-3 x no airbags
and designs 1-3, airbags as the paper's KRASH springs); and tests 1-3 with
design 1 as gas-dynamic bags (the backend-agreement cases of the issue).
Variants: IDAS at rtol 1e-6 and 1e-8, IDA at the case's default tolerance,
and the fixed-step BDF2 at 1e-4, 1e-5 and 1e-6 s (gas cases: 1e-5 s only, a
1e-6 s gas run costs about 20 min here).

Reported per case: each peak and its deviation from the tightest adaptive run
(IDAS rtol 1e-8), the largest deviation of the acceleration histories (all
three points), steps, residual and Jacobian evaluations and wall time; plots
of the histories (adaptive vs 1e-5 s), of convergence (peak error vs step or
tolerance and vs wall time) and of IDA's step size over time.  A summary
table gives the cost ratios, the agreement and the fixed step's observed
order.  A variant that fails is reported with its error.  The variants run
in a process pool (two processes share this 2-core machine: wall times are
measured under that load).  ``quick`` runs a subset that fits in a few
minutes.
"""
from __future__ import annotations

from crashdae.core.files import MODELS_DIR

import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from crashdae import bag
from crashdae import crash  # noqa: E402
from crashdae.core.result import SolverError  # noqa: E402
from crashdae.app.study.pool import run_all  # noqa: E402

MODELS = MODELS_DIR
# (solver, rtol, dt); rtol None: the case's own default tolerance
VARIANTS = [("idas", 1e-6, None), ("idas", 1e-8, None), ("ida", None, None),
            ("fixed", None, 1e-4), ("fixed", None, 1e-5), ("fixed", None, 1e-6)]
GAS_VARIANTS = VARIANTS[:3] + [("fixed", None, 1e-5)]
REFERENCE = ("idas", 1e-8, None)
FIXED_1E5 = ("fixed", None, 1e-5)
ROLES = crash.ROLES


def label(v):
    solver, rtol, dt = v
    if dt is not None:
        return f"fixed dt {dt:g} s"
    return f"{solver} rtol {rtol:g}" if rtol else f"{solver} default rtol"


def case_name(case):
    kind, a, b, rep = case
    return f"bag {a}" if kind == "bag" else f"crash test {a} {b}" + (" gas" if rep == "gas" else "")


def all_cases(quick: bool):
    cases = [("bag", d, None, None) for d in ("design1", "design2", "design3")]
    if quick:
        return cases + [("crash", 1, "none", "spring")]
    cases += [("crash", t, d, "spring") for t in (1, 2, 3)
              for d in ("none", "design1", "design2", "design3")]
    return cases + [("crash", t, "design1", "gas") for t in (1, 2, 3)]


def variants_for(case, quick: bool):
    if case[3] == "gas":
        return GAS_VARIANTS
    # quick: no 1e-6 s fixed step on the crash (10 min of BDF2 steps on this machine)
    return [v for v in VARIANTS if not (quick and case[0] == "crash" and v[2] == 1e-6)]


def run_variant(job):
    """One (case, variant): plain arrays back, so that it can run in a worker."""
    case, variant = job
    kind, a, b, rep = case
    solver, rtol, dt = variant
    atol = rtol / 100 if rtol else None
    t0 = time.perf_counter()
    try:
        if kind == "bag":
            r = bag.simulate(bag.load_case(MODELS / "airbags" / f"{a}.toml"), rtol=rtol,
                             atol=atol, solver=solver, dt=dt or 1e-5)
            res = r.result
            out = {"t": res.t, "signals": {"impactor": res["accel_g"]},
                   "peaks": {"force_N": r.summary()["peak_force_N"]}}
        else:
            r = crash.simulate(crash.load(MODELS / "eh101.toml", a, b, rep), solver=solver,
                               dt=dt or 1e-5, rtol=rtol, atol=atol)
            res = r.result
            out = {"t": res.t, "signals": {k: res[f"{k}_accel_g"] for k in ROLES},
                   "peaks": dict(r.summary()["peaks_g"])}
    except SolverError as exc:
        return job, {"error": str(exc).split("; state")[0]}
    out["stats"] = dict(res.stats)
    out["total_s"] = time.perf_counter() - t0
    out["step_times"] = getattr(res, "step_times", None)
    return job, out


def _cost(job) -> float:
    """Rough relative cost, for a longest-first order in the pool."""
    case, (_, _, dt) = job
    size = 1 if case[0] == "bag" else (4 if case[3] == "gas" else 2)
    return size * (0.25 / dt if dt else 300)


def run(out_dir, quick: bool = False, progress: bool = True, jobs: int = 2) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cases = all_cases(quick)
    todo = sorted(((c, v) for c in cases for v in variants_for(c, quick)), key=_cost, reverse=True)
    start = time.perf_counter()
    runs: dict = {c: {} for c in cases}
    what = lambda r: ("failed" if "error" in r
                      else f"{r['stats']['steps']} steps, {r['stats']['wall_s']:.1f} s")
    for (case, v), r in run_all(run_variant, todo, jobs, "steps", progress,
                                lambda done: f"{case_name(done[0][0])}: {label(done[0][1])} "
                                             f"{what(done[1])}"):
        runs[case][v] = r
    L = ["# Adaptive vs fixed-step study", "",
         f"Generated by `crashdae study steps{' --quick' if quick else ''}` "
         f"({max(1, jobs)} processes on this machine; wall times measured under that load). "
         f"Reference: {label(REFERENCE)}. Crash matrix with the KRASH-spring airbags; "
         "the `gas` cases carry design 1 as gas-dynamic bags.", ""]
    L += _summary(out, cases, runs)
    for case in cases:
        L += _case_section(out, case, {v: runs[case][v] for v in variants_for(case, quick)})
    L.append(f"Study wall time: {time.perf_counter() - start:.0f} s.")
    path = out / "report.md"
    path.write_text("\n".join(L) + "\n")
    return path


def _ok(r) -> bool:
    return r is not None and "error" not in r


def _peak_dev(r, ref) -> float:
    """Largest relative deviation of the case's peaks from the reference's."""
    return max(abs(r["peaks"][k] / ref["peaks"][k] - 1) for k in ref["peaks"])


def _history_dev(r, ref) -> float:
    t_common = ref["t"][ref["t"] <= min(ref["t"][-1], r["t"][-1])]
    return max(np.max(np.abs(np.interp(t_common, r["t"], r["signals"][k])
                             - np.interp(t_common, ref["t"], ref["signals"][k])))
               for k in ref["signals"])


def _case_section(out, case, runs) -> list[str]:
    name = case_name(case)
    ref = runs.get(REFERENCE)
    keys = list(ref["peaks"]) if _ok(ref) else []
    unit = "N" if case[0] == "bag" else "g"
    L = [f"## {name}", "", "| variant | " + " | ".join(f"{k} ({unit}) | dev" for k in keys)
         + " | max history dev (g) | steps | residual evals | Jacobian evals | wall (s) |",
         "|---|" + "---:|---:|" * len(keys) + "---:|---:|---:|---:|---:|"]
    for v, r in runs.items():
        if not _ok(r):
            L.append(f"| {label(v)} | failed: {r['error'] if r else 'not run'} |")
            continue
        st = r["stats"]
        cells = " | ".join(f"{r['peaks'][k]:.6g} | {100 * (r['peaks'][k] / ref['peaks'][k] - 1):+.4f}%"
                           for k in keys) if keys else ""
        L.append(f"| {label(v)} | {cells} | {_history_dev(r, ref) if keys else float('nan'):.3g} | "
                 f"{st['steps']} | {st['residual_evals']} | {st.get('jacobian_evals')} | "
                 f"{st['wall_s']:.2f} |")
    L += ["", f"![{name}]({_plot_case(out, name.replace(' ', '_'), name, runs)})", ""]
    return L


def observed_order(peaks: dict) -> float | None:
    """Order from three fixed-step runs a decade apart, without a reference:
    log10 |P(1e-4) - P(1e-5)| / |P(1e-5) - P(1e-6)| per decade, largest peak change."""
    if len(peaks) < 3:
        return None
    coarse, mid, fine = (peaks[d] for d in sorted(peaks, reverse=True)[:3])
    d1 = max(abs(coarse[k] - mid[k]) for k in mid)
    d2 = max(abs(mid[k] - fine[k]) for k in mid)
    return float(np.log10(d1 / d2)) if d1 > 0 and d2 > 0 else None


def _summary(out, cases, runs) -> list[str]:
    L = ["## Summary", "",
         "Residual evaluations and wall time of the 1e-5 s fixed step divided by those of "
         "the adaptive runs at their default tolerance (IDAS rtol 1e-6 on the crash, 1e-8 "
         "on the bag; IDA the same); largest peak deviation between the backends; the "
         "fixed step's observed order, log10 of the ratio of its peak changes from 1e-4 to "
         "1e-5 s and from 1e-5 to 1e-6 s (no reference needed; 2 for BDF2).", "",
         "| case | fixed/idas evals | fixed/ida evals | fixed/idas wall | fixed/ida wall | "
         "ida vs idas | fixed 1e-5 vs idas | order |", "|---|---:|---:|---:|---:|---:|---:|---|"]
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
    for case in cases:
        rs = runs[case]
        idas_default = ("idas", 1e-8 if case[0] == "bag" else 1e-6, None)
        fx, ia, ida = rs.get(FIXED_1E5), rs.get(idas_default), rs.get(("ida", None, None))
        if not (_ok(fx) and _ok(ia) and _ok(ida)):
            L.append(f"| {case_name(case)} | failed run, see below | | | | | | |")
            continue
        ratio = lambda a, b, key: a["stats"][key] / b["stats"][key]
        errs = {v[2]: _peak_dev(r, rs[REFERENCE]) for v, r in rs.items()
                if v[0] == "fixed" and _ok(r) and _ok(rs.get(REFERENCE))}
        order = observed_order({v[2]: r["peaks"] for v, r in rs.items() if v[0] == "fixed" and _ok(r)})
        order = "-" if order is None else f"{order:.2f}"
        L.append(f"| {case_name(case)} | {ratio(fx, ia, 'residual_evals'):.1f}x | "
                 f"{ratio(fx, ida, 'residual_evals'):.1f}x | {ratio(fx, ia, 'wall_s'):.1f}x | "
                 f"{ratio(fx, ida, 'wall_s'):.1f}x | {100 * _peak_dev(ida, ia):.4f}% | "
                 f"{100 * _peak_dev(fx, ia):.4f}% | {order} |")
        if len(errs) > 1:
            dts = sorted(errs)
            ax[0].loglog(dts, [max(errs[d], 1e-12) for d in dts], "o-", lw=0.8, label=case_name(case))
        pts = [(r["stats"]["wall_s"], max(_peak_dev(r, rs[REFERENCE]), 1e-12), v[0])
               for v, r in rs.items() if _ok(r) and v != REFERENCE and _ok(rs.get(REFERENCE))]
        for w, e, s in pts:
            ax[1].loglog(w, e, {"fixed": "o", "idas": "s", "ida": "^"}[s], ms=4,
                         color={"fixed": "C0", "idas": "C1", "ida": "C2"}[s])
    ax[0].set(xlabel="fixed step dt (s)", ylabel="largest relative peak error",
              title="fixed-step convergence, every case")
    ax[1].set(xlabel="wall time (s)", ylabel="largest relative peak error",
              title="error vs cost (o fixed, s idas, ^ ida)")
    ax[0].legend(fontsize=6, ncol=2)
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "summary.png", dpi=100)
    plt.close(fig)
    return L + ["", "![summary](summary.png)", ""]


def _plot_case(out, slug, name, runs) -> str:
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    ref = runs.get(REFERENCE)
    for v in (REFERENCE, FIXED_1E5):
        if _ok(runs.get(v)):
            for k, sig in runs[v]["signals"].items():
                axes[0].plot(runs[v]["t"], sig, lw=0.7, ls="-" if v == REFERENCE else "--",
                             label=f"{k}, {label(v)}")
    axes[0].set(xlabel="time (s)", ylabel="acceleration (g)", title=f"{name}: adaptive vs 1e-5 s")
    if _ok(ref):
        for kind, marker in (("fixed", "o-"), ("idas", "s-")):
            pts = [(v, r) for v, r in runs.items() if v[0] == kind and _ok(r) and v != REFERENCE]
            if pts:
                err = [max(_peak_dev(r, ref), 1e-12) for _, r in pts]
                x = [v[2] if kind == "fixed" else v[1] for v, _ in pts]
                axes[1].loglog(x, err, marker, label=f"{kind} (x: {'dt' if kind == 'fixed' else 'rtol'})")
                axes[2].loglog([r["stats"]["wall_s"] for _, r in pts], err, marker, label=kind)
        ida = runs.get(("ida", None, None))
        if _ok(ida):
            axes[2].loglog([ida["stats"]["wall_s"]], [max(_peak_dev(ida, ref), 1e-12)], "^", label="ida")
    axes[1].set(xlabel="step (s) or rtol", ylabel="largest relative peak error", title="convergence")
    axes[2].set(xlabel="wall time (s)", ylabel="largest relative peak error", title="error vs cost")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fname = f"{slug}.png"
    fig.savefig(out / fname, dpi=100)
    plt.close(fig)
    ida = runs.get(("ida", None, None))
    if _ok(ida) and ida["step_times"] is not None:
        ts = ida["step_times"]
        fig, ax = plt.subplots(figsize=(7, 3.5))
        ax.semilogy(ts[1:], np.diff(ts), lw=0.8)
        ax.set(xlabel="time (s)", ylabel="IDA step size (s)", title=f"{name}: adaptive step size")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / f"{slug}_stepsize.png", dpi=100)
        plt.close(fig)
    return fname

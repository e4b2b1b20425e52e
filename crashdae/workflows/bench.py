"""`crashdae bench`: the same cases through every backend, side by side, as ratios.

Also times what a Python user would otherwise write: scipy's solve_ivp (Radau
and BDF) on the bag's differential states, with volume and pressure found by
an inner Newton iteration on the stretch and gas constraints at every
right-hand-side evaluation (the paper's Fig 3 iteration).  It uses the
model's own CasADi Functions for f, g and dg/dz, so the equations are the
same and nothing is written twice.  Medians of repeated runs.
"""
from __future__ import annotations

import ctypes
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, replace
from pathlib import Path

import casadi as ca
import numpy as np
import scikits.odes as so

from crashdae import cases
from crashdae.core.files import MODELS_DIR
from crashdae.workflows import sweep
from crashdae.workflows.export import export_case
from crashdae.workflows.run import simulate
from crashdae.workflows.sensitivity import default_parameters, sensitivities
from crashdae.workflows.verify import build
from crashdae.codegen.ccode import LibraryFunction
from crashdae.codegen.generate import write_sources
from crashdae.codegen.first_use import QUICK, QUICK_MAKE_VARS, optimise
from crashdae.codegen.library import build_library, optimised_make_vars
from crashdae.solve import plan_solver
from crashdae.solve.fixed import FixedStepSolver

MODELS = MODELS_DIR
#: rounds of the sensitivity section in a full bench (sensitivity_cost)
SENSITIVITY_ROUNDS = 11
#: rounds of the short sweeps (30 crash and 40 bag runs) in a full bench (sweep_throughput)
SWEEP_ROUNDS = 11


def _versions() -> str:
    import scipy                # scipy.integrate and friends: a second to import, bench only
    try:
        sundials = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "libsundials-dev"],
                                  capture_output=True, text=True).stdout or "unknown"
    except FileNotFoundError:
        sundials = "unknown"
    return (f"python {platform.python_version()}, numpy {np.__version__}, casadi {ca.__version__}, "
            f"scipy {scipy.__version__}, scikits.odes {getattr(so, '__version__', '3.0.0')}, "
            f"system SUNDIALS {sundials}")


def _crash(test, airbags: str, airbag_model: str, overrides, seats: str = "rigid"):
    """An EH101 crash case of the shipped aircraft."""
    return cases.load(MODELS / "eh101.toml", {"test": str(test), "airbags": airbags,
                      "airbag_model": airbag_model if airbags != "none" else None,
                      "seats": seats}, overrides)


def _median(fn, repeats):
    runs = [fn() for _ in range(repeats)]
    return statistics.median(r[0] for r in runs), runs[-1][1]


def solve_ivp_bag(case, method: str):
    """solve_ivp on x' = f(x, z(x)), z(x) by Newton on g(x, z) = 0 per evaluation."""
    from scipy.integrate import solve_ivp
    m = case.model()
    p = case.parameters(m)
    g_z = ca.Function("g_z", [m.t_sym, m.x_sym, m.z_sym, m.p_sym],
                      [m.g_expr, ca.jacobian(m.g_expr, m.z_sym)])
    counts = {"rhs": 0, "newton": 0}
    z_last = [m.initial_state(p)[1]]

    def z_of(t, x):
        z = z_last[0].copy()
        for _ in range(50):
            g, J = g_z(t, x, z, p)
            dz = np.linalg.solve(np.array(J), np.array(g).ravel())
            z -= dz
            counts["newton"] += 1
            if np.max(np.abs(dz)) < 1e-12:
                break
        z_last[0] = z
        return z

    def rhs(t, x):
        counts["rhs"] += 1
        return np.array(m.dae_fn(t, x, z_of(t, x), p)[0]).ravel()

    idx = m.event_fn  # maximum compression: velocity crosses zero (index in model.events)
    k = [e.name for e in m.events].index("max_compression")

    def max_compression(t, x):
        return float(idx(t, x, z_of(t, x), p)[k])
    max_compression.terminal, max_compression.direction = True, -1
    x0, _ = m.initial_state(p)
    t0 = time.perf_counter()
    sol = solve_ivp(rhs, (0, 1.0), x0, method=method, rtol=1e-8, atol=1e-10 * m.x_scale,
                    events=max_compression)
    wall = time.perf_counter() - t0
    return wall, {"steps": int(len(sol.t) - 1), "residual_evals": counts["rhs"],
                  "newton_iters": counts["newton"], "t_end": float(sol.t[-1])}


def run(quick: bool = False, out=sys.stdout) -> None:
    """Every section in turn, each with its wall time (--quick: one repeat, short runs)."""
    repeats = 1 if quick else 3
    say = lambda s="": print(s, file=out, flush=True)
    say(f"crashdae bench ({'quick' if quick else 'full'}; median of {repeats})")
    say(f"machine: {platform.machine()}, {platform.system()} {platform.release()}, "
        f"{os.cpu_count()} cores; {_versions()}")
    t_start = time.perf_counter()
    # the timed runs use optimised libraries: built in the foreground, not by tcc first
    # (first_use times both ways of a structure's first use)
    os.environ["CRASHDAE_BUILD"] = "full"
    for section in (backends, csparse_order, compiled_model, command_line, first_use,
                    compile_time, run_overhead, sensitivity_cost, sweep_throughput):
        t0 = time.perf_counter()
        section(say, repeats, quick)
        say(f"  [{section.__name__.replace('_', ' ')}: {time.perf_counter() - t0:.0f} s]")
    say(f"bench: {time.perf_counter() - t_start:.0f} s")


def backends(say, repeats: int, quick: bool) -> None:
    """IDAS, IDA and the fixed step (and scipy for a bag) on the same cases."""
    designs = ("design1",) if quick else ("design1", "design2", "design3")
    for design in designs:
        case = cases.load(MODELS / "airbags" / f"{design}.toml")
        row = {}
        for solver, dt in (("idas", None), ("ida", None), ("fixed", 1e-5)):
            def once():
                r = simulate(case, solver=solver, dt=dt or 1e-5).result
                return r.stats["wall_s"], r.stats
            row[solver] = _median(once, repeats)
        for method in ("Radau", "BDF"):
            row[method] = _median(lambda: solve_ivp_bag(case, method), repeats)
        _print_rows(say, f"bag {design}", row)
    crash_cases = [(1, "none")] if quick else [(1, "none"), (1, "design1"), (3, "none")]
    for test, design in crash_cases:
        c = _crash(test, design, "spring", ["scenario.t_end_s=0.05"] if quick else [])
        row = {}
        for solver in ("idas", "ida", "fixed"):
            def once():
                r = simulate(c, solver=solver).result
                return r.stats["wall_s"], r.stats
            row[solver] = _median(once, repeats)
        _print_rows(say, f"crash test {test} {design}{' (to 0.05 s)' if quick else ''}", row)


def csparse_order(say, repeats: int, quick: bool) -> None:
    """CasADi's CSparse on the iteration matrix as the model orders it against its
    fill-reducing order (solve/ordering.py): the Python fixed step's sparse LU (a
    short run: it is slow in the model's order) and the idas backend's (a whole run;
    with --quick its first output chunk, 0.05 s)."""
    runs = {"fixed step": 0.005 if quick else 0.02, "idas": 0.05 if quick else None}
    for backend, t_end in runs.items():
        c = _crash(1, "design1", "gas", [f"scenario.t_end_s={t_end}"] if t_end else [])
        m = c.model()
        plan = c.plan(m)
        row = {}
        for label, ordered in (("model's order", False), ("fill-reducing order", True)):
            solver = FixedStepSolver(m, ordered=ordered) if backend == "fixed step" else \
                plan_solver("idas", m, plan, ordered=ordered)

            def once():
                r = solver.solve(c.parameters(m), plan.t_end_s)
                return r.stats["wall_s"], r.stats
            row[label] = _median(once, repeats)
        say()
        say(f"{backend}: crash test 1 design1 (gas) to {plan.t_end_s:g} s, "
            f"{row[label][1]['steps']} steps")
        for label, (wall, _) in row.items():
            say(f"  {label:22s} {wall:8.3f} s")
        (natural, _), (ordered, _) = row.values()
        say(f"  model's order / fill-reducing order: {natural / ordered:.2f}x")


#: the compiled-model comparison (issue 8): no airbags, design-1 springs, design-1 gas bags
COMPILED_CASES = ((1, "none", "gas"), (1, "design1", "spring"), (3, "design1", "gas"))


def _standalone(folder: Path, overrides) -> tuple[float, dict]:
    """One run of the exported program; its own solver time and statistics."""
    t0 = time.perf_counter()
    subprocess.run([str(folder / "simulate"), "--out", str(folder), *overrides], check=True,
                   capture_output=True)
    process = time.perf_counter() - t0
    st = json.loads((folder / "summary.json").read_text())["solver"]
    return st["solver_wall_s"], {**st, "process_s": process}


def compiled_model(say, repeats: int, quick: bool) -> None:
    """idas, ida, native and the standalone exported program on the same crash runs."""
    cases = COMPILED_CASES[:1] if quick else COMPILED_CASES
    overrides = ["scenario.t_end_s=0.05"] if quick else []
    for test, design, model in cases:
        c = _crash(test, design, model, overrides)
        row = {}
        for solver in ("idas", "ida", "native"):
            simulate(c, solver=solver)            # builds/loads compiled code once
            def once():
                r = simulate(c, solver=solver).result
                return r.stats["wall_s"], r.stats
            row[solver] = _median(once, repeats)
        with tempfile.TemporaryDirectory() as tmp:
            folder = export_case(MODELS / "eh101.toml", Path(tmp) / "export",
                                 {"test": str(test), "airbags": design,
                                  "airbag_model": model if design != "none" else None},
                                 overrides)
            # built as the native library is (codegen/library.py optimised_make_vars): the
            # ratio is what the Python side costs, not the compiler's flags
            build(folder, optimised_make_vars())
            row["C program"] = _median(lambda: _standalone(folder, overrides), repeats)
        title = f"compiled model: crash test {test} {design}" + (
            f" ({model})" if design != "none" else "") + (" (to 0.05 s)" if quick else "")
        say()
        say(title)
        say(f"  {'backend':10s} {'wall (s)':>10s} {'steps':>8s} {'res evals':>10s} {'jac evals':>10s}")
        for name, (wall, st) in row.items():
            say(f"  {name:10s} {wall:10.4f} {st['steps']:8d} {st['residual_evals']:10d} "
                f"{st['jacobian_evals']:10d}")
        nat = row["native"][0]
        say(f"  idas / native: wall {row['idas'][0] / nat:.1f}x;  ida / native: wall "
            f"{row['ida'][0] / nat:.1f}x;  native / C program: wall {nat / row['C program'][0]:.2f}x "
            f"(C program's solver time, its model built as native's; whole process incl. history.csv "
            f"{row['C program'][1]['process_s']:.3f} s)")


#: the issue-22 run: test 1, design-1 gas bags, stroking seats, compiled model
TARGET_RUN = ["--test", "1", "--airbags", "design1", "--seats", "stroking", "--solver", "native"]


def command_line(say, repeats: int, quick: bool) -> None:
    """``crashdae crash`` as a user runs it, history.csv included, warm cache: process wall
    against the solver wall it reports (the rest is start-up, model load and files)."""
    args = TARGET_RUN + (["--set", "scenario.t_end_s=0.05"] if quick else [])

    def once():
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "crashdae", "crash", str(MODELS / "eh101.toml"),
                            *args, "--out", tmp], check=True, capture_output=True)
            wall = time.perf_counter() - t0
            solver = json.loads((Path(tmp) / "summary.json").read_text())["solver"]
            return wall, {"solver_wall_s": solver["solver_wall_s"],
                          "history_MB": (Path(tmp) / "history.csv").stat().st_size / 1e6}
    once()                                           # warm: model and library in the cache
    wall, st = _median(once, max(repeats, 3))
    say()
    say("command line: crashdae crash " + " ".join(args) + " --out DIR (warm cache, median)")
    say(f"  process wall {wall:.3f} s (target <= 1 s), solver wall {st['solver_wall_s']:.3f} s, "
        f"history.csv {st['history_MB']:.1f} MB;  process / solver: "
        f"{wall / st['solver_wall_s']:.2f}x")


def first_use(say, repeats: int, quick: bool) -> None:
    """``crashdae crash`` on a structure the cache has not seen (the driver's object kept
    from an earlier one): process wall to the first result (less the run: to ready to
    run), built by tcc first (CRASHDAE_BUILD=tiered, codegen/first_use.py; its
    optimised build then started as a sweep starts it, and timed to its install) or
    optimised in the foreground (full)."""
    args = TARGET_RUN + (["--set", "scenario.t_end_s=0.05"] if quick else [])
    with tempfile.TemporaryDirectory() as tmp:
        seed = Path(tmp) / "seed"
        _crash_command(args, seed, "quick")                 # the driver's object, kept
        walls = {m: [] for m in ("full", "tiered")}
        optimised = []
        for i in range(repeats):
            for mode in walls:
                cache = Path(tmp) / f"{mode}{i}"
                shutil.copytree(seed / "objects", cache / "objects")
                wall, solver_s = _crash_command(args, cache, mode)
                walls[mode].append((wall, solver_s))
                if mode == "tiered":
                    optimised.append(_optimised_after(cache))
    full, tiered = (sorted(walls[m])[len(walls[m]) // 2] for m in walls)
    say()
    say("first use of a structure: crashdae crash " + " ".join(args) + " (new cache, driver "
        "kept; median)")
    say(f"  optimised build first (full)  {full[0]:6.2f} s of process wall (run {full[1]:.3f} s)")
    ready = statistics.median(wall - run for wall, run in walls["tiered"])
    say(f"  by tcc first (tiered)         {tiered[0]:6.2f} s of process wall (run {tiered[1]:.3f} "
        f"s): {tiered[0] / full[0]:.2f}x; its optimised build, started after it (as a sweep "
        f"or enough runs start it), installed {statistics.median(optimised):.1f} s later")
    say(f"  ready to run by tcc within {ready:.2f} s (the process wall less its run; target <= 5 s)")


def _crash_command(args, cache: Path, mode: str) -> tuple[float, float]:
    """Process wall of ``crashdae crash`` with its cache and build mode; its solver wall."""
    env = {**os.environ, "CRASHDAE_CACHE": str(cache), "CRASHDAE_BUILD": mode}
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "crashdae", "crash", str(MODELS / "eh101.toml"),
                        *args, "--out", out], check=True, capture_output=True, env=env)
        wall = time.perf_counter() - t0
        solver = json.loads((Path(out) / "summary.json").read_text())["solver"]
        return wall, solver["solver_wall_s"]


def _optimised_after(cache: Path) -> float:
    """Seconds from starting the optimised build of the quick library in ``cache`` (the
    one structure a first-use command built) until it is installed."""
    (quick,) = cache.glob(f"native-*{QUICK}")
    t0 = time.perf_counter()
    optimise(quick)
    return time.perf_counter() - t0


#: the compile's variants: (label, cut into parts, make variables), the shipped build first
COMPILE_VARIANTS = (("as shipped", True, ()),
                    ("all by tcc (first use)", True, QUICK_MAKE_VARS),
                    ("derived by cc -O0", True, ("DERIVED_CC=cc",)),
                    ("cold parts by tcc", True, ("COLD_CC=tcc",)),
                    ("cold parts at -Og", True, ("COLD_CFLAGS=-Og",)),
                    ("uncut", False, ()))


def compile_time(say, repeats: int, quick: bool) -> None:
    """A new structure's library from nothing (generation and the driver included, each
    variant in a cache of its own), with what each variant costs a run: one call of the
    iteration matrix (cold parts) and of the derived parameters.  Shipped: the code cut
    into parts compiled side by side (codegen/chunks.py), the seldom-called functions'
    parts at -O1 (codegen/library.py COLD_FLAGS), the derived parameters by tcc where it
    is installed; against the derived parameters by cc -O0, the cold parts by tcc (the
    fastest build, the slowest matrix), the cold parts at -Og (the exported Makefile's),
    and CasADi's uncut code."""
    c = _crash(1, "design1", "gas", [], seats="stroking")
    m = c.model()
    record = tuple(m.output_names)
    variants = [v for v in COMPILE_VARIANTS[:1 if quick else None]
                if "tcc" not in v[0] or shutil.which("tcc")]
    times = {label: _variant_build(m, c.parameters(m), record, cut, make_vars)
             for label, cut, make_vars in variants}
    say()
    say(f"compile: a new structure's native library (crash test 1 design1 gas, stroking seats; "
        f"{os.cpu_count()} cores{'' if shutil.which('tcc') else '; no tcc installed'})")
    default = COMPILE_VARIANTS[0][0]
    build = lambda label: times[label][0] - times[label][1]
    for label, (wall, generated, mb, jac_us, derived_us) in times.items():
        say(f"  {label:22s} {wall:6.2f} s: C generated in {generated:.2f} s ({mb:.1f} MB), built "
            f"in {build(label):.2f} s" + ("" if label == default else
                                          f" ({build(label) / build(default):.2f}x)")
            + f"; a call: iteration matrix {jac_us:.1f} us, derived {derived_us:.0f} us"
            + ("  (target <= 5 s in all)" if label == default else ""))
    if len(times) > 1:
        say("  (the C generation of later variants reuses the first's CasADi Functions)")


def _variant_build(m, p, record, cut: bool, make_vars) -> tuple:
    """(wall s, of it C generation s, MB of C, us per iteration-matrix call, us per
    derived-parameters call) of one variant built in a cache of its own."""
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        src = write_sources(m, record, Path(tmp) / "src", cut=cut)
        generated = time.perf_counter() - t0
        build_library(src, Path(tmp) / "cache", make_vars)
        wall = time.perf_counter() - t0
        dll = ctypes.CDLL(str(src / "libcrashdae_model.so"))
        jacobian, derived = (LibraryFunction(dll, n) for n in ("cd_jacobian", "cd_derived"))
        x0, z0 = m.initial_state(p)
        y, q = np.concatenate([x0, z0]), derived(p)[0].copy()
        return (wall, generated, sum(f.stat().st_size for f in src.glob("model*.c")) / 1e6,
                jacobian.per_call_us(0.0, y, np.zeros_like(y), p, 0.0, q),
                derived.per_call_us(p, calls=50))


def _print_rows(say, title, row):
    say()
    say(f"{title}")
    say(f"  {'backend':10s} {'wall (s)':>10s} {'steps':>8s} {'res evals':>10s}")
    for name, (wall, st) in row.items():
        say(f"  {name:10s} {wall:10.4f} {st['steps']:8d} {st['residual_evals']:10d}")
    ref = row["idas"]
    fx = row["fixed"]
    say(f"  fixed 1e-5 s / idas: wall {fx[0] / ref[0]:.1f}x, residual evals "
        f"{fx[1]['residual_evals'] / ref[1]['residual_evals']:.1f}x;  fixed / ida: wall "
        f"{fx[0] / row['ida'][0]:.1f}x, residual evals "
        f"{fx[1]['residual_evals'] / row['ida'][1]['residual_evals']:.1f}x")
    for method in ("Radau", "BDF"):
        if method in row:
            say(f"  solve_ivp {method} + inner Newton / idas: wall {row[method][0] / ref[0]:.1f}x")


def run_overhead(say, repeats: int, quick: bool) -> None:
    """What a sweep pays per run beyond the solver, the model loaded: a sweep's row (one
    native run and its columns, workflows/sweep.py ``_simulate``: the rules that place
    them, no filters) and one run with its whole summary, each against the solver wall
    the driver measures (medians of 5 or more, the two in turn)."""
    c = _crash(1, "design1", "gas", ["scenario.t_end_s=0.05"] if quick else [])
    paths = list(c.sweep_columns().values())
    reads = {"a sweep's row (its columns)": lambda run: run.values(paths),
             "run + whole summary": lambda run: run.summary()}
    for read in reads.values():
        read(simulate(c, solver="native"))

    def once(read):
        t0 = time.perf_counter()
        run = simulate(c, solver="native")
        read(run)
        wall = time.perf_counter() - t0
        return wall / run.result.stats["solver_wall_s"], {"wall": wall, **run.result.stats}
    rounds = [{name: once(read) for name, read in reads.items()} for _ in range(max(repeats, 5))]
    say()
    say("per run in a sweep: crash test 1 design1 (gas), native, model loaded"
        + (" (to 0.05 s)" if quick else ""))
    for name in reads:
        ratio = statistics.median(r[name][0] for r in rounds)
        last = rounds[-1][name][1]
        target = " (target <= 1.2x)" if name.startswith("a sweep") else ""
        say(f"  {name:28s} / solver wall: {ratio:.2f}x, median{target}; last run "
            f"{last['wall']:.4f} s against {last['solver_wall_s']:.4f} s")


def sensitivity_cost(say, repeats: int, quick: bool) -> None:
    """All default bag-parameter sensitivities of one gas-bag crash run against one
    plain run and against the 2 x n plain runs of the central differences they replace,
    with the driver's exact corrector and with IDAS's own, side by side.  The ratio is
    the median of the rounds' own ratios over ``SENSITIVITY_ROUNDS`` rounds: single
    rounds ranged over 2.5-5.4x on the 2-core machine of docs/performance.md, far wider
    than the margin the ratio is read against."""
    overrides = ["scenario.t_end_s=0.05"] if quick else []
    rounds_n = repeats if quick else max(repeats, SENSITIVITY_ROUNDS)
    for test in ((1,) if quick else (1, 2)):
        c = _crash(test, "design1", "gas", overrides)
        n = len(default_parameters(c, c.model()))
        simulate(c, solver="native")
        sensitivities(c)                               # builds the sensitivity library once
        timed = lambda result: (result.stats["wall_s"], result.stats)
        runs = {"plain run": lambda: timed(simulate(c, solver="native").result),
                "sensitivities": lambda: timed(sensitivities(c).run.result),
                "IDAS's corrector": lambda: timed(sensitivities(c, corrector="idas").run.result)}
        rounds = [{name: once() for name, once in runs.items()} for _ in range(rounds_n)]
        row = {name: (statistics.median(r[name][0] for r in rounds), rounds[-1][name][1])
               for name in runs}
        ratio = lambda name: [r[name][0] / r["plain run"][0] for r in rounds]
        say()
        say(f"sensitivities: crash test {test} design1 (gas), the {n} default bag parameters"
            + (" (to 0.05 s)" if quick else "") + f"; medians of {rounds_n}, the three in turn")
        for name, (wall, st) in row.items():
            say(f"  {name:20s} {wall:8.4f} s  {st['steps']:6d} steps  {st['residual_evals']:6d} "
                f"residual evals  {st.get('sens_newton_iters', 0):6d} sensitivity iterations")
        sens, idas = ratio("sensitivities"), ratio("IDAS's corrector")
        spread = f"rounds {min(sens):.2f}-{max(sens):.2f}; " if len(sens) > 1 else ""
        say(f"  sensitivities / plain: {statistics.median(sens):.2f}x, the median of the "
            f"rounds' ratios ({spread}target <= 3x; IDAS's corrector "
            f"{statistics.median(idas):.2f}x);  central differences ({2 * n} plain "
            f"runs) / sensitivities: {2 * n * row['plain run'][0] / row['sensitivities'][0]:.2f}x")


def sweep_throughput(say, repeats: int, quick: bool) -> None:
    """Runs per second of a sweep on 1 and 2 local processes and on a Dask LocalCluster
    (2 workers, its servers preloaded as sweep.CLUSTER_PRELOADS advises: crashdae
    imported, as the pool's forked workers have it, and Dask's diagnostics quietened),
    for the single bag and a crash case; worker start-up
    included.  The crash also runs a long sweep (sweep.NARROW_RECORD_ROWS rows: each row
    records only its columns' signals) on 2 processes, whose rate is read as the time
    of a 6,000-run Sobol study (issue's target: 10 minutes), and on Dask: the rate a
    long study keeps, where the workers' start-up weighs less than in 30 runs."""
    bag_rows = [[repr(float(y))] for y in np.linspace(0.45, 0.6, 8 if quick else 40)]
    crash_rows = [[repr(float(y))] for y in np.linspace(0.45, 0.6, 4 if quick else 30)]
    cases = (("bag design1", sweep.SweepSpec(str(MODELS / "airbags" / "design1.toml"),
                                             keys=["bag.semi_axis_y_m"], rows=bag_rows)),
             ("crash test 1 design1 (gas)", sweep.SweepSpec(
                 str(MODELS / "eh101.toml"), {"test": "1", "airbags": "design1"},
                 overrides=["scenario.t_end_s=0.05"] if quick else [],
                 keys=["airbag.bag.semi_axis_y_m"], rows=crash_rows)))
    rounds = repeats if quick else max(repeats, SWEEP_ROUNDS)   # a short sweep's rate moves by ~20%
    for title, spec in cases:
        say()
        say(f"sweep throughput: {title}, {len(spec.rows)} runs (native; each configuration "
            f"in a new process, worker start-up included, Dask's servers preloaded with "
            f"{sweep.WORKER_PRELOAD}; median of {rounds}, the configurations taking turns)")
        configs = {"1 process": {"workers": 1}, "2 processes": {"workers": 2},
                   "Dask LocalCluster, 2 workers": {"dask": 2}}
        rates, runs, busy = _interleaved_rates(spec, configs, rounds)
        for label, rate in rates.items():
            say(f"  {label:30s} {rate:8.2f} runs/s (workers busy with rows {busy[label]:.0%} "
                f"of the wall)")
        dask = "Dask LocalCluster, 2 workers"
        say(f"  2 processes / 1 process: {rates['2 processes'] / rates['1 process']:.2f}x;  "
            f"Dask / 2 processes: {_paired(runs, dask, '2 processes', rates)}")
        if title.startswith("crash") and not quick:
            _long_sweep(say, spec, repeats)


def _long_sweep(say, spec, repeats: int) -> None:
    """The crash's sweep of sweep.NARROW_RECORD_ROWS rows on 2 processes and on Dask."""
    n = sweep.NARROW_RECORD_ROWS
    long = replace(spec, rows=[[repr(float(y))] for y in np.linspace(0.45, 0.6, n)])
    # its library (fewer outputs recorded) compiled once, not timed
    simulate(long.case(), solver="native", only=list(long.results.values()))
    # 5 rounds in a full bench: single rounds' ratios spread by 0.3-0.6 (0.84-1.20 and
    # 0.87-1.49 in two runs of this section with 3 rounds)
    rates, runs, busy = _interleaved_rates(long, {"pool": {"workers": 2}, "dask": {"dask": 2}},
                                           2 * repeats - 1)
    say(f"  {f'2 processes, {n} runs':30s} {rates['pool']:8.2f} runs/s (rows record only "
        f"their columns' signals; busy {busy['pool']:.0%}): 6,000 runs in "
        f"{6000 / rates['pool'] / 60:.1f} min (target <= 10 min)")
    say(f"  {f'Dask, 2 workers, {n} runs':30s} {rates['dask']:8.2f} runs/s (busy "
        f"{busy['dask']:.0%}): Dask / 2 "
        f"processes {_paired(runs, 'dask', 'pool', rates)}")


def _interleaved_rates(spec, configs: dict, repeats: int) -> tuple[dict, dict, dict]:
    """The median rate of each configuration over ``repeats`` rounds, each round running
    every configuration once in turn (a slow spell of the machine falls on all), each
    configuration's rate in every round, and the median share of its workers' time
    spent in rows (``_sweep_rate_here``)."""
    runs = {label: [] for label in configs}
    busy = {label: [] for label in configs}
    for _ in range(repeats):
        for label, kw in configs.items():
            rate, in_rows = _sweep_rate(spec, **kw)
            runs[label].append(rate)
            busy[label].append(in_rows)
    median = lambda d: {label: statistics.median(v) for label, v in d.items()}
    return median(runs), runs, median(busy)


def _paired(runs: dict, num: str, den: str, rates: dict) -> str:
    """num / den as the median of the rounds' own ratios (each round runs both in turn, so
    a slow spell of the machine falls on both), the rounds' ratios, and the ratio of the
    two medians beside it."""
    ratios = [a / b for a, b in zip(runs[num], runs[den])]
    return (f"{statistics.median(ratios):.2f}x, the median of the rounds' ratios (target >= "
            f"0.9x; by round: {', '.join(f'{r:.2f}' for r in ratios)}; the ratio of the "
            f"medians {rates[num] / rates[den]:.2f}x)")


def _sweep_rate(spec, workers: int = 1, dask: int = 0) -> tuple[float, float]:
    """Runs per second of ``spec`` from an empty folder, timed in a new process (as
    `crashdae sweep` runs, and as a Dask worker starts): a pool forked from this one
    would inherit what the bench ran before it, the earlier configurations' rows
    included, and a Dask worker never does."""
    job = json.dumps({"spec": asdict(spec), "workers": workers, "dask": dask})
    done = subprocess.run([sys.executable, "-c", "from crashdae.workflows import bench; "
                           "bench.sweep_rate_from_stdin()"], input=job, capture_output=True,
                          text=True)
    if done.returncode:
        raise RuntimeError(f"bench sweep: {(done.stderr.strip().splitlines() or ['?'])[-1]}")
    rate, in_rows = done.stdout.split()[-2:]
    return float(rate), float(in_rows)


def sweep_rate_from_stdin() -> None:
    """The child of ``_sweep_rate``: its job as JSON on stdin, its rate on stdout."""
    job = json.loads(sys.stdin.read())
    print(*_sweep_rate_here(sweep.SweepSpec(**job["spec"]), job["workers"], job["dask"]))


def _sweep_rate_here(spec, workers: int, dask: int) -> tuple[float, float]:
    """Runs per second of ``spec`` from an empty folder, in this process, and the share
    of the workers' time spent in rows (the rows' own walls over workers x the sweep's
    wall): what the scheduler, start-up and waiting take is the rest.  A Dask cluster
    is started and stopped outside the timing (`crashdae sweep --scheduler` connects to
    one that outlives the sweep; stopping it took 0.19 s, 4% of a 30-row sweep); the
    pool is made and joined inside it, as `crashdae sweep --workers` does."""
    with tempfile.TemporaryDirectory() as tmp:
        if dask:
            from distributed import LocalCluster
            with LocalCluster(n_workers=dask, threads_per_worker=1, processes=True,
                              dashboard_address=None, **sweep.CLUSTER_PRELOADS) as cluster:
                wall = _timed_sweep(spec, tmp, scheduler=cluster.scheduler_address)
        else:
            wall = _timed_sweep(spec, tmp, workers=workers)
        in_rows = sum(float(r["wall_s"]) for r in sweep.read_runs(tmp))
        return len(spec.rows) / wall, in_rows / (max(workers, dask) * wall)


def _timed_sweep(spec, out: str, **where) -> float:
    """The wall time of one sweep into ``out``, its files summarised; no row may fail."""
    t0 = time.perf_counter()
    sweep.run(spec, out, progress=False, **where)
    counts = sweep.summarise(Path(out), spec)
    wall = time.perf_counter() - t0
    if counts["failed"]:
        raise RuntimeError(f"bench sweep: {counts['failed']} runs failed")
    return wall

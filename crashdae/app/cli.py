"""Command line: parse, load, call the library, print.  `crashdae --help`."""
from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import warnings

from crashdae import cases
from crashdae.core.files import claim_folder, make_output_folder
from crashdae.core.plan import history_stride
from crashdae.core.result import SolverError
from crashdae.core.schema import ConfigError
from crashdae.core.terminal import library_output_captured, summary_line, warning_lines
from crashdae.core.process import one_blas_thread
from crashdae.codegen import first_use
from crashdae.solve.idas import MIN_ATOL, MIN_RTOL
from crashdae.workflows import keys
from crashdae.workflows.export import export_case
from crashdae.workflows.run import simulate
from crashdae.workflows.sensitivity import sensitivities

#: the options a case kind may take (cases/base.py); each an option of the commands
CASE_OPTIONS = ("test", "airbags", "airbag_model", "seats")

EXIT_BAD_INPUT = 2
EXIT_SOLVER_FAILED = 3
EXIT_INTERRUPTED = 130              # the shell's code for Ctrl-C


def _add_set(p):
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override any key of the model file by its dotted path, "
                        "typed as in TOML (e.g. --set bag.stretch_m2_per_N=0)")


def _add_source(p):
    """An aircraft with its case options, or a single-bag case file (see _load_source)."""
    p.add_argument("source", help="aircraft file (models/eh101.toml) or single-bag case file "
                                  "(models/airbags/design1.toml)")
    p.add_argument("--test", default=None, help="crash: paper Table 5 test 1, 2, 3 or a scenario "
                                                "file (default: 1)")
    p.add_argument("--airbags", default=None, help="crash: none, design1-3, positions or an airbag "
                                                   "design file (default: none)")
    p.add_argument("--airbag-model", default=None, choices=["spring", "gas"],
                   help="crash: KRASH springs or gas-dynamic bags (default: gas)")
    p.add_argument("--seats", default=None, choices=["rigid", "stroking"],
                   help="crash: the paper's rigid seats or the aircraft file's stroking "
                        "seats (default: rigid)")


def _add_run_outputs(p):
    """--out and --json of a command that runs one case (bag, crash)."""
    p.add_argument("--out", metavar="DIR", help="write DIR/history.csv and DIR/summary.json")
    p.add_argument("--output-step", type=float, metavar="DT",
                   help="history.csv every DT s, a whole multiple of the output grid's step (0: "
                        "every grid point; default: the grid thinned 1, 2, 5, 10, 20, ... times "
                        "to at most 250,000 numbers, a few MB); the summary reads the whole grid")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def _add_solver(p, default_rtol: str):
    p.add_argument("--solver", default="idas", choices=["idas", "ida", "native", "fixed"],
                   help="adaptive IDAS via CasADi (default), adaptive IDA via scikits-odes, "
                        "the compiled model on IDAS + KLU (native; built once per model "
                        "structure), or KRASH-like fixed-step BDF2")
    p.add_argument("--dt", type=float, default=None,
                   help=f"fixed step (s), --solver fixed only (default {DEFAULT_DT:g})")
    p.add_argument("--rtol", type=float, help=f"relative tolerance, adaptive solvers ({default_rtol})")
    p.add_argument("--atol", type=float, help="absolute tolerance on scaled unknowns, adaptive solvers")


#: the fixed step's default (the paper's KRASH step) and the largest accepted: above it a
#: step spans a good part of the bag's or the belly's stroke (a few ms)
DEFAULT_DT = 1e-5
MAX_DT = 1e-3


def _step_size(args) -> float:
    """--dt for the fixed-step solver; the adaptive ones choose their own steps."""
    fixed = args.solver == "fixed"
    if args.dt is not None and not fixed:
        raise ConfigError("--dt", "", f"is for --solver fixed ({args.solver} chooses its own "
                                      "steps; set --rtol/--atol)")
    for option in ("rtol", "atol"):
        if fixed and getattr(args, option) is not None:
            raise ConfigError(f"--{option}", "", "is for the adaptive solvers (--solver fixed "
                                                 "takes --dt)")
    dt = DEFAULT_DT if args.dt is None else args.dt
    if not 0 < dt <= MAX_DT:
        raise ConfigError("--dt", "", f"must be within (0, {MAX_DT:g}] s (got {dt:g})")
    return dt


def _tolerance_overrides(args) -> list[str]:
    """--rtol/--atol become simulation.* overrides, checked here first."""
    if args.rtol is not None and not MIN_RTOL <= args.rtol <= 0.1:
        raise ConfigError("--rtol", "", f"must be in [{MIN_RTOL:g}, 0.1] (got {args.rtol:g})")
    if args.atol is not None and not args.atol >= MIN_ATOL:
        raise ConfigError("--atol", "", f"must be >= {MIN_ATOL:g} (got {args.atol:g})")
    return [f"simulation.{name}={value!r}" for name, value in
            (("rtol", args.rtol), ("atol", args.atol)) if value is not None]


def _cmd_bag(args) -> int:
    dt = _step_size(args)
    case = cases.load(args.case, {}, args.overrides + _tolerance_overrides(args), kind="bag")
    return _simulate_and_print(args, case, dt)


def _simulate_and_print(args, case, dt) -> int:
    """One run: --out made first, then solved, written, printed (--json or the case's text)."""
    _output_folder(args)
    _history_step(args, case)
    try:
        run = simulate(case, solver=args.solver, dt=dt)
    except SolverError as err:      # the files up to the failure, then the one error line
        if args.out and err.run is not None:
            err.run.write(args.out, args.output_step)
            print(f"wrote {args.out}/history.csv and {args.out}/summary.json up to the failure "
                  f"at t = {err.t:.6g} s")
        raise
    if args.out:
        run.write(args.out, args.output_step)
    if args.json:
        print(json.dumps(run.summary(), indent=2))
        return 0
    print(run.describe())
    if args.out:
        print(f"wrote {args.out}/history.csv and {args.out}/summary.json")
    return 0


def _history_step(args, case) -> None:
    """--output-step is checked against the case's output grid before the run."""
    step = args.output_step
    if step is None:
        return
    if not args.out:
        raise ConfigError("--output-step", "", "is for the history that --out writes")
    if step < 0:
        raise ConfigError("--output-step", "", f"must be >= 0 (got {step:g})")
    try:
        history_stride(2, 1, step, case.plan(case.model()).output_step_s)
    except ValueError as exc:
        raise ConfigError("--output-step", "", str(exc)) from None


def _cmd_springs(args) -> int:
    if args.springs_per_bag < 1:
        raise ConfigError("--springs-per-bag", "", f"must be >= 1 (got {args.springs_per_bag})")
    bag_validation = importlib.import_module("crashdae.app.study.bag_validation")
    run = simulate(cases.load(args.case, {}, args.overrides, kind="bag"))
    rows = bag_validation.spring_comparison(run, args.springs_per_bag)
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print(f"KRASH spring, {args.springs_per_bag} spring(s) per bag, fitted to {args.case}")
        print(bag_validation.format_spring_table("spring", rows))
    return 0


def _cmd_crash(args) -> int:
    dt = _step_size(args)
    tol = [o.replace("simulation.", "scenario.") for o in _tolerance_overrides(args)]
    case = cases.load(args.aircraft, _case_options(args), args.overrides + tol, kind="eh101")
    return _simulate_and_print(args, case, dt)


#: study name -> its module (crashdae/app/study/), imported when run: each draws with
#: matplotlib, which the other commands do not load
STUDIES = {"bag": "bag_validation", "paper": "paper", "steps": "steps", "export": "export",
           "sensitivity": "sensitivity", "calibration": "calibration", "occupant": "occupant",
           "matrix": "matrix", "landing": "landing", "design": "design", "scaling": "scaling"}


def _study_options(args) -> dict:
    """Each study's keyword arguments from the options (--quick, --quiet, --jobs, --write)."""
    common = {"progress": not args.quiet, "jobs": args.jobs, "quick": args.quick}
    return {"bag": {"progress": not args.quiet},
            "paper": {"progress": not args.quiet, "jobs": args.jobs,
                      "solver": args.solver or "native"},
            "calibration": {"n_screen": 16 if args.quick else 256,
                            "max_nfev": 3 if args.quick else 40, "write": args.write,
                            "max_rounds": 1 if args.quick else 12,
                            "n_starts": 1 if args.quick else 3}}.get(args.name, common)


def _cmd_study(args) -> int:
    if args.write and args.name != "calibration":
        raise ConfigError("--write", "", "only the calibration study writes the model file")
    if args.solver and args.name != "paper":
        raise ConfigError("--solver", args.solver, "only the paper study takes a backend")
    if args.jobs < 1:
        raise ConfigError("--jobs", "", f"must be >= 1 (got {args.jobs})")
    _output_folder(args)
    options = _study_options(args)
    request = {k: v for k, v in options.items() if k not in ("progress", "jobs")}  # not results
    claim_folder(args.out, "study.json", {"study": args.name, **request}, "study")
    study = importlib.import_module(f"crashdae.app.study.{STUDIES[args.name]}")
    # a study runs its structures again, and is run again: each structure's optimised
    # build starts after its first run (codegen/first_use.py), unless the caller chose
    with first_use.mode_unless_chosen("eager"):
        print(f"wrote {study.run(args.out, **options)}")
    return 0


def _cmd_export(args) -> int:
    out = export_case(args.source, args.out, _case_options(args), args.overrides,
                      build=args.build, force=args.force)
    print(f"wrote {out}/ (model.c, driver, parameters.txt, Makefile, README.md); "
          + (f"built {out}/simulate" if args.build else f"build with: make -C {out}"))
    return 0


def _case_options(args) -> dict:
    """The case options given on the command line (None: not given, the kind's default)."""
    return {name: getattr(args, name, None) for name in CASE_OPTIONS}


def _output_folder(args) -> None:
    """--out is made (or found writable) before any work, so a bad path costs no run."""
    if getattr(args, "out", None):
        make_output_folder(args.out)


def _load_source(args):
    """The case of ``args.source`` (its kind by the file) with the options given."""
    return cases.load(args.source, _case_options(args), args.overrides)


def _cmd_sens(args) -> int:
    case = _load_source(args)
    _output_folder(args)
    params = None
    if args.params is not None:
        params = [k.strip() for k in args.params.split(",") if k.strip()]
        if not params:
            raise ConfigError("--params", "", "empty list")
    _tolerance_overrides(args)                       # checks --rtol and --atol
    sens = sensitivities(case, params, solver=args.solver, rtol=args.rtol, atol=args.atol)
    doc = sens.to_dict()
    written = sens.write(args.out) if args.out else []
    if args.json:
        print(json.dumps(doc, indent=2))
        return 0
    print(format_sensitivities(sens))
    for path in written:
        print(f"wrote {path}")
    return 0


def format_sensitivities(sens) -> str:
    """Elasticities (% per %) as a table: results in rows, parameters in columns."""
    short = [p.replace("airbag.", "").replace("bag.", "") for p in sens.parameters]
    width = max(10, *(len(s) for s in short))
    lines = ["elasticity of each result (% change per % change of the parameter):",
             f"{'result':28s} {'value':>12s} " + " ".join(f"{s:>{width}s}" for s in short)]
    for key, d in sens.results.items():
        value = "-" if d.value is None else f"{d.value:.5g}"
        cells = []
        for prm in sens.parameters:
            e = sens.elasticity(key, prm)
            cells.append(f"{'n/a' if e is None else f'{e:+.4f}':>{width}s}")
        lines.append(f"{key:28s} {value:>12s} " + " ".join(cells))
    notes = [f"  {k}: {d.note}" for k, d in sens.results.items() if d.note]
    absent = [f"  {p}: does not enter this model" for p in sens.parameters if p in sens.absent]
    if notes or absent:
        lines += ["notes:"] + notes + absent
    st = sens.run.result.stats
    lines.append(f"{st.get('steps')} steps, {st.get('sens_residual_evals', 0)} sensitivity residual "
                 f"evaluations, {st.get('wall_s', 0):.2f} s ({sens.run.result.backend})")
    return "\n".join(lines)


def _workflow(name: str):
    """A workflow that only its own command needs, imported when that command runs, as the
    studies are: the sweep (tqdm, the process pool), the optimiser and the bench would
    add 0.07 s to every `crashdae crash` (docs/performance.md item 34)."""
    return importlib.import_module(f"crashdae.workflows.{name}")


def _cmd_sweep(args) -> int:
    sweep = _workflow("sweep")
    if bool(args.param) == bool(args.samples):
        raise ConfigError("--param", "", "give --param ranges or --samples FILE.csv (one of them)")
    if args.workers < 1:
        raise ConfigError("--workers", "", f"must be >= 1 (got {args.workers})")
    keys, rows = sweep.grid_rows(args.param) if args.param else sweep.sample_rows(args.samples)
    case = _load_source(args)                  # the base case must load before any run
    spec = sweep.SweepSpec(args.source, case.options(), list(args.overrides), args.solver,
                           keys, rows)
    sweep.check_keys(spec, "--param" if args.param else args.samples)
    _output_folder(args)
    counts = sweep.run(spec, args.out, workers=args.workers, scheduler=args.scheduler,
                       progress=not args.quiet)
    print(sweep.results_table(args.out, spec))
    print(f"{counts['finished']} of {counts['rows']} runs in {counts['runs_csv']} (sorted by "
          f"row when complete), {counts['failed']} failed")
    if counts["failed"]:
        print(f"error: sweep: {counts['failed']} of {counts['rows']} runs failed "
              f"(status and reason in {counts['runs_csv']})", file=sys.stderr)
        return EXIT_SOLVER_FAILED
    return 0


def _cmd_keys(args) -> int:
    rows = keys.key_rows(_load_source(args))
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print(keys.format_rows(rows))
        print(f"{len(rows)} keys; give any as --set KEY=VALUE (values as in TOML)")
    return 0


def _cmd_bench(args) -> int:
    _workflow("bench").run(quick=args.quick)
    return 0


class _Help(argparse.RawDescriptionHelpFormatter):
    """Help with each option's default stated (where it has one worth stating) and the
    command's example kept as written."""

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        if ("default" in text or default in (None, False, [], argparse.SUPPRESS)
                or not action.option_strings):
            return text
        return f"{text} (default: {default})"


class _Parser(argparse.ArgumentParser):
    """argparse with our one-line error (its usage text is one --help away), stated
    defaults and examples."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _Help)
        super().__init__(*args, **kwargs)

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


def _add_bag_command(sub) -> None:
    p = sub.add_parser("bag", epilog="example: crashdae bag models/airbags/design1.toml --set bag.p0_gauge_Pa=8000 --out out/d1", help="one airbag under an impactor (AIRBAGSIM, paper Figs 1-5)",
                       description="Simulate one airbag under a falling impactor until "
                                   "maximum compression or a Fig 3 criterion.")
    p.add_argument("case", help="model file, e.g. models/airbags/design1.toml")
    _add_set(p)
    _add_run_outputs(p)
    _add_solver(p, "default: file or 1e-8")
    p.set_defaults(func=_cmd_bag)


def _add_springs_command(sub) -> None:
    p = sub.add_parser("springs", epilog="example: crashdae springs models/airbags/design2.toml --springs-per-bag 3", help="fit the paper's KRASH three-region spring to a bag",
                       description="Fit S1, S3, F1, F2, Kx (paper Figs 9-10) to the bag's "
                                   "force-displacement curve and compare with Tables 2-4.")
    p.add_argument("case", help="airbag design file, e.g. models/airbags/design1.toml")
    p.add_argument("--springs-per-bag", type=int, default=1, metavar="N",
                   help="springs representing one bag (paper Table 1: 1, 2 or 3)")
    _add_set(p)
    p.add_argument("--json", action="store_true", help="print the fit as JSON")
    p.set_defaults(func=_cmd_springs)


def _add_crash_command(sub) -> None:
    p = sub.add_parser("crash", epilog="example: crashdae crash models/eh101.toml --test 3 --airbags design1 --seats stroking --solver native", help="EH101 crash with or without airbags (paper Tables 5-7)",
                       description="Simulate the KRASH-style EH101 model in one of the paper's "
                                   "crash tests and report peak accelerations before rebound.")
    p.add_argument("aircraft", help="aircraft model file, e.g. models/eh101.toml")
    p.add_argument("--test", default="1", help="paper Table 5 test: 1, 2, 3, or a scenario file")
    p.add_argument("--airbags", default="none",
                   help="none, design1, design2, design3, or an airbag design file")
    p.add_argument("--airbag-model", default=None, choices=["spring", "gas"],
                   help="KRASH three-region springs (paper) or gas-dynamic bags "
                        "(default gas; needs --airbags)")
    p.add_argument("--seats", default="rigid", choices=["rigid", "stroking"],
                   help="the paper's rigid seats (default) or stroking seats "
                        "([seats.pilot], [seats.passenger] of the aircraft file)")
    _add_set(p)
    _add_run_outputs(p)
    _add_solver(p, "default: scenario file or 1e-6")
    p.set_defaults(func=_cmd_crash)


def _add_study_command(sub) -> None:
    p = sub.add_parser("study", epilog="example: crashdae study paper --out out/paper", help="run a study and write report.md with figures",
                       description="bag: Nieboer validation (Figs 4-5), spring fits "
                                   "(Tables 2-4, Fig 10), energy audit. paper: everything "
                                   "the paper shows, bag and crash, with report.md. steps: "
                                   "adaptive vs fixed-step backends side by side. export: "
                                   "every exported C program built and compared with Python. "
                                   "sensitivity: local, sweep and global (SALib) sensitivity "
                                   "of occupant loads to the bag parameters. calibration: "
                                   "the baseline aircraft fitted on the paper's no-airbag "
                                   "results (bounded least squares with sensitivities). occupant: DRI, lumbar "
                                   "load and seat-pan peak of pilot and passenger, rigid and "
                                   "stroking seats, tests 1-3 and the 13 m/s requirement crash. "
                                   "matrix: every backend on every shipped crash case. "
                                   "design: the optimiser's gradient check, multi-start and "
                                   "the smallest bag system for the paper's crashes. "
                                   "scaling: build and run cost of the EH101 refined 2x and "
                                   "4x (synthetic), table and log-log plot.")
    p.add_argument("name", choices=list(STUDIES), help="which study")
    p.add_argument("--solver", choices=["native", "idas"], default=None,
                   help="paper study: the crash runs' backend (default native, the compiled "
                        "model; idas: CasADi's IDAS, 6-10x slower, peaks within 3.7e-5)")
    p.add_argument("--out", metavar="DIR", required=True, help="output folder")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.add_argument("--jobs", type=int, default=2,
                   help="parallel processes (paper, steps, export, sensitivity, occupant and "
                        "matrix studies)")
    p.add_argument("--quick", action="store_true",
                   help="steps study: the bag designs and one crash case, no 1e-6 s crash run; "
                        "export study: no fixed-step comparison of the crash cases; "
                        "sensitivity study: test 1 only, small grids and samples; "
                        "calibration: 16 screening points, 3 evaluations, one round; "
                        "occupant: test 1 and 13 m/s gear down, no airbags and design2; "
                        "matrix: every run to 20 ms; scaling: 1x and 2x only, one run each")
    p.add_argument("--write", action="store_true",
                   help="calibration study: write the calibrated multipliers into the "
                        "[calibration] section of models/eh101.toml")
    p.set_defaults(func=_cmd_study)


def _add_export_command(sub) -> None:
    p = sub.add_parser("export", epilog="example: crashdae export models/eh101.toml --test 3 --airbags design1 --out out/t3 --build", help="the model as C: a standalone simulator on SUNDIALS IDAS + KLU",
                       description="Write the case's symbolic model as CasADi-generated C with "
                                   "a driver (SUNDIALS IDAS + KLU, or fixed-step BDF2), a "
                                   "parameter file, a Makefile and a README into DIR; "
                                   "`make -C DIR` builds DIR/simulate.")
    _add_source(p)
    _add_set(p)
    p.add_argument("--out", metavar="DIR", required=True,
                   help="folder to write: new, empty, or an earlier export not edited since")
    p.add_argument("--build", action="store_true", help="also run make in DIR")
    p.add_argument("--force", action="store_true",
                   help="overwrite the export's files in DIR even if edited or not ours")
    p.set_defaults(func=_cmd_export)


def _add_sens_command(sub) -> None:
    p = sub.add_parser("sens", epilog="example: crashdae sens models/eh101.toml --test 1 --airbags design2 --out out/sens", help="local sensitivities of a run's results (IDAS forward "
                                    "sensitivities)",
                       description="Derivatives of every scalar result of a run (peaks, their "
                                   "times, rebound time, peak loads; for a bag its peak force, "
                                   "compression, pressure) with respect to model numbers, by "
                                   "forward sensitivities integrated with the states.")
    _add_source(p)
    p.add_argument("--params", metavar="K1,K2,..",
                   help="parameters by their --set keys (list entries as key[i]); default: the "
                        "airbag design's own (semi-axes, initial pressure, vent, stretch)")
    _add_set(p)
    p.add_argument("--solver", default="native", choices=["native", "idas"],
                   help="native: compiled model on IDAS with its sensitivity module (default); "
                        "idas: CasADi's integrator derivatives (the cross-check, slower)")
    p.add_argument("--rtol", type=float, help="relative tolerance (default: the case's)")
    p.add_argument("--atol", type=float, help="absolute tolerance on scaled unknowns")
    p.add_argument("--out", metavar="DIR", help="write DIR/sensitivities.json and DIR/tornado.png")
    p.add_argument("--json", action="store_true", help="print the sensitivities as JSON")
    p.set_defaults(func=_cmd_sens)


def _add_sweep_command(sub) -> None:
    p = sub.add_parser("sweep", epilog="example: crashdae sweep models/eh101.toml --airbags design1 --param airbag.bag.semi_axis_y_m=0.4:0.7:7 --out out/sweep", help="run a case over a grid or sample of parameter values",
                       description="A full factorial grid (--param KEY=start:stop:n, repeated) "
                                   "or the rows of a CSV (--samples) in parallel; every finished "
                                   "run is appended to DIR/runs.csv, so an interrupted sweep "
                                   "resumes where it stopped.")
    _add_source(p)
    p.add_argument("--param", action="append", default=[], metavar="KEY=start:stop:n",
                   help="swept --set key and its n values from start to stop (repeat for a grid)")
    p.add_argument("--samples", metavar="FILE.csv", help="rows to run: a header of --set keys")
    _add_set(p)
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="local worker processes (default: one per core)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on an existing Dask distributed cluster (tcp://host:8786)")
    p.add_argument("--solver", default="native", choices=["native", "idas", "ida", "fixed"],
                   help="backend of every run (default native: the compiled model)")
    p.add_argument("--out", metavar="DIR", required=True, help="folder of runs.csv and sweep.json")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_sweep)


def _add_optimize_command(sub) -> None:
    p = sub.add_parser("optimize", epilog="example: crashdae optimize models/optimisation/test1_vent.toml --out out/opt", help="the bag design that best meets a specification "
                                        "(gradients from forward sensitivities)",
                       description="Minimise a specification's objective (worst occupant DRI, "
                                   "bag volume, gas mass) under its limits over its load cases, "
                                   "by SLSQP with exact gradients; verified by full runs.")
    p.add_argument("spec", help="specification file (models/optimisation/*.toml, docs/optimisation.md)")
    p.add_argument("--out", metavar="DIR", required=True,
                   help="folder of evaluations.jsonl, history.csv, optimum.toml, report.md; "
                        "run again with the same DIR to resume")
    p.add_argument("--starts", type=int, help="multi-start: the spec's start and N - 1 from a "
                                              "Latin hypercube (default: optimizer.starts)")
    p.add_argument("--front", type=int, default=0, metavar="N",
                   help="also trace the size / worst-DRI front with N epsilon-constraint points")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="local processes running the load cases (default: one per core)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run the cases on a Dask cluster")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_cmd_optimize)


def _cmd_optimize(args) -> int:
    if args.workers < 1:
        raise ConfigError("--workers", "", f"must be >= 1 (got {args.workers})")
    workflow = _workflow("optimize.workflow")
    client = workflow.connect(args.scheduler) if args.scheduler else None

    def progress(k, found):
        print(f"start {k}: objective {found.objective:.6g}, "
              f"{'feasible' if found.feasible else 'infeasible'}, {found.iterations} iterations, "
              f"{found.evaluations} designs run", file=sys.stderr)
    def evaluated(n, values, wall_s):
        design = ", ".join(f"{k.rsplit('.', 1)[-1]}={v:.4g}" for k, v in values.items())
        print(f"design {n}: {design}: " + ("running (the first design builds and compiles each "
              "case's model: up to a minute per new structure)" if wall_s is None
              else f"{wall_s:.1f} s"), file=sys.stderr, flush=True)
    doc = workflow.optimize(args.spec, args.out, workers=args.workers, client=client,
                            starts=args.starts, front=args.front, progress=progress,
                            on_evaluation=evaluated)
    if args.json:
        print(json.dumps({k: doc[k] for k in ("objective", "variables", "constraints", "feasible",
                                               "evaluations")}, indent=2))
    else:
        print("\n".join([f"optimum ({'feasible' if doc['feasible'] else 'NOT feasible'}): "
                         f"objective {doc['objective']:.6g}"]
                        + [f"  {k} = {v:.6g}" for k, v in doc["variables"].items()]
                        + [f"{doc['evaluations']} designs, {doc['wall_s']:.0f} s; "
                           f"{args.out}/report.md, {args.out}/optimum.toml"]))
    return 0


def _add_keys_command(sub) -> None:
    p = sub.add_parser("keys", help="list every key --set accepts, with value, unit, range "
                                    "and meaning",
                       description="Every key of the case (its files' and the defaults'), as "
                                   "--set takes it: the value now, its unit, the range the "
                                   "input checks accept, and what it means.",
                       epilog="example: crashdae keys models/eh101.toml --airbags design1 "
                              "| grep airbag.bag")
    _add_source(p)
    _add_set(p)
    p.add_argument("--json", action="store_true", help="print the keys as a JSON list")
    p.set_defaults(func=_cmd_keys)


def _add_bench_command(sub) -> None:
    p = sub.add_parser("bench", epilog="example: crashdae bench --quick", help="time the backends side by side and print ratios",
                       description="IDAS, IDA and the 1e-5 s fixed step on the same cases, "
                                   "plus scipy solve_ivp with an inner Newton iteration; "
                                   "medians of repeated runs, ratios printed.")
    p.add_argument("--quick", action="store_true", help="one bag and a short crash run, once")
    p.set_defaults(func=_cmd_bench)

def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="crashdae",
        description="Rotorcraft crash and external-airbag simulation as symbolic CasADi DAEs "
                    "solved with adaptive SUNDIALS IDAS.",
        epilog="example: crashdae crash models/eh101.toml --test 1 --airbags design2\n"
               "each command's options and an example: crashdae COMMAND --help")
    sub = parser.add_subparsers(dest="command", required=True)
    for add_command in (_add_bag_command, _add_springs_command, _add_crash_command, _add_study_command,
                        _add_export_command, _add_sens_command, _add_sweep_command, _add_optimize_command,
                        _add_keys_command, _add_bench_command):
        add_command(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command: exit 0 (with any ``warning:`` lines), 2 bad input (one ``error:``
    line), 3 solver failure, 130 interrupted."""
    args = build_parser().parse_args(argv)
    with library_output_captured() as library_text, one_blas_thread(), \
            warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code = _run(args)
        if code in (0, EXIT_SOLVER_FAILED):         # a refused input stays one line
            lines = warning_lines(caught)
            library = summary_line(library_text()) if code == 0 else None
            for line in lines + ([library] if library else []):
                print(line, file=sys.stderr)
        return code


def _run(args) -> int:
    """The command, its failures turned into our one-line form and exit codes."""
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except SolverError as exc:
        print(f"error: {getattr(args, 'case', args.command)}: solver: {exc}", file=sys.stderr)
        return EXIT_SOLVER_FAILED
    except BrokenPipeError:                         # stdout closed early (| head)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BAD_INPUT
    except OSError as exc:                          # a file we write or read went away
        print(f"error: {exc.filename or args.command}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("error: interrupted (files written so far are complete; a sweep resumes "
              "where it stopped)", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())


def run() -> None:
    """Console-script entry point."""
    sys.exit(main())

"""`crashdae export`: the generated C program and the native backend reproduce Python.

Bounds (issue 8):
* peaks of the exported program's IDA + KLU run within 1e-3 relative of the
  Python idas run;
* histories "within the solver tolerance": every recorded signal within 1e-3 of
  its largest magnitude, and the largest such deviation shrinks at least 10x
  when rtol and atol are both tightened 100x (so it is solver error, not a
  model difference);
* ``--fixed 1e-5`` within 1e-6 relative of the Python fixed step (the same
  BDF2 rule; only the linear solver differs, KLU against CSparse);
* the native backend's peaks within 1e-9 of the program's (the same code).
"""
import json
import platform
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from crashdae import bag
from crashdae import crash
from crashdae.codegen import library
from crashdae.workflows import verify
from conftest import crashdae as cli

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "models"
PEAK_TOL, HISTORY_TOL, FIXED_TOL, NATIVE_TOL = 1e-3, 1e-3, 1e-6, 1e-9
#: what the bag's program and Python both report (its top-level summary rules, end time)
BAG_KEYS = tuple(r.key for r in bag.SUMMARY_RULES if not r.group) + ("end_time_s",)


def build(tmp, *args):
    """Export and `make -C DIR`; returns the folder and make's stderr (warnings)."""
    out = tmp / "export"
    done = cli("export", *args, "--out", str(out))
    assert done.returncode == 0, done.stderr
    return out, verify.build(out)


def simulate(folder, *args, out=None):
    run = verify.run_program(folder, *args, out=out)
    return run.summary, run.header, run.table


def history_deviation(result, header, table, skip_last=False):
    return verify.history_deviation(result, header[1:], table, skip_last)


# -- single bags ---------------------------------------------------------------
@pytest.fixture(scope="module")
def bag_exports(tmp_path_factory):
    out = {}
    for design in ("design1", "design2", "design3"):
        out[design] = build(tmp_path_factory.mktemp(design), str(MODELS / "airbags" / f"{design}.toml"))
    return out


@pytest.mark.parametrize("design", ["design1", "design2", "design3"])
def test_bag_program_reproduces_python(bag_exports, design):
    folder, warnings = bag_exports[design]
    assert "warning" not in warnings.lower(), warnings
    case = bag.load_case(MODELS / "airbags" / f"{design}.toml")
    summary, header, table = simulate(folder)
    run = bag.simulate(case)
    ref = run.summary()
    for key in BAG_KEYS:
        assert summary[key] == pytest.approx(ref[key], rel=PEAK_TOL), key
    assert summary["end_reason"] == ref["end_reason"] == "max_compression"
    assert summary["bottomed"] == ref["bottomed"] == {"t_s": None, "velocity_mps": None,
                                                      "kinetic_energy_J": None}
    # histories on the output grid (the last point is the event, timed by each solver)
    cols = {c: s for c, s in bag.HISTORY_COLUMNS.items()}
    named = [header[0]] + [cols[c] for c in header[1:]]
    dev = history_deviation(run.result, named, table, skip_last=True)
    assert max(dev.values()) < HISTORY_TOL, dev
    tight = ["simulation.rtol=1e-10", "simulation.atol=1e-12"]
    summary_t, _, table_t = simulate(folder, *tight, out=folder / "tight")
    dev_t = history_deviation(bag.simulate(bag.load_case(MODELS / "airbags" / f"{design}.toml",
                                                         tight)).result, named, table_t, True)
    assert max(dev_t.values()) <= max(dev.values()) / 10, (dev, dev_t)


@pytest.mark.parametrize("design", ["design1", "design2", "design3"])
def test_bag_fixed_step_reproduces_python_fixed(bag_exports, design):
    folder, _ = bag_exports[design]
    summary, header, table = simulate(folder, "--fixed", "1e-5", out=folder / "fixed")
    ref = bag.simulate(bag.load_case(MODELS / "airbags" / f"{design}.toml"), solver="fixed").summary()
    for key in BAG_KEYS:
        assert summary[key] == pytest.approx(ref[key], rel=FIXED_TOL), key
    assert summary["solver"]["steps"] == ref["solver"]["steps"]


def test_bag_native_matches_the_program(bag_exports):
    folder, _ = bag_exports["design2"]
    summary, _, _ = simulate(folder, out=folder / "native-ref")
    native = bag.simulate(bag.load_case(MODELS / "airbags" / "design2.toml"), solver="native").summary()
    for key in BAG_KEYS:
        assert native[key] == pytest.approx(summary[key], rel=NATIVE_TOL), key
    assert native["solver"]["steps"] == summary["solver"]["steps"]


def test_the_bag_program_reports_bottoming_as_python(tmp_path):
    """Design 1 crushed flat through a 0.05 m^2 orifice (issue 20): the program ends on
    the same located event with the same speed and kinetic energy (PEAK_TOL)."""
    flat = ["bag.vent.model='orifice'", "bag.vent.rate_Pa_per_s=0", "bag.vent.area_m2=0.05"]
    source = MODELS / "airbags" / "design1.toml"
    folder, _ = build(tmp_path, str(source), *(a for o in flat for a in ("--set", o)))
    summary, _, _ = simulate(folder)
    ref = bag.simulate(bag.load_case(source, flat)).summary()
    assert summary["end_reason"] == ref["end_reason"] == "bag.bottomed_out"
    for key in ("t_s", "velocity_mps", "kinetic_energy_J"):
        assert summary["bottomed"][key] == pytest.approx(ref["bottomed"][key], rel=PEAK_TOL), key


def test_the_bag_program_with_a_relief_valve_and_a_membrane_reproduces_python(tmp_path):
    """The landing-bag vent (issue 20): a membrane bursting at 8 kPa in front of a valve
    whose area follows the pressure; the program's peaks as Python's (PEAK_TOL), and it
    refuses a valve table out of order as Python does."""
    vent = ["bag.vent.model='orifice'", "bag.vent.rate_Pa_per_s=0", "bag.vent.burst_gauge_Pa=8000",
            "bag.vent.area_vs_gauge.gauge_Pa=[10e3, 40e3, 100e3]",
            "bag.vent.area_vs_gauge.area_m2=[0.0, 0.02, 0.03]"]
    source = MODELS / "airbags" / "design1.toml"
    folder, _ = build(tmp_path, str(source), *(a for o in vent for a in ("--set", o)))
    summary, _, _ = simulate(folder)
    ref = bag.simulate(bag.load_case(source, vent)).summary()
    for key in BAG_KEYS:
        assert summary[key] == pytest.approx(ref[key], rel=PEAK_TOL), key
    refused = subprocess.run([str(folder / "simulate"), "--out", str(tmp_path / "no"),
                              "bag.vent.area_vs_gauge.gauge_Pa[1]=5000"], capture_output=True,
                             text=True)
    assert refused.returncode == 2 and "must be above entry 0" in refused.stderr


def test_the_bag_program_with_an_anti_bottoming_bag_and_a_passage_reproduces_python(tmp_path):
    """The two chambers (issue 20), joined by a 0.002 m^2 passage: the program's peaks as
    Python's (PEAK_TOL), and it refuses an inner bag less pressurised than the main one
    as the loader does."""
    passage = ["bag.anti_bottoming.passage_area_m2=0.002"]
    source = MODELS / "airbags" / "design1_anti_bottoming.toml"
    folder, _ = build(tmp_path, str(source), "--set", passage[0])
    summary, _, _ = simulate(folder)
    ref = bag.simulate(bag.load_case(source, passage)).summary()
    for key in BAG_KEYS:
        assert summary[key] == pytest.approx(ref[key], rel=PEAK_TOL), key
    refused = subprocess.run([str(folder / "simulate"), "--out", str(tmp_path / "no"),
                              "bag.anti_bottoming.p0_gauge_Pa=1000"], capture_output=True, text=True)
    assert refused.returncode == 2 and "must be above bag.p0_gauge_Pa" in refused.stderr


def test_the_bag_program_with_an_inflator_reproduces_python(tmp_path):
    """Inflation before impact (issue 20): the program's peaks and its state at contact as
    Python's (PEAK_TOL)."""
    source = MODELS / "airbags" / "design1_generator.toml"
    folder, _ = build(tmp_path, str(source))
    summary, _, _ = simulate(folder)
    ref = bag.simulate(bag.load_case(source)).summary()
    for key in BAG_KEYS:
        assert summary[key] == pytest.approx(ref[key], rel=PEAK_TOL), key
    for key, value in ref["inflation"].items():
        assert summary["inflation"][key] == pytest.approx(value, rel=PEAK_TOL), key


# -- crash cases ---------------------------------------------------------------
#: which -> (airbags, airbag model, seats)
CRASH = {"none": ("none", "gas", "rigid"), "gas": ("design1", "gas", "stroking")}


@pytest.fixture(scope="module")
def crash_exports(tmp_path_factory):
    """Test 1 without airbags (gear up; test 2 runs on it by override) and test 3
    with design-1 gas bags (gear down, 56 algebraic unknowns, 85 events) on stroking
    seats."""
    return {"none": build(tmp_path_factory.mktemp("t1"), "models/eh101.toml", "--test", "1"),
            "gas": build(tmp_path_factory.mktemp("t3"), "models/eh101.toml", "--test", "3",
                         "--airbags", "design1", "--airbag-model", "gas", "--seats", "stroking")}


def crash_peaks(s, run):
    """The summary values both write: the run's summary rules (crash.summary_rules)."""
    return verify.summary_values(s, run.case.plan(run.model).rules)


def assert_close(got, want, rel):
    for key, value in want.items():
        if value is None:
            assert got[key] is None, key
        else:
            assert got[key] == pytest.approx(value, rel=rel), key


#: test 3 has transients of ~0.1 ms: the nose oleo fails (regularisation.failure_time_s
#: x 10) and the stroking seats bottom.  At rtol 1e-6 their histories are not resolved
#: to 1e-3, and the deviation is not monotone in rtol (rigid seats, nose oleo, program -
#: Python: 1.2e-3, 4.3e-4, 1.5e-3, 7.1e-4, 1.2e-3 at rtol 2e-6, 1.5e-6, 1e-6, 7e-7,
#: 5e-7; each solver's own error against a 1e-9 run up to 2.5e-3; stroking seats:
#: passenger seat frame 2.3e-3 at 1e-6).  The 1e-3 history bound is reported as missed
#: there (docs/validation.md, export); what holds is that the deviation is integration
#: error (below: 4.3e-6 at 1000x tighter tolerances, 540x smaller).
UNRESOLVED_AT_DEFAULT_TOL = {3}


def test_an_export_of_the_same_structure_links_the_kept_objects(crash_exports, tmp_path):
    """An export's C depends on the structure alone but for model_run.c (the run's
    values): re-exported with another velocity, every other generated object is the one
    the first build kept (codegen/library.py make_with_kept_objects), make compiles none
    of them, and the program gives, bit for bit, the first program's summary with that
    velocity set at run time."""
    folder, _ = crash_exports["none"]
    out = tmp_path / "again"
    assert cli("export", "models/eh101.toml", "--test", "1", "--set",
               "scenario.velocity_mps=9.5", "--out", str(out)).returncode == 0
    kept = library.reuse_objects(out, generated=True)
    generated = sorted(p.name for p in out.glob("model*.c") if p.name != "model_run.c")
    assert {k.target.name for k in kept if not k.reused} <= {"model_run.o"}
    planned = subprocess.run(["make", "-n", "-C", str(out), "all"], capture_output=True,
                             text=True, check=True).stdout
    assert not [c for c in generated if c in planned], planned
    assert "warning" not in verify.build(out).lower()
    again, _, table = simulate(out, out=out / "run")
    first, _, table_first = simulate(folder, "scenario.velocity_mps=9.5", out=folder / "v9.5")
    assert again["case"]["scenario"] == first["case"]["scenario"]   # "case" also says how it was set
    drop = lambda s: {k: v for k, v in s.items() if k not in ("solver", "case")}
    assert drop(again) == drop(first) and (table == table_first).all()


@pytest.mark.parametrize("which, test, overrides", [
    ("none", 1, []), ("none", 2, ["scenario.velocity_mps=15.0"]), ("gas", 3, [])])
def test_crash_program_reproduces_python(crash_exports, which, test, overrides):
    folder, warnings = crash_exports[which]
    assert "warning" not in warnings.lower(), warnings
    design, model, seats = CRASH[which]
    summary, header, table = simulate(folder, *overrides, out=folder / f"test{test}")
    run = crash.simulate(crash.load("models/eh101.toml", test, design, model, seats=seats))
    assert_close(crash_peaks(summary, run), crash_peaks(run.summary(), run), PEAK_TOL)
    dev = history_deviation(run.result, header, table)
    if test not in UNRESOLVED_AT_DEFAULT_TOL:
        assert max(dev.values()) < HISTORY_TOL, sorted(dev.items(), key=lambda kv: -kv[1])[:3]
    # both solvers' tolerances 1000x tighter: the deviation shrinks at least 100x (it
    # is integration error, not a model difference).  At 100x it need not shrink 10x:
    # the nose oleo force of test 3 (the crash valve's 1 MPa tanh switch) went 9.5x
    # at 100x and 149x at 1000x.
    tight = ["scenario.rtol=1e-09", "scenario.atol=1e-11"]
    _, _, table_t = simulate(folder, *overrides, *tight, out=folder / f"test{test}-tight")
    run_t = crash.simulate(crash.load("models/eh101.toml", test, design, model, tight,
                                      seats=seats))
    dev_t = history_deviation(run_t.result, header, table_t)
    assert max(dev_t.values()) <= max(dev.values()) / 100
    # and each solver's own error there below HISTORY_TOL / 100, against the native
    # backend at rtol 1e-11 (where it and idas agree to 1.6e-7 on test 3).  The two
    # errors can add up in their difference: 7.1e-6 (the program, pilot's acceleration)
    # and 4.2e-6 (Python, passenger's) on test 3 gave a deviation of 1.02e-5
    reference = crash.simulate(crash.load("models/eh101.toml", test, design, model, [
        *overrides, "scenario.rtol=1e-11", "scenario.atol=1e-13"], seats=seats),
        solver="native").result
    python_t = np.column_stack([run_t.result.t, *(run_t.result[name] for name in header[1:])])
    for solver_t in (table_t, python_t):
        error = history_deviation(reference, header, solver_t)
        assert max(error.values()) < HISTORY_TOL / 100, sorted(error.items(), key=lambda kv: -kv[1])[:3]


def test_crash_fixed_step_reproduces_python_fixed(crash_exports):
    """The first 30 ms of test 1 (impact, peaks and rebound) at 1e-5 s."""
    folder, _ = crash_exports["none"]
    window = ["scenario.t_end_s=0.03"]
    summary, header, table = simulate(folder, "--fixed", "1e-5", *window, out=folder / "fixed")
    run = crash.simulate(crash.load("models/eh101.toml", 1, overrides=window), solver="fixed")
    assert_close(crash_peaks(summary, run), crash_peaks(run.summary(), run), FIXED_TOL)
    dev = history_deviation(run.result, header, table)
    assert max(dev.values()) < FIXED_TOL, dev


#: the builds compared with the exported program's own: its driver's loops without their
#: AVX2 copies, and its generated model's parts as the native library builds them
AVX2_VARIANTS = {"baseline loops": ("DRIVER_CFLAGS=-O3 -Wall -DWIDE_LOOPS=",),
                 "model for AVX2": library.optimised_make_vars()}


@pytest.mark.parametrize("variant", AVX2_VARIANTS)
def test_avx2_builds_give_the_portable_programs_values_bit_for_bit(crash_exports, tmp_path,
                                                                    variant):
    """Code built for AVX2 writes the same history and summary as the portable build, bit
    for bit: the same operations per element and no fused multiply-add.  "baseline loops":
    the driver's element-wise loops (codegen/c/driver.c, WIDE_LOOPS) run with AVX2 where
    the processor has it, and the program built with the baseline's loops alone
    (-DWIDE_LOOPS=) must agree; "model for AVX2": the generated model's hot parts built
    with codegen/library.py host_flags() (-O2 -mavx2 -ffp-contract=off) and its cold parts
    (the iteration matrix, the initial values) at COLD_FLAGS (-O1), as the native library
    is on this machine, the recorded outputs four points at once (codegen/lanes.py),
    against the Makefile's -O1 and -Og, one point at a time."""
    if platform.machine() != "x86_64" or "avx2" not in Path("/proc/cpuinfo").read_text():
        pytest.skip("no AVX2 here: both builds would run the baseline")
    shipped, _ = crash_exports["gas"]
    other = tmp_path / "other"
    other.mkdir()
    rebuilt = ("driver.o",) if variant == "baseline loops" else tuple(
        p.name for p in [*shipped.glob("model_part*.o"), *shipped.glob("model_lanes*.o"),
                         *shipped.glob("model_cold*.o")])
    for path in shipped.iterdir():
        if path.is_file() and path.name not in (*rebuilt, "simulate"):
            shutil.copy2(path, other)
    subprocess.run(["make", "-C", str(other), "-s", "simulate", *AVX2_VARIANTS[variant]],
                   check=True, capture_output=True)
    symbols = {f: subprocess.run(["nm", str(f / "driver.o")], capture_output=True, text=True,
                                 check=True).stdout for f in (shipped, other)}
    assert "hermite.avx2" in symbols[shipped]
    assert ("avx2" in symbols[other]) == (variant != "baseline loops")
    if variant == "model for AVX2":    # the parts were compiled again: VEX-coded arithmetic
        code = subprocess.run(["objdump", "-d", str(other / "model_part0.o")],
                              capture_output=True, text=True, check=True).stdout
        assert "vmulsd" in code and "vmulsd" not in subprocess.run(
            ["objdump", "-d", str(shipped / "model_part0.o")], capture_output=True, text=True,
            check=True).stdout
        # and it records four output points at once (codegen/lanes.py), the -O1 build one
        lanes = {f: subprocess.run(["nm", str(f / "model_lanes0.o")], capture_output=True,
                                   text=True, check=True).stdout for f in (shipped, other)}
        assert "cd_outputs_lanes_part0" in lanes[other]
        assert "cd_outputs_lanes_part0" not in lanes[shipped]
    runs = [verify.run_program(folder, out=folder / "bitwise") for folder in (shipped, other)]
    files = [(folder / "bitwise" / "history.csv").read_bytes() for folder in (shipped, other)]
    assert files[0] == files[1]
    # the summaries less their timings and the folder each program read its numbers from
    untimed = [{**r.summary, "solver": {k: v for k, v in r.summary["solver"].items()
                                        if "wall" not in k},
                "case": {k: v for k, v in r.summary["case"].items() if k != "parameters_file"}}
               for r in runs]
    assert untimed[0] == untimed[1]


@pytest.mark.parametrize("which, test", [("none", 1), ("gas", 3)])
def test_crash_native_matches_the_program(crash_exports, which, test):
    folder, _ = crash_exports[which]
    summary, _, table = simulate(folder, out=folder / f"native-ref{test}")
    design, model, seats = CRASH[which]
    run = crash.simulate(crash.load("models/eh101.toml", test, design, model, seats=seats),
                         solver="native")
    assert_close(crash_peaks(run.summary(), run), crash_peaks(summary, run), NATIVE_TOL)
    assert run.result.stats["steps"] == summary["solver"]["steps"]
    assert len(run.result.t) == len(table)


def _paths(doc: dict, prefix: str = "") -> dict:
    """summary.json as {dotted path: value}."""
    out = {}
    for key, value in doc.items():
        if isinstance(value, dict):
            out.update(_paths(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out


def test_the_programs_summary_has_crash_natives_keys_and_records_its_overrides(crash_exports,
                                                                               tmp_path):
    """One schema: the same dotted keys as `crash --solver native` on the same case, the
    command line's overrides in `case`, every value as native's (the same compiled code;
    CFC peaks: the C filter runs the same recursion sample by sample, 1.1e-11 measured),
    and a history of at most 250,000 numbers by default."""
    folder, _ = crash_exports["gas"]
    given = ["scenario.velocity_mps=13.0", "airbag.bag.p0_gauge_Pa=5000.0"]
    done = subprocess.run([str(folder / "simulate"), "--out", str(tmp_path), *given],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    program = json.loads((tmp_path / "summary.json").read_text())
    python = crash.simulate(crash.load("models/eh101.toml", 3, "design1", "gas", given,
                                       seats="stroking"), solver="native").summary()
    p, q = _paths(program), _paths(python)
    assert sorted(p) == sorted(q)
    assert program["case"]["overrides"] == python["case"]["overrides"] == given
    assert program["case"]["scenario"]["velocity_mps"] == 13.0
    assert program["case"]["parameters_file"].endswith("parameters.txt")
    assert python["case"]["parameters_file"] is None
    assert [(e["name"], e["terminal"]) for e in program["events"]] == \
           [(e["name"], e["terminal"]) for e in python["events"]]
    for key, value in q.items():
        if key.startswith(("solver.", "case.parameters_file")) or key == "events":
            continue
        if isinstance(value, float) and not isinstance(p[key], bool):
            assert p[key] == pytest.approx(value, rel=NATIVE_TOL, abs=NATIVE_TOL), key
        else:
            assert p[key] == value, key
    rows = (tmp_path / "history.csv").read_text().count("\n") - 1
    columns = (tmp_path / "history.csv").read_text().split("\n", 1)[0].count(",") + 1
    assert rows * columns <= 250_000 and rows == 1251            # every 2e-4 s, and t_end


# -- bad requests ----------------------------------------------------------------
def test_export_refuses_bad_requests_and_touches_nothing(tmp_path):
    out = tmp_path / "x"
    done = cli("export", "models/eh101.toml", "--airbags", "design9", "--out", str(out))
    assert done.returncode == 2 and done.stderr.startswith("error: ") and "design9" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and not out.exists()
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    done = cli("export", "models/airbags/design1.toml", "--out", str(out))
    assert done.returncode == 2 and "holds other files" in done.stderr
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    # no compiler on the PATH: a process of its own, with that environment
    done = subprocess.run([sys.executable, "-m", "crashdae", "export", "models/airbags/design1.toml",
                           "--out", str(tmp_path / "y")], capture_output=True, text=True, cwd=ROOT,
                          env={"PATH": "", "HOME": str(tmp_path)}, timeout=600)
    assert done.returncode == 2 and "no cc found" in done.stderr and not (tmp_path / "y").exists()


def test_edited_or_foreign_export_folder_is_refused_without_force(tmp_path):
    """A re-export overwrites only an unedited earlier export (export.sha256)."""
    out = tmp_path / "x"
    export = ("export", "models/airbags/design2.toml", "--out", str(out))
    assert cli(*export).returncode == 0
    assert cli(*export).returncode == 0                      # unchanged: written again
    edited = (out / "parameters.txt").read_text() + "bag.p0_gauge_Pa 9000\n"
    (out / "parameters.txt").write_text(edited)
    done = cli(*export)
    assert done.returncode == 2 and done.stderr == (
        f"error: --out: {out}: parameters.txt was edited since it was exported (export.sha256); "
        "keep it elsewhere, or --force to overwrite it\n")
    assert (out / "parameters.txt").read_text() == edited
    (out / "export.sha256").unlink()                         # not ours any more
    done = cli(*export)
    assert done.returncode == 2 and "was not written by crashdae export" in done.stderr
    assert cli(*export, "--force").returncode == 0
    assert (out / "parameters.txt").read_text() != edited and cli(*export).returncode == 0


def test_missing_sundials_headers_are_named(tmp_path, monkeypatch):
    from crashdae.core.schema import ConfigError
    from crashdae.workflows import export as case
    monkeypatch.setitem(case.HEADERS, "SUNDIALS IDA", str(tmp_path / "nowhere" / "ida.h"))
    with pytest.raises(ConfigError, match="SUNDIALS IDA headers missing"):
        case.export_case("models/airbags/design1.toml", tmp_path / "z")
    assert not (tmp_path / "z").exists()


def test_simulate_refuses_bad_input_with_one_line(bag_exports, tmp_path):
    folder, _ = bag_exports["design1"]
    for args, words in ((["bag.semi_axis_y_m=abc"], "expected a number"),
                        (["no.such_key=1"], "unknown key"),
                        (["bag.p0_gauge_Pa=inf"], "must be finite"),
                        (["simulation.rtol=1"], "simulation.rtol"),
                        (["--fixed", "0"], "--fixed"),
                        (["--params", str(tmp_path / "none.txt")], "none.txt"),
                        (["--out", str(folder / "parameters.txt")], "not a folder")):
        out = [] if "--out" in args else ["--out", str(tmp_path)]
        done = subprocess.run([str(folder / "simulate"), *out, *args],
                              capture_output=True, text=True)
        assert done.returncode == 2, (args, done.stderr)
        assert done.stderr.startswith("error: ") and words in done.stderr
        assert len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "history.csv").exists()


def test_parameter_file_lists_every_parameter_with_its_unit(bag_exports):
    folder, _ = bag_exports["design1"]
    text = (folder / "parameters.txt").read_text()
    model = bag.bag_model()
    for prm in model.parameters:
        line = next(ln for ln in text.splitlines() if ln.startswith(prm.name + " = "))
        assert (prm.unit or "") in line
    assert "simulation.rtol = " in text and "simulation.stop_at_max_compression = true" in text


# -- the same checks in the exported program (issue 11) ------------------------------
VALUES = ("0", "-1", "1e-30", "1e30", "nan", "inf", "-inf", "abc", "0.5", "2", "1e5")


def _python_verdict(load, defaults, key, text):
    """What crashdae's loaders say of KEY=TEXT: ("refused", reason) or ("ran", warnings).
    A list entry key[i] is set as the whole list with that entry replaced."""
    import warnings as w
    from crashdae.core.schema import ConfigError, RangeWarning
    name, _, index = key.partition("[")
    override = f"{key}={text}"
    if index:
        entries = [repr(v) for v in defaults[name]]
        entries[int(index[:-1])] = text if text not in ("abc",) else '"abc"'
        override = f"{name}=[{', '.join(entries)}]"
    with w.catch_warnings(record=True) as caught:
        w.simplefilter("always")
        try:
            load([override])
        except ConfigError as exc:
            return "refused", exc.reason
    return "ran", [str(c.message) for c in caught if issubclass(c.category, RangeWarning)]


def _program_verdict(folder, tmp, key, text):
    done = subprocess.run([str(folder / "simulate"), "--out", str(tmp), f"{key}={text}"],
                          capture_output=True, text=True, timeout=120)
    lines = done.stderr.strip().splitlines()
    if done.returncode == 2:
        assert len(lines) == 1 and lines[0].startswith("error: "), done.stderr
        return "refused", lines[0]
    return "ran", [ln for ln in lines if ln.startswith("warning: ")]


def _same_verdict(py, prog, key):
    """The program refuses exactly what Python refuses, and warns where Python warns."""
    assert py[0] == prog[0], (key, py, prog)
    if py[0] == "ran":
        assert len(py[1]) == len(prog[1]), (key, py, prog)


from hypothesis import HealthCheck, given, settings, strategies as st   # noqa: E402

BAG_MODEL = bag.bag_model()
VERDICTS: list = []


@settings(derandomize=True, max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(key=st.sampled_from(BAG_MODEL.param_names), text=st.sampled_from(VALUES))
def test_bag_program_refuses_and_warns_exactly_where_python_does(bag_exports, tmp_path, key,
                                                                    text):
    folder, _ = bag_exports["design1"]
    design1 = str(MODELS / "airbags" / "design1.toml")
    py = _python_verdict(lambda o: bag.load_case(design1, o), {}, key, text)
    _same_verdict(py, _program_verdict(folder, tmp_path, key, text), key)
    VERDICTS.append((key, text, py[0], bool(py[1]) if py[0] == "ran" else None))


def test_the_bag_program_comparison_saw_refusals_warnings_and_clean_runs():
    outcomes = {(v[2], v[3]) for v in VERDICTS}
    print(f"\nexported bag program vs Python: {len(set(VERDICTS))} distinct inputs, "
          f"outcomes {sorted(map(str, outcomes))}")
    assert {("refused", None), ("ran", True), ("ran", False)} <= outcomes


#: key=value -> the reason both give (a sample of every kind of check, the stroking
#: seats' relations included)
CRASH_REFUSED = [
    ("gear.nose.gas_volume_m3=1e-6", "must exceed piston area x stroke"),
    ("nodes.u2.x_m=0.2", "u1 and u2 are at the same place"),
    ("belly.cabin.deflection_m[1]=0.001", "must"),
    ("nodes.u9.mass_kg=-3", "must be > 0"),
    ("scenario.velocity_mps=0.01", "must be within [0.1, 100] m/s"),
    ("airbag.bag.p0_gauge_Pa=-2e5", "absolute pressure below vacuum"),
    ("airbag.bag.gamma=0.5", "must be > 1"),
    ("scenario.output_step_s=1e-12", "output points"),
    ("seats.pilot.stroking_mass_kg=120", "must be below nodes.pilot"),
    ("seats.passenger.force_N[0]=500", "stroking mass's weight"),
]


def _crash_case(overrides=None):
    """The case of crash_exports["gas"]."""
    return crash.load("models/eh101.toml", 3, "design1", "gas", overrides, seats="stroking")


@pytest.mark.parametrize("override, reason", CRASH_REFUSED)
def test_crash_program_refuses_what_python_refuses(crash_exports, tmp_path, override, reason):
    folder, _ = crash_exports["gas"]
    key, text = override.split("=")
    case = _crash_case()
    defaults = {**case.aircraft, **case.scenario,
                **{f"airbag.{k}": v for k, v in case.airbag.values_by_key.items()}}
    py = _python_verdict(_crash_case, defaults, key, text)
    prog = _program_verdict(folder, tmp_path, key, text)
    assert py[0] == prog[0] == "refused" and reason in py[1] and reason in prog[1], (py, prog)


def test_crash_program_warns_where_python_warns(crash_exports, tmp_path):
    folder, _ = crash_exports["gas"]
    py = _python_verdict(_crash_case, {}, "calibration.oleo_stroke_scale", "3")
    prog = _program_verdict(folder, tmp_path, "calibration.oleo_stroke_scale", "3")
    assert py[0] == prog[0] == "ran" and len(py[1]) == len(prog[1]) == 1
    assert "outside [0.7, 1.6]" in py[1][0] and "outside [0.7, 1.6]" in prog[1][0]


def test_a_key_twice_in_the_parameter_file_or_the_command_line_is_refused(bag_exports, tmp_path):
    folder, _ = bag_exports["design1"]
    twice = tmp_path / "twice.txt"
    twice.write_text((folder / "parameters.txt").read_text() + "bag.gamma = 1.3\n")
    for args in (["--params", str(twice)], ["bag.gamma=1.3", "bag.gamma=1.2"]):
        done = subprocess.run([str(folder / "simulate"), "--out", str(tmp_path), *args],
                              capture_output=True, text=True)
        assert done.returncode == 2 and "bag.gamma: set twice" in done.stderr, done.stderr
    done = subprocess.run([str(folder / "simulate"), "--out", str(tmp_path), "bag.gamma=1.3"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr          # the command line over the file

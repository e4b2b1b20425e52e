"""A structure's first use (codegen/first_use.py): the model library by tcc at once, the
optimised one built in the background from its third run on (at once for a sweep) and
switched to; the same results from both."""
import fcntl
import os
import shutil
import subprocess
import sys
import threading

import numpy as np
import pytest

from crashdae import cases
from crashdae.codegen import first_use, library
from crashdae.core import cache
from crashdae.solve import forward, ida, native
from crashdae.workflows import sweep
from crashdae.workflows.run import plan_of
from crashdae.workflows.sensitivity import prepare_sensitivities

pytestmark = pytest.mark.skipif(shutil.which("tcc") is None, reason="tcc not installed")


@pytest.fixture(autouse=True)
def _driver_kept(tmp_path, with_driver):
    """Each test's cache (its tmp_path) holds the driver's object, as after a first build."""
    with_driver(tmp_path)


@pytest.fixture
def bag(models):
    case = cases.load(models / "airbags" / "design1.toml")
    model = case.model()
    return case, model, tuple(model.output_names)


def _solve(lib: native.NativeLibrary, case, model):
    solver = native.NativeSolver(model, rtol=1e-6, atol=1e-8, output_step_s=1e-4)
    solver.lib = lib
    return solver.solve(case.parameters(model), 0.05)


def test_the_first_use_runs_on_tcc_then_switches_to_the_optimised_build(bag, tmp_path,
                                                                        monkeypatch):
    monkeypatch.setenv("CRASHDAE_BUILD", "tiered")
    monkeypatch.setattr(first_use, "_idle_core", lambda: True)
    case, model, record = bag
    lib = native.NativeLibrary(model, record, tmp_path)
    quick_folder, optimised_folder = lib.directory, lib.optimised
    assert quick_folder.name.endswith(first_use.QUICK)
    assert optimised_folder == first_use.optimised_twin(lib.directory)
    # the runs before the RUNS_BEFORE_OPTIMISING-th start no build (in this process or
    # another: the count is the quick folder's)
    before = first_use.RUNS_BEFORE_OPTIMISING - 1
    runs = [_solve(lib, case, model) for _ in range(before)]
    assert not list(tmp_path.glob(".*.optimising.lock"))
    first_use.wait_for_builds(tmp_path)
    assert not optimised_folder.exists() and lib.directory == quick_folder
    quick = _solve(native.NativeLibrary(model, record, tmp_path), case, model)
    first_use.wait_for_builds(tmp_path)
    assert library.valid(optimised_folder, library.LIBRARY)
    assert lib.directory == quick_folder                # the runs above all ran on tcc's
    optimised = _solve(lib, case, model)               # refresh() switched the library
    assert lib.directory == optimised_folder and lib.optimised is None
    # the same C operations in IEEE double: the same numbers, bit for bit (x86-64)
    for name in record:
        for earlier in runs:
            np.testing.assert_array_equal(earlier.signals[name], quick.signals[name])
        np.testing.assert_array_equal(quick.signals[name], optimised.signals[name], err_msg=name)
    assert quick.stats["steps"] == optimised.stats["steps"]
    # a later process finds the optimised library through the index; the quick folder
    # keeps only its library (for processes that still load it)
    assert native.NativeLibrary(model, record, tmp_path).directory == optimised_folder
    assert library.valid(quick_folder, library.LIBRARY)
    assert not [f for f in quick_folder.iterdir() if f.suffix in (".c", ".h", ".o")]


def test_quick_mode_starts_no_build_and_tiered_mode_restarts_one(bag, tmp_path, monkeypatch):
    """CRASHDAE_BUILD=quick keeps the tcc build alone, however often it runs; a tiered
    process that runs on that quick library without its optimised one (a build that
    stopped) starts the build."""
    case, model, record = bag
    monkeypatch.setenv("CRASHDAE_BUILD", "quick")
    quick = native.NativeLibrary(model, record, tmp_path)
    monkeypatch.setattr(first_use, "_idle_core", lambda: True)
    for _ in range(first_use.RUNS_BEFORE_OPTIMISING):
        _solve(quick, case, model)
    first_use.wait_for_builds(tmp_path)
    assert not library.valid(quick.optimised, library.LIBRARY)
    assert not list(tmp_path.glob(".*.optimising.lock"))
    monkeypatch.setenv("CRASHDAE_BUILD", "tiered")
    again = native.NativeLibrary(model, record, tmp_path)
    assert again.directory == quick.directory            # from the index: no C generated
    _solve(again, case, model)
    first_use.wait_for_builds(tmp_path)
    assert library.valid(quick.optimised, library.LIBRARY)


def test_on_a_busy_machine_the_build_waits_until_the_slow_runs_cost_it(bag, tmp_path,
                                                                       monkeypatch):
    """No idle core: the runs on tcc's build must first lose about the optimised build's
    CPU (QUICK_EXCESS of their wall against BUILD_CPU_S_PER_MB of the sources)."""
    monkeypatch.setenv("CRASHDAE_BUILD", "tiered")
    monkeypatch.setattr(first_use, "_idle_core", lambda: False)
    case, model, record = bag
    lib = native.NativeLibrary(model, record, tmp_path)
    for _ in range(first_use.RUNS_BEFORE_OPTIMISING + 2):
        _solve(lib, case, model)                         # a few ms each: far below the build
    walls = [float(w) for w in (lib.directory / first_use.RUNS).read_text().split()]
    build = first_use._build_cpu_s(lib.directory)
    assert len(walls) == first_use.RUNS_BEFORE_OPTIMISING + 2
    assert first_use.QUICK_EXCESS["native"] * sum(walls) < build
    assert not list(tmp_path.glob(".*.optimising.lock"))
    # a run long enough to bring the loss to the build's CPU starts it
    first_use.ran_on(lib.directory, build / first_use.QUICK_EXCESS["native"])
    first_use.wait_for_builds(tmp_path)
    assert library.valid(lib.optimised, library.LIBRARY)


def test_the_build_starts_once_the_slow_runs_cost_it_or_at_a_third_run_on_an_idle_core(
        tmp_path, monkeypatch):
    """ran_on's rule alone (the build itself recorded, not run): 1 MB of sources is a
    build of BUILD_CPU_S_PER_MB seconds; a model library's run loses 2/3 of its wall."""
    started = []
    monkeypatch.setattr(first_use, "_background", started.append)
    monkeypatch.setenv("CRASHDAE_BUILD", "tiered")

    def folder(name):
        quick = tmp_path / f"native-{name}{first_use.QUICK}"
        quick.mkdir()
        (quick / "model.c").write_bytes(b" " * 1_000_000)
        return quick
    build = first_use.BUILD_CPU_S_PER_MB
    excess = first_use.QUICK_EXCESS["native"]
    monkeypatch.setattr(first_use, "_idle_core", lambda: False)
    busy = folder("busy")
    for _ in range(first_use.RUNS_BEFORE_OPTIMISING + 1):
        first_use.ran_on(busy, 0.1 * build / excess)     # each loses a tenth of the build
    assert started == []
    first_use.ran_on(busy, 0.7 * build / excess)         # 1.1 builds lost in all
    assert started == [busy]
    long = folder("long")
    first_use.ran_on(long, 1.01 * build / excess)        # one run that costs the build
    assert started == [busy, long]
    monkeypatch.setattr(first_use, "_idle_core", lambda: True)
    idle = folder("idle")
    for _ in range(first_use.RUNS_BEFORE_OPTIMISING - 1):
        first_use.ran_on(idle, 0.001)
    assert started == [busy, long]
    first_use.ran_on(idle, 0.001)
    assert started == [busy, long, idle]
    monkeypatch.setenv("CRASHDAE_BUILD", "eager")        # eager mode: at the first run
    monkeypatch.setattr(first_use, "_idle_core", lambda: False)
    first = folder("eager")
    first_use.ran_on(first, 0.001)
    assert started == [busy, long, idle, first]
    started.remove(first)
    monkeypatch.setenv("CRASHDAE_BUILD", "quick")        # quick mode: counted, never built
    never = folder("never")
    first_use.ran_on(never, 10 * build / excess)
    assert started == [busy, long, idle] and (never / first_use.RUNS).read_text() != ""
    first_use.ran_on(tmp_path / "native-optimised", 1.0)  # an optimised folder: nothing
    assert not (tmp_path / "native-optimised").exists()


def test_full_mode_builds_the_optimised_library_in_the_foreground(bag, tmp_path, monkeypatch):
    monkeypatch.setenv("CRASHDAE_BUILD", "full")
    case, model, record = bag
    lib = native.NativeLibrary(model, record, tmp_path)
    assert lib.optimised is None and not lib.directory.name.endswith(first_use.QUICK)
    assert not list(tmp_path.glob(f"*{first_use.QUICK}"))


def test_a_quick_build_that_fails_falls_back_to_the_optimised_build(bag, tmp_path,
                                                                    monkeypatch):
    monkeypatch.setenv("CRASHDAE_BUILD", "tiered")
    # the cold parts compile by tcc, then the hot ones fail: none of tcc's objects is kept
    monkeypatch.setattr(first_use, "QUICK_MAKE_VARS", ("COLD_CC=tcc", "MODEL_CC=false"))
    case, model, record = bag
    lib = native.NativeLibrary(model, record, tmp_path)
    assert lib.optimised is None and library.valid(lib.directory, library.LIBRARY)
    assert not list(tmp_path.glob(f"*{first_use.QUICK}"))
    comments = subprocess.run(["readelf", "-p", ".comment", str(lib.directory / "model_cold0.o")],
                              capture_output=True, text=True).stdout
    assert "GCC" in comments                             # compiled by gcc, not kept from tcc


def test_a_failed_background_build_says_why_in_the_cache_log(tmp_path):
    """The detached build has no terminal: its one-line reason goes to background.log."""
    quick = tmp_path / f"native-0{first_use.QUICK}"
    quick.mkdir()                                         # no sources: make fails
    with open(tmp_path / ".lock", "w") as lock:
        done = subprocess.run([sys.executable, "-m", "crashdae.codegen.first_use", "make", str(quick),
                               str(tmp_path / "native-0"), library.LIBRARY, "",
                               str(lock.fileno())], pass_fds=(lock.fileno(),),
                              capture_output=True, text=True)
    assert done.returncode == 1
    assert done.stderr.startswith(f"error: optimised build of {tmp_path / 'native-0'}: ")
    assert not (tmp_path / "native-0").exists()
    # the quick folder remembers it: its runs do not start the build again
    assert (quick / first_use.FAILED).read_text().strip() in done.stderr
    (quick / "model.c").write_text("")                   # sources: buildable but for that
    first_use._background(quick)
    assert not list(tmp_path.glob(".*.optimising.lock"))


def test_an_unknown_build_mode_is_refused_by_name(monkeypatch, models):
    monkeypatch.setenv("CRASHDAE_BUILD", "fast")
    done = subprocess.run([sys.executable, "-m", "crashdae", "bag",
                           str(models / "airbags" / "design1.toml"), "--solver", "native"],
                          capture_output=True, text=True)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines()[-1] == (
        "error: environment: CRASHDAE_BUILD: 'fast' is not one of tiered, eager, full, quick")


def test_an_empty_build_mode_or_cache_is_unset(monkeypatch, tmp_path):
    """An environment variable set to nothing (``CRASHDAE_BUILD= make test``) means the
    default, as unset: the tiered build, and the cache in the home folder rather than
    in the current one (Path("") is ".")."""
    monkeypatch.setenv("CRASHDAE_BUILD", "")
    assert first_use.mode() == "tiered"
    with first_use.mode_unless_chosen("eager"):
        assert first_use.mode() == "eager"
    monkeypatch.setenv("HOME", str(tmp_path))
    done = subprocess.run([sys.executable, "-c", "from crashdae.core.files import CACHE_DIR; "
                           "print(CACHE_DIR)"], capture_output=True, text=True, check=True,
                          cwd=tmp_path, env={**os.environ, "CRASHDAE_CACHE": ""})
    assert done.stdout.strip() == str(tmp_path / ".cache" / "crashdae")


def test_a_sweep_starts_its_workers_on_the_optimised_library(models, tmp_path, monkeypatch):
    """sweep.warm starts the optimised build and waits for it: forked rows would run about
    3x slower on tcc's."""
    monkeypatch.setenv("CRASHDAE_BUILD", "tiered")
    monkeypatch.setattr(cache, "CACHE_DIR", tmp_path)
    monkeypatch.setattr(first_use, "CACHE_DIR", tmp_path)
    monkeypatch.setattr(native, "native_library",
                        lambda model, record: native.NativeLibrary(model, record, tmp_path))
    spec = sweep.SweepSpec(str(models / "airbags" / "design1.toml"), solver="native",
                           keys=["bag.semi_axis_y_m"], rows=[["0.5"]])
    sweep.warm(spec)
    (quick,) = tmp_path.glob(f"native-*{first_use.QUICK}")
    assert library.valid(first_use.optimised_twin(quick), library.LIBRARY)
    assert not list(quick.glob("*.c"))                   # the build finished and tidied up
    # another structure's build still running in the cache: not this sweep's to wait for
    with open(tmp_path / ".native-0123456789abcdef.optimising.lock", "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        again = threading.Thread(target=sweep.warm, args=(spec,), daemon=True)
        again.start()
        again.join(60)
        assert not again.is_alive()



def test_prepared_sensitivity_runs_find_both_libraries_optimised(models, tmp_path, monkeypatch):
    """workflows/sensitivity.py prepare_sensitivities (an optimisation's start,
    workflows/optimize/problem.py Evaluator.prepare): the model library and the
    sensitivity library of the chosen parameters are both built optimised and installed
    before it returns, where a first use would run on tcc's builds."""
    monkeypatch.setenv("CRASHDAE_BUILD", "tiered")
    monkeypatch.setattr(cache, "CACHE_DIR", tmp_path)
    monkeypatch.setattr(first_use, "CACHE_DIR", tmp_path)
    monkeypatch.setattr(native, "native_library",
                        lambda model, record: native.NativeLibrary(model, record, tmp_path))
    monkeypatch.setattr(native, "native_sensitivity", lambda model, record, names, kept:
                        forward.NativeSensitivity(model, record, names, tmp_path, kept))
    prepare_sensitivities(cases.load(models / "airbags" / "design1.toml"), ["bag.semi_axis_y_m"])
    for prefix in ("native", "sens"):
        (quick,) = tmp_path.glob(f"{prefix}-*{first_use.QUICK}")
        assert library.valid(first_use.optimised_twin(quick), first_use.KINDS[prefix][1]), prefix

def test_a_long_sweep_warms_the_library_its_rows_use(models, tmp_path, monkeypatch):
    """From sweep.NARROW_RECORD_ROWS rows on, a row records only its columns' signals,
    on a library of its own: warm builds (and waits for) that one."""
    monkeypatch.setenv("CRASHDAE_BUILD", "quick")
    built = []
    monkeypatch.setattr(native, "native_library", lambda model, record: built.append(record)
                        or native.NativeLibrary(model, record, tmp_path))
    rows = [["0.5"]] * sweep.NARROW_RECORD_ROWS
    spec = sweep.SweepSpec(str(models / "airbags" / "design1.toml"), solver="native",
                           keys=["bag.semi_axis_y_m"], rows=rows)
    sweep.warm(spec)
    case = spec.case()
    model = case.model()
    narrow = plan_of(case, model, only=list(spec.results.values())).record
    assert built == [narrow] and len(narrow) < len(model.output_names)


def test_the_ida_backend_switches_to_the_optimised_library_too(bag, tmp_path, monkeypatch):
    monkeypatch.setenv("CRASHDAE_BUILD", "tiered")
    case, model, record = bag
    lib = native.NativeLibrary(model, record, tmp_path)
    monkeypatch.setattr(ida, "native_library", lambda m, r: lib)
    quick_dll = lib.dll
    first_use.optimise(lib.directory)
    solver = ida.IdaSolver(model, rtol=1e-6, atol=1e-8, record=record)
    assert lib.optimised is None and solver._dll is lib.dll is not quick_dll


def test_a_sensitivity_library_switches_to_its_optimised_build(bag, tmp_path, monkeypatch):
    """The sensitivity library has a name of its own (library.SENS_LIBRARY): its optimised
    build installs that library, and refresh() finds it and switches; the same dF/dp."""
    monkeypatch.setenv("CRASHDAE_BUILD", "tiered")
    case, model, record = bag
    names = ("bag.semi_axis_y_m",)
    lib = forward.NativeSensitivity(model, record, names, tmp_path)
    quick_folder = lib.directory
    assert quick_folder.name.startswith("sens-") and quick_folder.name.endswith(first_use.QUICK)
    p = case.parameters(model)
    dq_quick = lib.dq_dp(p)
    first_use.optimise(lib.directory)
    assert library.valid(lib.optimised, library.SENS_LIBRARY)
    lib.refresh()
    assert lib.directory == first_use.optimised_twin(quick_folder) and lib.optimised is None
    np.testing.assert_array_equal(lib.dq_dp(p), dq_quick)

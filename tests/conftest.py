import io
import os
import shutil
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import dataclass
from pathlib import Path

import pytest

from crashdae import cases
from crashdae.app.cli import main
from crashdae.codegen import first_use
from crashdae.core.process import one_blas_thread
from crashdae.solve import native

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "models"

#: seconds each file took in a cold suite on 2 workers (2026-12-25, after the suite's
#: caches were given the driver's object; files under 5 s left out).  Used only to
#: order the files, longest first, for `make test`'s ``--dist loadfile
#: --no-loadscope-reorder``: handed out in xdist's default order (most tests first) the
#: calibration and matrix files came last, and one worker ran 31-43 s alone at the end.
#: A wrong figure costs balance, never a result.
FILE_SECONDS = {
    "test_export.py": 114, "test_optimize.py": 89, "test_calibration_fit.py": 52,
    "test_study.py": 38, "test_matrix.py": 29, "test_backends.py": 24,
    "test_positions.py": 18, "test_sensitivity.py": 17, "test_first_use.py": 17,
    "test_sweep.py": 14, "test_cli.py": 12, "test_lanes.py": 10, "test_cache.py": 10,
    "test_robustness.py": 9, "test_occupant.py": 9, "test_events.py": 9, "test_crash.py": 9,
    "test_keys.py": 5,
}


def pytest_collection_modifyitems(items):
    """The longest files first (a stable sort: a file's tests keep their order)."""
    items.sort(key=lambda item: -FILE_SECONDS.get(item.path.name, 0))


@pytest.fixture(autouse=True, scope="session")
def _one_blas_thread():
    """As every crashdae command runs (core/process.py): the suite's workers and the
    compilers they start share the cores without OpenBLAS threads spinning beside them."""
    with one_blas_thread():
        yield


@pytest.fixture
def models():
    return MODELS


@pytest.fixture(scope="session")
def compiled_driver(tmp_path_factory) -> Path:
    """The native driver's object, compiled once for the suite (a worker) in a cache of
    its own by a quick build of the single bag (codegen/library.py ``DRIVER_OBJECT``: the
    same for every structure, kept per cache)."""
    cache_dir = tmp_path_factory.mktemp("driver-cache")
    model = cases.load(MODELS / "airbags" / "design1.toml").model()
    with first_use.mode_unless_chosen("quick"):
        native.NativeLibrary(model, tuple(model.output_names), cache_dir)
    (driver,) = (cache_dir / "objects").glob("driver-*.o")
    return driver


@pytest.fixture
def with_driver(compiled_driver):
    """``with_driver(cache_dir)``: an empty cache given the driver's object, as a cache
    holds it after its first build; a test of a first build in a cache of its own then
    compiles its model alone, not the driver again (2.5-4 s of gcc each).  The test
    that a second structure links the driver its first build kept (tests/test_cache.py)
    starts from an empty cache."""
    def seed(cache_dir: Path) -> Path:
        (cache_dir / "objects").mkdir(parents=True, exist_ok=True)
        shutil.copyfile(compiled_driver, cache_dir / "objects" / compiled_driver.name)
        return cache_dir
    return seed


@dataclass
class Done:
    """What a command gave: exit code and the text of its two streams."""
    returncode: int
    stdout: str
    stderr: str


def crashdae(*args, cwd=None) -> Done:
    """`crashdae ARGS` run by the command line's own entry (app/cli.py ``main``) in this
    process, from ``cwd`` (default: the repository): its exit code, stdout and stderr,
    without a new Python for every call (0.7-0.9 s of process against 0.04 s for a
    warm `crashdae bag`).  What only a process of its own shows (the environment, a
    terminal, an interrupt, `python -m crashdae` itself) the tests start as one."""
    out, err, here = io.StringIO(), io.StringIO(), os.getcwd()
    try:
        os.chdir(cwd or ROOT)
        with redirect_stdout(out), redirect_stderr(err):
            try:
                code = main([str(a) for a in args])
            except SystemExit as exit_:               # argparse: --help, a bad option
                code = exit_.code if isinstance(exit_.code, int) else int(exit_.code is not None)
    finally:
        os.chdir(here)
    return Done(code, out.getvalue(), err.getvalue())


def assert_forward_matches_central_differences(make_case, prm, bound=0.01, rel_step=1e-4,
                                               tolerances=(1e-11, 1e-13), at_least=4):
    """Every result's forward sensitivity d/d``prm`` (workflows/sensitivity.py) against
    central differences of two solves at ``prm`` (1 +- rel_step): within ``bound``
    relative, plus the differences' own noise for results that barely move: a result is
    solved to about 100 rtol of itself (the global error of BDF against its local
    tolerance), which the difference quotient turns into
    100 rtol |value| / (2 rel_step prm) (an elasticity of 5e-6 at rtol 1e-11).
    ``make_case(changed)``: the case with ``changed`` = {} or {prm: value}."""
    from crashdae.workflows.sensitivity import sensitivities
    rtol, atol = tolerances
    sens = sensitivities(make_case({}), [prm], rtol=rtol, atol=atol)
    v = sens.values[prm]
    plus, minus = (sensitivities(make_case({prm: x}), [prm], rtol=rtol, atol=atol)
                   for x in (v * (1 + rel_step), v * (1 - rel_step)))
    compared = 0
    for key, d in sens.results.items():
        if d.value is None:
            continue
        fd = (plus.results[key].value - minus.results[key].value) / (2 * rel_step * v)
        an = sens.derivative(key, prm)
        assert an is not None, (key, d.note)
        noise = 100 * rtol * abs(d.value) / (2 * rel_step * abs(v))
        assert abs(an - fd) <= bound * abs(fd) + noise, (key, an, fd)
        compared += 1
    assert compared >= at_least

"""A structure's first use: the model library by tcc now, the optimised one once it runs again.

gcc needs 5-8 s of a 2-core machine for a crash structure's 3 MB of generated C at
the levels of ``codegen/c/Makefile``; tcc compiles all of it in 0.1-0.2 s, into
code that runs about 3x slower (a crash run 0.75-0.81 s against 0.26-0.28 s).  Both
evaluate the same C operations in IEEE double (no reassociation, no contraction on
x86-64), so the results are the same.  A first use therefore builds the model's
parts by tcc into ``<folder>.quick`` and runs at once.  Every run on a quick library
records itself in the folder (``RUNS``, any process).  Once the slower runs have cost
about the build's CPU, or from the third run on where a core is idle (``ran_on``), a
detached process (``python -m crashdae.codegen.first_use``) builds the optimised
library from the same sources, installs it as the cache folder with its index entry,
and the native backend switches to it at its next run (solve/native.py
``NativeLibrary.refresh``).  A short look at a structure (a run or two) so spends
none of gcc's 12-15 s of CPU, and on a busy machine (the test suite) a structure run
a few times does not take that CPU from the work that runs.  Background
builds of one cache run one at a time; a process that needs the optimised library
before a long job (a sweep, a calibration: workflows/run.py ``prepare``; an
optimisation, its sensitivity libraries too: workflows/sensitivity.py
``prepare_sensitivities``) starts its build at once and waits for it (``optimise``).

``CRASHDAE_BUILD`` chooses: ``tiered`` (the default, as above), ``eager`` (as tiered,
the optimised build started after the first run: a job that will run its structures
again, such as ``crashdae study``, which sets it unless the caller chose), ``full``
(the optimised build in the foreground, as without tcc) or ``quick`` (tcc only, no
background build: for a cache that serves one short job).
"""
from __future__ import annotations

import fcntl
import os
import shutil
import subprocess
import sys
import tempfile
from abc import ABC, abstractmethod
from contextlib import contextmanager
from pathlib import Path

from crashdae.codegen.library import (LIBRARY, MANIFEST, SENS_LIBRARY, build_library,
                                      compile_shared, describe, host_flags, indexed, install,
                                      one_builder, valid, write_index)
from crashdae.core.files import CACHE_DIR
from crashdae.core.schema import ConfigError
from crashdae.core.terminal import waiting

MODES = ("tiered", "eager", "full", "quick")
#: every generated part by tcc, unoptimised (the driver stays gcc's: it is kept compiled)
QUICK_MAKE_VARS = ("MODEL_CC=tcc", "COLD_CC=tcc", "DERIVED_CC=tcc",
                   "MODEL_CFLAGS=", "COLD_CFLAGS=", "DERIVED_CFLAGS=")
QUICK = ".quick"
#: runs on a quick library before an idle core starts its optimised build (a sweep starts
#: it at once): a look at one case or two builds nothing
RUNS_BEFORE_OPTIMISING = 3
#: what a run on a quick library loses against the optimised one, as a share of its wall,
#: by the folder's prefix: the model's code by tcc runs about 3x slower (a crash run 0.8
#: against 0.27 s); a sensitivity library's dF/dp by tcc adds 0.02-0.1 s to a 0.8 s run
QUICK_EXCESS = {"native": 2 / 3, "sens": 0.06}
#: the optimised build's CPU per MB of generated C (measured with the hot parts at -O1:
#: 11.4 s for a crash model's 3.1 MB, 4.2 s for a sensitivity library's 1.3 MB; at
#: -O2 with AVX2, codegen/library.py host_flags: 13.5-14.2 s for 3.0 MB, 7.1 s for 1.3 MB;
#: with the outputs' lanes, codegen/lanes.py, 12.7-13.0 s for 3.1 MB on a quiet machine)
BUILD_CPU_S_PER_MB = 5.0 if "-mavx2" in host_flags() else 3.5
#: in a quick folder: one line per run on its library (its solver wall, s), any process
RUNS = "runs"
#: in a quick folder: its optimised build failed (the reason; not started again)
FAILED = "optimise.failed"
#: how a library is built and what it is called, by its cache folder's prefix
#: (codegen/library.py)
KINDS = {"native": ("make", LIBRARY), "sens": ("shared", SENS_LIBRARY)}


def _build(kind: str, src: Path, library: str, cache_dir: Path, quick: bool) -> None:
    """``make`` (the model library: the exported Makefile) or ``shared`` (every C file of
    ``src``: the sensitivity library), by tcc (``quick``) or optimised."""
    if kind == "make":
        build_library(src, cache_dir, QUICK_MAKE_VARS if quick else ())
    else:
        compile_shared(src, library, quick)


def mode() -> str:
    """``CRASHDAE_BUILD``, ``tiered`` where it is unset or empty."""
    chosen = os.environ.get("CRASHDAE_BUILD") or "tiered"
    if chosen not in MODES:
        raise ConfigError("environment", "CRASHDAE_BUILD",
                          f"{chosen!r} is not one of {', '.join(MODES)}")
    return chosen


@contextmanager
def mode_unless_chosen(default: str):
    """``CRASHDAE_BUILD`` as ``default`` within (and in the processes started there),
    unless it is set (to a value: an empty one is unset)."""
    if os.environ.get("CRASHDAE_BUILD"):
        yield
        return
    os.environ["CRASHDAE_BUILD"] = default
    try:
        yield
    finally:
        os.environ.pop("CRASHDAE_BUILD", None)


def quick_twin(path: Path) -> Path:
    """The quick library's folder (or index entry) beside the optimised one's."""
    return path.with_name(path.name + QUICK)


def optimised_twin(folder: Path) -> Path | None:
    """The optimised library's folder of a quick one; None for an optimised folder."""
    return folder.with_name(folder.name[:-len(QUICK)]) if folder.name.endswith(QUICK) else None


def installed(folder: Path | None, library: str) -> bool:
    """``folder`` (an optimised twin, or None) holds its built library (a stat while not)."""
    return folder is not None and folder.is_dir() and valid(folder, library)


class Switching(ABC):
    """A loaded library that may be a quick one: ``directory`` (its folder) and
    ``optimised`` (its optimised twin, None once loaded) kept by ``_load(folder)``."""

    directory: Path
    optimised: Path | None

    def refresh(self) -> None:
        """Before a run: switch a quick library to the optimised one once its build is
        installed (a stat while it is not; the quick one stays mapped for whatever still
        points into it)."""
        if self.optimised is not None and installed(self.optimised, _kind(self.optimised)[1]):
            self._load(self.optimised)

    def ran(self, wall_s: float) -> None:
        """After a run of ``wall_s`` on this library: a quick one records it (its runs
        start the optimised build: ``ran_on``)."""
        if self.optimised is not None:
            ran_on(self.directory, wall_s)

    @abstractmethod
    def _load(self, folder: Path) -> None:
        """Load the library built in ``folder`` (each loader binds its own entry points)."""


class FirstUse:
    """``codegen/library.py`` ``cached_library``'s stand-in for a library that is not
    built yet, built the way of its folder's prefix (``KINDS``, ``_build``)."""

    def __init__(self, cache_dir: Path):
        self.cache_dir, self.mode = Path(cache_dir), mode()

    def indexed(self, index: Path | None, library: str) -> Path | None:
        """A quick folder built earlier (its runs start the optimised build: ``ran_on``)."""
        if self.mode == "full" or index is None:
            return None
        quick = indexed(quick_twin(index), library)
        return quick if quick is not None and _buildable(quick) else None

    def build(self, src: Path, target: Path, library: str, index: Path | None) -> Path | None:
        """Build ``src`` by tcc into ``target``'s quick folder (the caller holds
        ``target``'s lock); None (the caller builds the optimised one) in ``full`` mode,
        without tcc, or when tcc refuses the code."""
        if self.mode == "full" or shutil.which("tcc") is None:
            return None
        quick = quick_twin(target)
        if not (valid(quick, library) and _buildable(quick)):
            try:
                with waiting(f"compiling {describe(target)} by tcc (first use of this "
                             "structure; the optimised build follows if it runs again)"):
                    _build(_kind(target)[0], src, library, self.cache_dir, quick=True)
            except RuntimeError:                 # tcc refused the code: the optimised build
                for built in [*src.glob("*.o"), *src.glob("*.so")]:   # (make would keep them)
                    built.unlink()
                return None
            install(src, quick, library)
        if index is not None:
            write_index(quick_twin(index), quick)
        return quick


def ran_on(quick: Path | None, wall_s: float) -> None:
    """A run of ``wall_s`` on the quick library of folder ``quick`` (None, or an optimised
    folder: nothing to count).  In ``tiered`` mode its optimised build starts (unless it
    is built or being built) once the runs on the quick library have lost about the
    build's CPU (rent or buy: within 2x of the better choice whatever the number of runs
    still to come), or from its ``RUNS_BEFORE_OPTIMISING``-th run on when a core is idle,
    where the build's CPU costs nothing else; in ``eager`` mode at once."""
    if quick is None or not quick.name.endswith(QUICK):
        return
    try:
        with open(quick / RUNS, "a") as runs:
            runs.write(f"{wall_s:.4f}\n")
        walls = [float(w) for w in (quick / RUNS).read_text().split()]
    except (OSError, ValueError):                # the cache went away: nothing to build
        return
    chosen = mode()
    if chosen == "eager":
        _background(quick)
    elif chosen == "tiered":
        lost = QUICK_EXCESS[quick.name.split("-")[0]] * sum(walls)
        if lost >= _build_cpu_s(quick) or len(walls) >= RUNS_BEFORE_OPTIMISING and _idle_core():
            _background(quick)


def _idle_core() -> bool:
    """The machine has a core to spare: its load over the last minute a core below the
    cores this process may use (no load average known: not idle)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    try:
        return os.getloadavg()[0] <= (cores or 1) - 1
    except (OSError, AttributeError):
        return False


def _build_cpu_s(quick: Path) -> float:
    """The optimised build's CPU for the sources of ``quick`` (``BUILD_CPU_S_PER_MB``)."""
    return BUILD_CPU_S_PER_MB * sum(c.stat().st_size for c in quick.glob("*.c")) / 1e6


def optimise(*quick: Path | None) -> None:
    """Before a long job on the quick libraries of ``quick``: start their optimised builds
    now (those not built or being built) and wait until all are installed (not in
    ``quick`` mode; in ``full`` mode a quick library is one an earlier tiered process
    built)."""
    folders = [q for q in quick if q is not None and q.name.endswith(QUICK)]
    if mode() == "quick":
        return
    for folder in folders:
        _background(folder)
    for folder in folders:
        wait_for(optimised_twin(folder))


def _background(quick: Path) -> None:
    """Start the optimised build of the quick folder ``quick`` unless it is built or
    being built, its sources are gone, or it failed (``FAILED``: the reason is in the
    cache's background.log; delete the quick folder to try again)."""
    target = optimised_twin(quick)
    kind, library = _kind(target)
    if valid(target, library) or not _buildable(quick) or (quick / FAILED).exists():
        return
    with open(_running_lock(target), "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return                                   # another process builds it
        # the build inherits the locked file and holds the lock until it is done; the
        # shell that starts it exits at once (no child left for this process to reap)
        argv = [sys.executable, "-m", __name__, kind, str(quick), str(target), library,
                str(_index_of(quick) or ""), str(lock.fileno())]
        with open(target.parent / "background.log", "ab") as log:
            subprocess.run(["sh", "-c", '"$@" &', "sh", *argv], pass_fds=(lock.fileno(),),
                           start_new_session=True, stdin=subprocess.DEVNULL, stdout=log,
                           stderr=log, check=True)


def _kind(target: Path) -> tuple[str, str]:
    """How the library of the cache folder ``target`` is built, and its name (``KINDS``)."""
    return KINDS[target.name.split("-")[0]]


def _index_of(quick: Path) -> Path | None:
    """The index entry the optimised twin of ``quick`` is to be found by: the one whose
    quick twin names ``quick`` (none for a model without a structure digest)."""
    for entry in (quick.parent / "index").glob(f"*{QUICK}"):
        try:
            if entry.read_text().strip() == quick.name:
                return entry.with_name(entry.name[:-len(QUICK)])
        except OSError:
            continue
    return None


def _buildable(quick: Path) -> bool:
    """The quick folder still has its sources (they go once the optimised one is built)."""
    return any(quick.glob("*.c"))


def _running_lock(target: Path) -> Path:
    return target.with_name(f".{target.name}.optimising.lock")


def wait_for_builds(cache_dir: Path | None = None) -> None:
    """Until every optimised build running in ``cache_dir`` (the cache) is installed."""
    for path in sorted(Path(cache_dir or CACHE_DIR).glob(".*.optimising.lock")):
        _wait(path)


def wait_for(target: Path | None) -> None:
    """Until the optimised build of ``target`` (a quick library's ``optimised_twin``;
    None: nothing to wait for) is installed, if it is running (after the builds queued
    before it: one at a time per cache)."""
    if target is not None and _running_lock(target).exists():
        _wait(_running_lock(target))


def _wait(path: Path) -> None:
    with open(path, "a") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            with waiting("waiting for the optimised build of the model (first use of "
                         "this structure)"):
                fcntl.flock(lock, fcntl.LOCK_EX)


def build_optimised(kind: str, quick: Path, target: Path, library: str,
                    index: Path | None) -> None:
    """The background build: ``quick``'s sources by the Makefile's own compilers and
    levels, installed as ``target`` (one background build at a time per cache)."""
    cache_dir = target.parent
    with open(cache_dir / ".background.lock", "w") as queue:
        fcntl.flock(queue, fcntl.LOCK_EX)
        if not valid(target, library):
            with tempfile.TemporaryDirectory(dir=cache_dir) as tmp:
                src = Path(tmp) / "src"
                shutil.copytree(quick, src, ignore=shutil.ignore_patterns("*.o", "*.so", MANIFEST))
                _build(kind, src, library, cache_dir, quick=False)
                with one_builder(target):
                    if not valid(target, library):
                        install(src, target, library)
        write_index(index, target)
    # the quick folder keeps its library for processes that still load it, nothing else
    for path in quick.iterdir():
        if path.suffix in (".o", ".c", ".h"):
            path.unlink()


def main(argv: list[str]) -> int:
    kind, quick, target, library, index, fd = argv
    try:
        build_optimised(kind, Path(quick), Path(target), library, Path(index) if index else None)
    except (OSError, RuntimeError) as err:           # the cache went away, or gcc failed
        print(f"error: optimised build of {target}: {err}", file=sys.stderr)
        try:                                 # not tried again at every run on the quick one
            (Path(quick) / FAILED).write_text(f"{err}\n")
        except OSError:
            pass
        return 1
    finally:
        os.close(int(fd))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

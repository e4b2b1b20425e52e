"""Compiled libraries in the cache: found by structure, built once, checked on load.

A library's folder is named by the content of its generated sources and the
part that was compiled (``native-<sha1>``, ``sens-<sha1>``): a change of the
generated C builds a new one, an edit that leaves the C as it was does not.
``index/<part>-<key>`` maps a model's structure digest (``core/cache.py``)
to that folder, so a warm run finds its library without generating any C.
Every folder holds ``library.sha1``, the digest of the built library, written
before the folder appears (the build happens in a temporary folder renamed
into place); a folder whose library is missing or does not match it (a
truncated or interrupted copy) is rebuilt, an index entry naming one is
ignored.  A build holds a lock beside its folder, so that processes needing
the same library at once compile it once.

``objects/`` keeps the compiled objects that do not depend on the model (the
driver), named by the content of their sources and the compiler's version, so
that a new structure compiles only its own code.

An optimised build compiles the generated model's hot parts with ``host_flags()``:
AVX2 where this processor has it, and the seldom-called functions' parts at
``COLD_FLAGS``.  Those flags are part of every key and folder name, so that a
cache shared by machines of two kinds holds a library for each.
"""
from __future__ import annotations

import fcntl
import hashlib
import os
import platform
import re
import shutil
import subprocess
import tempfile
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path
from typing import Callable

from crashdae.core.files import CACHE_DIR, atomic_open, atomic_write_text
from crashdae.core.terminal import waiting

MANIFEST = "library.sha1"
#: the model library that the exported Makefile builds (solve/native.py loads it)
LIBRARY = "libcrashdae_model.so"
#: the sensitivity library (solve/forward.py loads it)
SENS_LIBRARY = "libcrashdae_sens.so"
#: what a build compiles, by its folder's prefix (the line shown while it compiles)
WHAT = {"native": "the model", "sens": "the model's sensitivity equations"}


@lru_cache(maxsize=1)
def host_flags() -> tuple[str, ...]:
    """The C compiler's flags for the generated model's hot parts (the residual, the
    outputs, the events) in an optimised build on this machine: -O2 with AVX2 on an
    x86-64 processor that has it, else -O1 (the exported Makefile's portable default).
    The values are the same bit for bit: without fused multiply-adds
    (-ffp-contract=off) each operation rounds as in the portable build, and vectorised
    IEEE arithmetic rounds as the scalar does (docs/performance.md item 49)."""
    try:
        cpu = Path("/proc/cpuinfo").read_text()
    except OSError:
        cpu = ""
    if platform.machine() == "x86_64" and re.search(r"^flags\s*:.*\bavx2\b", cpu, re.M):
        return ("-O2", "-mavx2", "-ffp-contract=off")
    return ("-O1",)


#: an optimised native library's flags for the parts of the functions a run calls seldom
#: (the exported Makefile's COLD_CFLAGS, -Og there): -O1, because a sensitivity run's
#: exact corrector (driver.c exact_solve) evaluates the iteration matrix at every step
#: (1,560 calls on test 1 besides a plain run's 240), and -O1's call takes 10.5 us
#: against -Og's 17 us, for about 1 s more of compiling (docs/performance.md item 64)
COLD_FLAGS = ("-O1",)


def optimised_make_vars() -> tuple[str, ...]:
    """The exported Makefile's variables for a native library's optimised build."""
    return (f"MODEL_CFLAGS={' '.join(host_flags())}", f"COLD_CFLAGS={' '.join(COLD_FLAGS)}")


def _flavoured(data: bytes) -> bytes:
    """``data`` with the optimised build's flags: what names a library built with them."""
    return " ".join(optimised_make_vars()).encode() + b"\0" + data


def _sha1(path: Path) -> str:
    return hashlib.sha1(path.read_bytes()).hexdigest()


def valid(folder: Path, library: str) -> bool:
    """The folder's library exists and matches the digest recorded at its build."""
    try:
        return (folder / MANIFEST).read_text().strip() == _sha1(folder / library)
    except OSError:
        return False


def cached_library(prefix: str, library: str, write: Callable[[Path], bytes],
                   build: Callable[[Path], None], key: str | None = None,
                   cache_dir: Path = CACHE_DIR, first_use=None) -> Path:
    """The cache folder holding a valid ``library``.

    ``write(src)`` writes the sources into ``src`` and returns the bytes that
    identify them; ``build(src)`` compiles ``src/library``.  With ``key``
    (from a structure digest) an indexed valid folder is used without calling
    ``write``.  ``first_use`` (codegen/first_use.py) may stand in for ``build``
    while the library is not built: it returns a quickly built folder, or None."""
    cache_dir = Path(cache_dir)
    key = key and hashlib.sha1(_flavoured(key.encode())).hexdigest()[:16]
    index = cache_dir / "index" / f"{prefix}-{key}" if key else None
    found = indexed(index, library)
    if found is not None:
        return found
    if first_use is not None and (quick := first_use.indexed(index, library)) is not None:
        return quick
    cache_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=cache_dir) as tmp:
        src = Path(tmp) / "src"
        src.mkdir()
        target = cache_dir / f"{prefix}-{hashlib.sha1(_flavoured(write(src))).hexdigest()[:16]}"
        with one_builder(target):
            if not valid(target, library):
                quick = first_use and first_use.build(src, target, library, index)
                if quick is not None:
                    return quick
                with waiting(f"compiling {describe(target)} for this structure (first use; "
                             f"cached in {target.parent})"):
                    build(src)
                install(src, target, library)
    write_index(index, target)
    return target


def indexed(index: Path | None, library: str) -> Path | None:
    """The valid folder that ``index`` names, if any."""
    if index is None:
        return None
    try:
        folder = index.parent.parent / index.read_text().strip()
    except OSError:
        return None
    return folder if valid(folder, library) else None


def write_index(index: Path | None, target: Path) -> None:
    if index is not None:
        index.parent.mkdir(exist_ok=True)
        atomic_write_text(index, target.name + "\n")


def describe(target: Path) -> str:
    """What the library of a cache folder holds, for the line shown while it compiles."""
    return WHAT.get(target.name.split("-")[0], "a library")


@contextmanager
def one_builder(target: Path):
    """Hold the lock of ``target``'s build: a process that needs a library another is
    building (test workers, a study's workers starting together) waits for it, then
    finds it valid, instead of compiling it a second time."""
    with open(target.parent / f".{target.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def install(src: Path, target: Path, library: str) -> None:
    """Make the built ``src`` the folder ``target``: its library's digest first, then
    one rename (a finished build or nothing).  The caller holds ``target``'s lock."""
    (src / MANIFEST).write_text(_sha1(src / library) + "\n")
    shutil.rmtree(target, ignore_errors=True)        # an invalid entry, if any
    try:
        src.rename(target)
    except OSError:
        if not valid(target, library):                 # another process finished first
            raise


@lru_cache(maxsize=1)
def _compiler_version() -> bytes:
    out = subprocess.run(["cc", "-dumpfullversion", "-dumpversion"], capture_output=True)
    return out.stdout


def _object_entry(src: Path, name: str, inputs: tuple[str, ...], cache_dir: Path) -> Path:
    digest = hashlib.sha1(_compiler_version())
    for source in inputs:
        digest.update(source.encode() + b"\0" + (src / source).read_bytes())
    return Path(cache_dir) / "objects" / f"{Path(name).stem}-{digest.hexdigest()[:16]}.o"


class KeptObject:
    """An object file kept in the cache for every build that compiles the same sources
    (codegen/library.py ``reuse_object``)."""

    def __init__(self, src: Path, name: str, entry: Path):
        self.target, self.entry = src / name, entry
        self.reused = entry.is_file()
        if self.reused:                # newer than its sources: make does not compile it
            shutil.copyfile(entry, self.target)
            os.utime(self.target)

    def keep(self) -> None:
        """After a successful build: keep the object compiled by it."""
        if not self.entry.is_file() and self.target.is_file():
            self.entry.parent.mkdir(parents=True, exist_ok=True)
            with atomic_open(self.entry, "wb") as fh:
                fh.write(self.target.read_bytes())

    def forget(self) -> None:
        """After a failed build with the kept object (a damaged entry): drop both, so
        that the next build compiles it."""
        self.entry.unlink(missing_ok=True)
        self.target.unlink(missing_ok=True)
        self.reused = False


def reuse_object(src: Path, name: str, inputs: tuple[str, ...],
                 cache_dir: Path = CACHE_DIR) -> KeptObject:
    """Before a build: the kept ``name`` (compiled from ``inputs``, files in ``src``),
    copied into ``src`` if the cache has it."""
    return KeptObject(src, name, _object_entry(src, name, inputs, cache_dir))


#: what an object of the exported Makefile may read besides its own source
MAKE_INPUTS = ("driver.h", "crashdae_model.h", "summary.h", "Makefile")
#: the driver's object and what it is compiled from: the same for every model structure
DRIVER_OBJECT = ("driver.o", ("driver.c", *MAKE_INPUTS))


def reuse_objects(src: Path, cache_dir: Path = CACHE_DIR, generated: bool = False) -> list:
    """Before a build with the exported Makefile in ``src``: the kept driver object and,
    with ``generated``, the kept objects of the generated model files (model*.c)."""
    objects = [reuse_object(src, *DRIVER_OBJECT, cache_dir)]
    if generated:
        objects += [reuse_object(src, c.with_suffix(".o").name, (c.name, *MAKE_INPUTS), cache_dir)
                    for c in sorted(src.glob("model*.c"))]
    return objects


def make_with_kept_objects(directory: Path, target: str, cache_dir: Path = CACHE_DIR,
                           make_vars: tuple = (), generated: bool = False):
    """``make target`` in ``directory`` (the exported Makefile) with the objects kept from
    earlier builds (``reuse_objects``); a build that fails with kept objects is run again
    without them (a damaged entry), and a good one keeps what it compiled.  An export
    keeps its ``generated`` objects too (built with the Makefile's own flags, no
    ``make_vars``: the key does not hold them): its C depends on the structure alone but for
    model_run.c (the run's values, 33 kB), so exporting another design or values of
    a structure builds in 0.9 s instead of 8.5 s; a native library, in a folder of its
    own per structure, keeps only the driver."""
    kept = reuse_objects(Path(directory), cache_dir, generated and not make_vars)
    make = ["make", "-C", str(directory), "-s", f"-j{os.cpu_count() or 1}", *make_vars, target]
    out = subprocess.run(make, capture_output=True, text=True)
    if out.returncode and any(k.reused for k in kept):
        for k in kept:
            if k.reused:
                k.forget()
        out = subprocess.run(make, capture_output=True, text=True)
    if not out.returncode:
        for k in kept:
            k.keep()
    return out


def build_library(directory: Path, cache_dir: Path = CACHE_DIR, make_vars: tuple = ()) -> None:
    """``make libcrashdae_model.so`` in ``directory`` with the exported Makefile, its hot
    parts compiled with ``host_flags()`` and its cold parts with ``COLD_FLAGS``
    (``make_vars`` such as ``COLD_CFLAGS=-Og`` come after them, and win); the driver's
    object is compiled once per cache (``make_with_kept_objects``)."""
    if shutil.which("make") is None or shutil.which("cc") is None:
        raise RuntimeError("the native backend needs make and a C compiler "
                           "(apt-get install make gcc)")
    out = make_with_kept_objects(Path(directory), LIBRARY, cache_dir,
                                 (*optimised_make_vars(), *make_vars))
    if out.returncode:
        raise RuntimeError(f"building the native model failed: {out.stderr.strip()[-800:]}")


def compile_shared(src: Path, library: str, quick: bool = False) -> None:
    """Every C file of ``src`` (a file and its parts, codegen/chunks.py) compiled side by
    side, then linked into ``src/library``: the cold parts by tcc where it is installed,
    the others with ``host_flags()``; ``quick``: all by tcc (codegen/first_use.py)."""
    if shutil.which("cc") is None:
        raise RuntimeError("the native backend needs a C compiler (apt-get install gcc)")
    sources = sorted(src.glob("*.c"))
    once = ["tcc"] if shutil.which("tcc") else ["cc", "-Og"]
    compiler = lambda s: once if quick or "_cold" in s.name else ["cc", *host_flags()]
    jobs = [subprocess.Popen([*compiler(s), "-fPIC", "-c", "-o", str(s.with_suffix(".o")), str(s)],
                             stderr=subprocess.PIPE, text=True) for s in sources]
    errors = [err for job in jobs for err in [job.communicate()[1]] if job.returncode]
    if not errors:
        out = subprocess.run(["cc", "-shared", "-Wl,-z,noexecstack", "-o", str(src / library),
                              *[str(s.with_suffix(".o")) for s in sources], "-lm"],
                             capture_output=True, text=True)
        errors = [out.stderr] if out.returncode else []
    if errors:
        raise RuntimeError(f"building {library} failed: {errors[0].strip()[-800:]}")

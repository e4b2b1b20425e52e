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
"""
from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import subprocess
import tempfile
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path
from typing import Callable

from crashdae.core.cache import CACHE_DIR
from crashdae.core.files import atomic_open, atomic_write_text
from crashdae.core.terminal import waiting

MANIFEST = "library.sha1"
#: what a build compiles, by its folder's prefix (the line shown while it compiles)
WHAT = {"native": "the model", "sens": "the model's sensitivity equations"}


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
                   cache_dir: Path = CACHE_DIR) -> Path:
    """The cache folder holding a valid ``library``.

    ``write(src)`` writes the sources into ``src`` and returns the bytes that
    identify them; ``build(src)`` compiles ``src/library``.  With ``key``
    (from a structure digest) an indexed valid folder is used without calling
    ``write``."""
    cache_dir = Path(cache_dir)
    index = cache_dir / "index" / f"{prefix}-{key}" if key else None
    if index is not None:
        try:
            folder = cache_dir / index.read_text().strip()
            if valid(folder, library):
                return folder
        except OSError:
            pass
    cache_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=cache_dir) as tmp:
        src = Path(tmp) / "src"
        src.mkdir()
        target = cache_dir / f"{prefix}-{hashlib.sha1(write(src)).hexdigest()[:16]}"
        with _one_builder(target):
            if not valid(target, library):
                _build_into(src, target, library, build)
    if index is not None:
        index.parent.mkdir(exist_ok=True)
        atomic_write_text(index, target.name + "\n")
    return target


@contextmanager
def _one_builder(target: Path):
    """Hold the lock of ``target``'s build: a process that needs a library another is
    building (test workers, a study's workers starting together) waits for it, then
    finds it valid, instead of compiling it a second time."""
    with open(target.parent / f".{target.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _build_into(src: Path, target: Path, library: str, build) -> None:
    what = WHAT.get(target.name.split("-")[0], "a library")
    with waiting(f"compiling {what} for this structure (first use; cached in {target.parent})"):
        build(src)
    (src / MANIFEST).write_text(_sha1(src / library) + "\n")
    shutil.rmtree(target, ignore_errors=True)        # an invalid entry, if any
    try:
        src.rename(target)                             # atomic: a finished build or nothing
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

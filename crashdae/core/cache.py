"""The on-disk cache of built models and compiled libraries, keyed by structure.

A model's symbolic DAE depends only on its case kind, its structure key (what
it is made of, never a parameter value) and crashdae's own source.  So
``structure_digest`` = sha1(kind, structure key, source digest, CasADi's
version) names it without building it, and a warm run finds both the pickled
model (``models/<digest>.pkl``) and its compiled library (``codegen/library.py``)
from that name alone.  Any edit of the packages that define models changes every
digest, so a stale entry is never found; a truncated or unreadable one is rebuilt, and a
cache that cannot be written is skipped (the run goes on without it).
"""
from __future__ import annotations

import gzip
import hashlib
import os
import pickle
import tempfile
from contextlib import nullcontext
from functools import lru_cache
from pathlib import Path
from typing import Callable

import casadi as ca

from crashdae.core.files import CACHE_DIR

PACKAGE_DIR = Path(__file__).resolve().parents[1]
#: the packages that decide a model and its generated C (solve/, workflows/ and app/
#: only use them)
MODEL_PACKAGES = ("core", "components", "cases", "analysis", "codegen")
SOURCE_SUFFIXES = (".py", ".c", ".h", ".md", "Makefile")


@lru_cache(maxsize=1)
def source_digest() -> str:
    """sha1 of the model packages' source files (path and content) and CasADi's version."""
    digest = hashlib.sha1(ca.__version__.encode())
    files = sorted(f for package in MODEL_PACKAGES for f in (PACKAGE_DIR / package).rglob("*")
                   if f.is_file() and f.name.endswith(SOURCE_SUFFIXES)
                   and "__pycache__" not in f.parts)
    for path in files:
        digest.update(str(path.relative_to(PACKAGE_DIR)).encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def structure_digest(kind: str, key) -> str:
    """The name of a model structure in the cache (``key`` must have a stable repr)."""
    return hashlib.sha1(f"{kind}\0{key!r}\0{source_digest()}".encode()).hexdigest()[:20]


def cached_model(kind: str, key, build: Callable[[], object], cache_dir: Path = CACHE_DIR):
    """The model of (kind, key): unpickled from the cache, or built and stored.

    The model gets ``structure_digest``, by which the native backend finds its
    library without generating C."""
    digest = structure_digest(kind, key)
    path = Path(cache_dir) / "models" / f"{digest}.pkl"
    model = load_pickle(path)
    if model is None:
        model = build()
        model.structure_digest = digest
        store_pickle(path, model)
    return model


def load_pickle(path: Path):
    """The object pickled at ``path`` (gzip-compressed where the name ends in .gz); None if
    there is none or it cannot be read (then the file goes: a truncated entry is written
    anew, not loaded)."""
    try:
        with (gzip.open if path.suffix == ".gz" else open)(path, "rb") as fh, \
                ca.global_unpickle_context():
            return pickle.load(fh)
    except FileNotFoundError:
        return None
    except Exception:            # truncated or from another CasADi: rebuild over it
        path.unlink(missing_ok=True)
        return None


def store_pickle(path: Path, obj) -> None:
    """Write atomically (temporary file, then rename), gzip-compressed at level 1 where the
    name ends in .gz; a full disk only skips the cache."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError:
        return
    try:
        with os.fdopen(fd, "wb") as raw, (
                gzip.GzipFile(fileobj=raw, mode="wb", compresslevel=1, mtime=0)
                if path.suffix == ".gz" else nullcontext(raw)) as fh, \
                ca.global_pickle_context():
            pickle.dump(obj, fh, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)
    except OSError:
        pass
    finally:
        Path(tmp).unlink(missing_ok=True)

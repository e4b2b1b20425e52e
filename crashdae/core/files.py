"""Writing result files so that a reader never sees a half-written one."""
from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

from crashdae.core.schema import ConfigError

#: the shipped model files (aircraft, airbag designs, impactors, scenarios)
MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
#: the cache of built models and compiled libraries (core/cache.py, codegen/library.py);
#: here, not in core/cache.py, so that a background build's process imports no CasADi.
#: ``CRASHDAE_CACHE`` set but empty counts as unset (not as the current folder)
CACHE_DIR = Path(os.environ.get("CRASHDAE_CACHE") or Path.home() / ".cache" / "crashdae")


def make_output_folder(path, option: str = "--out") -> Path:
    """The output folder, made if new; a path that is a file or cannot be made or written
    is refused up front (one line naming ``option``), before any run."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ConfigError(option, str(out), "exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(option, str(out), f"cannot make the folder: {exc.strerror}") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise ConfigError(option, str(out), "the folder is not writable")
    return out


def atomic_write_text(path, text: str) -> None:
    """Write to a temporary file beside ``path``, then rename it over ``path``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@contextmanager
def atomic_open(path, mode: str = "w", **kwargs):
    """``open`` on a temporary file beside ``path``, renamed over it only when the block
    ends without an exception: an interrupted writer leaves the old file, or none."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def claim_folder(out, name: str, request: dict, what: str) -> None:
    """``out`` holds the results of one request, stored as ``out/name`` (JSON): a
    different request is refused (naming ``what`` it holds) rather than mixed with, or
    written over, the earlier results; the same request may run again (resume)."""
    path = Path(out) / name
    if path.exists():
        try:
            earlier = json.loads(path.read_text())
        except ValueError:
            earlier = None
        if earlier != request:
            raise ConfigError("--out", str(out), f"holds the results of a different {what} "
                              f"({name} differs): give another folder")
        return
    atomic_write_text(path, json.dumps(request, indent=2) + "\n")

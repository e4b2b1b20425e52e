"""What reaches the terminal: our lines only.

The C libraries we call (SUNDIALS through scikits.odes and the native driver,
CasADi) print warnings and failure traces straight to file descriptor 2.  A
command runs with fd 2 pointed at a temporary file, and Python's ``sys.stderr``
(our messages, progress bars) at the real terminal; afterwards the libraries'
text is dropped when the command failed (our one-line error already states the
cause) and summarised in one ``warning:`` line when it succeeded.
"""
from __future__ import annotations

import os
import sys
import tempfile
import time
from contextlib import contextmanager


@contextmanager
def library_output_captured():
    """Yields a callable returning the text the libraries wrote to fd 2 so far."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):     # no real fd 2 (embedded use)
        yield lambda: ""
        return
    sink = tempfile.TemporaryFile(mode="w+b")
    old_stderr = sys.stderr
    try:
        fd = sys.stderr.fileno()
    except (OSError, ValueError, AttributeError):
        fd = None                   # a Python-level stream (a test's capture): leave it
    try:
        if fd == 2:
            sys.stderr = os.fdopen(os.dup(saved), "w", buffering=1, encoding="utf-8",
                                   errors="replace", closefd=True)
        os.dup2(sink.fileno(), 2)

        def captured() -> str:
            sink.flush()
            sink.seek(0)
            return sink.read().decode("utf-8", "replace")
        yield captured
    finally:
        try:
            sys.stderr.flush()
        finally:
            own = sys.stderr
            sys.stderr = old_stderr
            os.dup2(saved, 2)
            os.close(saved)
            if own is not old_stderr:
                own.close()
            sink.close()


def warning_lines(caught) -> list[str]:
    """Python warnings caught during a command, each once, as ``warning:`` lines: our
    own (range, cluster) as they are, any other (numpy, ...) with its category and our
    file."""
    lines = []
    for w in caught:
        if w.category.__module__.startswith("crashdae."):      # RangeWarning, ClusterWarning
            line = f"warning: {w.message}"
        else:
            where = os.path.relpath(w.filename, PACKAGE_ROOT) if w.filename else "?"
            text = str(w.message).splitlines()[0] if str(w.message) else ""
            line = f"warning: {w.category.__name__}: {text[:160]} ({where}:{w.lineno})"
        if line not in lines:
            lines.append(line)
    return lines


PACKAGE_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def summary_line(text: str) -> str | None:
    """One ``warning:`` line for what the libraries printed, or None."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if not lines:
        return None
    more = f" (and {len(lines) - 1} more lines)" if len(lines) > 1 else ""
    return f"warning: solver library: {lines[0][:160]}{more}"


def progress_shown() -> bool:
    """Progress lines go to a terminal: on when stderr is one, or as ``CRASHDAE_PROGRESS``
    (1 or 0) says (a script's or a test's stderr stays free of them by default)."""
    forced = os.environ.get("CRASHDAE_PROGRESS", "")
    if forced in ("0", "1"):
        return forced == "1"
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


@contextmanager
def waiting(what: str):
    """One line before a long wait (``what``) and its elapsed time after, on stderr."""
    shown = progress_shown()
    t0 = time.perf_counter()
    if shown:
        print(f"{what} ...", file=sys.stderr, flush=True)
    yield
    if shown:
        print(f"  done in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)

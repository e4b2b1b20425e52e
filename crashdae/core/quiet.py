"""Keep SUNDIALS' own C-level messages off the terminal.

IDAS prints its error text (in the scaled time of our chunks, which would
mislead) to the process's stdout/stderr, at the file descriptors and, through
CasADi's Python binding, at Python's sys.stdout/sys.stderr; the solver wrappers turn
the return flag into a SolverError with the real time instead.  The text is
kept and attached to the error for debugging.
"""
from __future__ import annotations

import os
import sys
import tempfile
from contextlib import contextmanager


@contextmanager
def captured_c_output():
    """Redirect file descriptors 1 and 2 to a temporary file; yields a list
    that receives the captured text on exit."""
    sys.stdout.flush()
    sys.stderr.flush()
    text: list[str] = []
    saved = [os.dup(1), os.dup(2)]
    streams = sys.stdout, sys.stderr
    with tempfile.TemporaryFile(mode="w+b") as sink:
        os.dup2(sink.fileno(), 1)
        os.dup2(sink.fileno(), 2)
        # CasADi's Python binding writes its messages (IDAS's error handler among them)
        # to Python's sys.stdout / sys.stderr, not to the file descriptors
        sys.stdout = sys.stderr = open(os.dup(sink.fileno()), "w", buffering=1,
                                       encoding="utf-8", errors="replace")
        try:
            yield text
        finally:
            sys.stdout.flush()
            sys.stdout.close()
            sys.stdout, sys.stderr = streams
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            sink.seek(0)
            text.append(sink.read().decode(errors="replace"))

"""Keep SUNDIALS' own C-level messages off the terminal.

IDAS prints its error text (in the scaled time of our chunks, which would
mislead) straight to the process's stdout/stderr; the solver wrappers turn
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
    with tempfile.TemporaryFile(mode="w+b") as sink:
        os.dup2(sink.fileno(), 1)
        os.dup2(sink.fileno(), 2)
        try:
            yield text
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            sink.seek(0)
            text.append(sink.read().decode(errors="replace"))

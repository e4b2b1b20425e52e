"""Minimal progress display on stderr for long jobs."""
from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, total: int, label: str, stream=sys.stderr, enabled: bool = True):
        self.total, self.label, self.stream, self.enabled = total, label, stream, enabled
        self.done, self.start = 0, time.perf_counter()

    def step(self, what: str) -> None:
        self.done += 1
        if self.enabled:
            elapsed = time.perf_counter() - self.start
            print(f"[{self.label} {self.done}/{self.total} {elapsed:6.1f} s] {what}",
                  file=self.stream, flush=True)

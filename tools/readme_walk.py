"""Walk the README as a newcomer would: run every command of its code blocks in a
checkout, twice (an empty model cache, then the warm one with out/ removed), and
tabulate each command's wall time beside what the README says of it.

    python tools/readme_walk.py CHECKOUT RESULTS.md [--skip WORD ...] [--timeout S]

Commands run from CHECKOUT with ``CRASHDAE_CACHE`` in a folder of their own; a
command ending with a ``--skip`` text is listed as not run.  Each line is written to
RESULTS.md as it finishes, so an interrupted walk keeps what it measured.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def readme_commands(readme: Path) -> list[tuple[str, str]]:
    """(command, its comment) of every command line in the README's shell code blocks
    (a block without a language); a comment-only line adds to the command above."""
    out, block, shell, pending = [], False, False, ""
    for line in readme.read_text().splitlines():
        if line.startswith("```"):
            block, shell = not block, not block and line.strip() == "```"
            continue
        if not shell or not line.strip():
            continue
        text = pending + line.strip()
        if text.endswith("\\"):
            pending = text[:-1] + " "
            continue
        pending = ""
        command, comment = (re.split(r"\s+#\s", " " + text, maxsplit=1) + [""])[:2]
        if not command.strip():                       # a comment line continues the last
            if out:
                out[-1] = (out[-1][0], f"{out[-1][1]} {comment.strip()}")
            continue
        out.append((command.strip(), comment.strip()))
    return out


def stated_time(comment: str) -> str:
    """What the README says the command takes (the parts of its comment with a time)."""
    found = re.findall(r"[^(;,]*\d[\d.\-]*\s*(?:min|s)\b[^);,]*", comment)
    return "; ".join(f.strip() for f in found) or "-"


def run_once(checkout: Path, command: str, cache: Path, timeout: float) -> tuple[str, float]:
    env = {**os.environ, "CRASHDAE_CACHE": str(cache)}
    t0 = time.perf_counter()
    try:
        done = subprocess.run(["bash", "-c", command], cwd=checkout, env=env, timeout=timeout,
                              capture_output=True, text=True)
        status = "ok" if done.returncode == 0 else f"exit {done.returncode}: " + (
            done.stderr.strip().splitlines() or ["?"])[-1][:120]
    except subprocess.TimeoutExpired:
        status = f"stopped after {timeout:.0f} s"
    return status, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkout", type=Path)
    ap.add_argument("results", type=Path)
    ap.add_argument("--skip", action="append", default=[], metavar="TEXT")
    ap.add_argument("--timeout", type=float, default=1800)
    args = ap.parse_args(argv)
    commands = readme_commands(args.checkout / "README.md")
    cache = Path(tempfile.mkdtemp(prefix="crashdae-walk-cache-"))
    rows = {c: {} for c, _ in commands}
    for label in ("cold", "warm"):
        shutil.rmtree(args.checkout / "out", ignore_errors=True)
        for command, comment in commands:
            if any(command.endswith(word) for word in args.skip):
                rows[command][label] = "not run"
                write_table(args.results, commands, rows)
                continue
            status, wall = run_once(args.checkout, command, cache, args.timeout)
            rows[command][label] = f"{wall:.1f} s" + ("" if status == "ok" else f" ({status})")
            print(f"{label}: {wall:7.1f} s  {status:10.10s}  {command}", file=sys.stderr, flush=True)
            write_table(args.results, commands, rows)
    shutil.rmtree(cache, ignore_errors=True)
    return 0


def write_table(path: Path, commands, rows) -> None:
    lines = ["| command | README says | cold cache | warm cache |", "|---|---|---|---|"]
    lines += [f"| `{c}` | {stated_time(comment)} | {rows[c].get('cold', '-')} | "
              f"{rows[c].get('warm', '-')} |" for c, comment in commands]
    path.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    sys.exit(main())

"""Generated C in pieces that a compiler digests quickly and side by side.

gcc's time on one function grows faster than the function's length (register
allocation and data-flow passes over one basic block of tens of thousands of
statements): the EH101's iteration matrix alone took 17 s at -O1.  With
CasADi's ``avoid_stack`` option every intermediate lives in the work vector
``w``, so each statement of a generated SX function stands alone and its body
can be cut between any two statements.  ``split_functions`` cuts every long one
into parts of ``CHUNK`` statements, called in order, and spreads the parts over
``PART_FILES`` extra files so that ``make -j`` compiles them at once.  The same
operations run in the same order: results are bitwise those of the uncut code.
Measured on the EH101 (test 1, gas bags, stroking seats; 2 cores): the native
library built in 8.5 s instead of 31 s, and a run took the same solver time.

The parts of a function called seldom (``cold``: the iteration matrix, initial
values) go to files of their own, ``<stem>_cold<k>.c``, which the Makefile
compiles with less optimisation: gcc spends its time where a run does.
"""
from __future__ import annotations

import re

#: statements per part: past a few hundred gcc's time per statement hardly falls
CHUNK = 400
#: files the parts are spread over (the Makefile names them: <stem>_part<k>.c), and the
#: files of the cold functions' parts (<stem>_cold<k>.c)
PART_FILES = 4
COLD_FILES = 2
EXPORTED = re.compile(r"^CASADI_SYMBOL_EXPORT int (\w+)\(.*\n  return (casadi_f\d+)\(", re.M)
SIGNATURE = re.compile(r"^static int (casadi_f\d+)\(const casadi_real\*\* arg, casadi_real\*\* res, "
                       r"casadi_int\* iw, casadi_real\* w, int mem\) \{$")
#: ``restrict``: a part's work vector overlaps none of its inputs and outputs, so the
#: compiler may keep intermediates in registers across the stores to ``res`` (without
#: it, the cut code ran 13% slower than CasADi's own)
_PART_ARGS = "(const casadi_real** arg, casadi_real** res, casadi_real* restrict w)"


def _cuttable(body: list[str]) -> bool:
    """Straight-line statements only: no blocks, no local declarations."""
    return body[-1].strip() == "return 0;" and not any(
        "{" in s or "}" in s or s.startswith(("  casadi_real ", "  casadi_int ")) for s in body)


def split_functions(code: str, stem: str, chunk: int = CHUNK, files: int = PART_FILES,
                    cold: tuple[str, ...] = ()) -> tuple[str, dict[str, str]]:
    """(the file with its long functions calling their parts, {part file: its code}):
    ``files`` files <stem>_part<k>.c, and with ``cold`` (exported names) COLD_FILES
    files <stem>_cold<k>.c holding those functions' parts."""
    lines = code.split("\n")
    first = next((i for i, s in enumerate(lines) if SIGNATURE.match(s)), len(lines))
    preamble = _declarations(lines[:first])
    cold_internal = {inner for name, inner in EXPORTED.findall(code) if name in cold}
    out, parts, i = [], {"part": [], "cold": []}, 0
    while i < len(lines):
        match = SIGNATURE.match(lines[i])
        if not match:
            out.append(lines[i])
            i += 1
            continue
        end = lines.index("}", i)
        body = lines[i + 1:end]
        if len(body) <= chunk or not _cuttable(body):
            out += lines[i:end + 1]
        else:
            group = parts["cold" if match.group(1) in cold_internal else "part"]
            names = _cut(match.group(1), body[:-1], stem, chunk, group)
            out += [f"void {n}{_PART_ARGS};" for n in names] + [lines[i]]
            out += [f"  {n}(arg, res, w);" for n in names] + ["  return 0;", "}"]
        i = end + 1
    spread = {f"{stem}_part{k}.c": text for k, text in
              enumerate(_spread(parts["part"], preamble, files))}
    if cold:
        spread.update({f"{stem}_cold{k}.c": text for k, text in
                       enumerate(_spread(parts["cold"], preamble, COLD_FILES))})
    return "\n".join(out), spread


def _declarations(preamble: list[str]) -> str:
    """What a part file needs of the preamble: the preprocessor lines and the static
    inline helpers, without the definitions the main file exports (casadi_copy, ...)
    or tables the parts do not read."""
    out, i = [], 0
    while i < len(preamble):
        line = preamble[i]
        if not line or line[0] in " #/*}" or line.startswith("extern"):
            out.append(line)
            i += 1
            continue
        end, depth = i, 0                        # a definition: to where its braces close
        while True:
            depth += preamble[end].count("{") - preamble[end].count("}")
            if depth == 0 and ("}" in preamble[end] or preamble[end].rstrip().endswith(";")):
                break
            end += 1
        if line.startswith("static inline"):
            out += preamble[i:end + 1]
        i = end + 1
    return "\n".join(out)


def _cut(function: str, statements: list[str], stem: str, chunk: int, parts: list) -> list[str]:
    """Append (name, code) of each part of ``function`` to ``parts``; their names."""
    names = []
    for k in range(0, len(statements), chunk):
        name = f"{stem}_{function}_part{k // chunk}"
        parts.append((name, "\n".join([f"void {name}{_PART_ARGS} {{",
                                       *statements[k:k + chunk], "}"])))
        names.append(name)
    return names


def _spread(parts: list, preamble: str, files: int) -> list[str]:
    """The parts over ``files`` files of about equal length, each after the preamble
    (CasADi's helpers and macros: what the statements call)."""
    groups = [[] for _ in range(files)]
    sizes = [0] * files
    for name, text in sorted(parts, key=lambda p: -len(p[1])):
        k = sizes.index(min(sizes))
        groups[k].append(text)
        sizes[k] += len(text)
    return [preamble + "\n" + "\n\n".join(g) + "\n" for g in groups]

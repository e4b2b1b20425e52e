"""The recorded outputs at four output points at once: ``cd_outputs_lanes``.

A crash run evaluates its recorded outputs at every point of the 1e-5 s output grid
(25,001 points in test 1), a quarter of the native run's instructions.  The points
are independent, so the same straight-line code can run on four of them at once:
this module rewrites CasADi's scalar code of ``cd_outputs`` (``avoid_stack``: every
statement ``w[i]=...`` stands alone, codegen/chunks.py) with GCC's vector extension,
each intermediate a vector of ``LANES`` doubles, one lane per point.  Every lane does
the scalar code's operations in its order (+, -, *, / and negation as vector
operations; comparisons, selections, fmax and fmin as masks; libm's functions called
per lane), so each point's outputs are the scalar function's bit for bit, which
tests/test_lanes.py checks.  Built for AVX2 (``codegen/library.py host_flags``) the
reference run's recording (test 1, gas bags, stroking seats) went from 264.6 M to
102.0 M instructions (callgrind); built without AVX2, GCC splits each vector into
halves and a first version ran 2.6x slower than the scalar code, so the lanes are
compiled only where ``__AVX2__`` is defined.  Elsewhere (tcc, the exported program's
portable -O1), or where a statement has a form not listed here (``lane_code``
returns None), ``cd_outputs_lanes_n`` is 0 and the driver records one point at a
time (codegen/c/driver.c ``record_grid``).
"""
from __future__ import annotations

import re

from crashdae.codegen import chunks

LANES = 4
_OPERAND = r"w\[\d+\]|arg\[\d\]\[\d+\]|-?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?"
_FORMS = [(re.compile(p.replace("O", f"({_OPERAND})")), kind) for p, kind in [
    (r"^O$", "copy"), (r"^\(O([-+*/])O\)$", "binary"), (r"^\(-O\)$", "negate"),
    (r"^\(O(<=|>=|==|!=|<|>|&&|\|\|)O\)$", "compare"), (r"^\(!O\)$", "not"),
    (r"^\(O\?O:O\)$", "select"), (r"^(\w+)\(O\)$", "call1"), (r"^(\w+)\(O,O\)$", "call2")]]
#: CasADi's helpers and libm's functions of one and two arguments that the lanes may call
_CALLS1 = {"casadi_sq": "cd_sq", "casadi_fabs": "cd_fabs", **{f: f"cd_{f}" for f in (
    "sqrt", "tanh", "exp", "log", "sin", "cos", "tan", "asin", "acos", "atan", "sinh",
    "cosh", "floor", "ceil", "erf", "log1p", "expm1")}}
_CALLS2 = {"casadi_fmax": "cd_fmax", "casadi_fmin": "cd_fmin", "pow": "cd_pow",
           "atan2": "cd_atan2", "fmod": "cd_fmod"}
_MASKS = {"<", "<=", ">", ">=", "==", "!="}
_ARGS = {"1": "X", "2": "Z"}          # rows a point; t is T, p (3) and q (4) are shared
_STATEMENT = re.compile(r"^  (w\[\d+\]|res\[0\]\[\d+\])=(.*);$")


def _operand(text: str) -> str:
    m = re.fullmatch(r"arg\[(\d)\]\[(\d+)\]", text)
    if m:
        a, j = m.groups()
        if a == "0":
            return "T"
        return f"cd_in({_ARGS[a]},{j})" if a in _ARGS else f"cd_all({'P' if a == '3' else 'Q'}[{j}])"
    return text if text.startswith("w[") else f"cd_all({text})"


def _lanes_rhs(rhs: str) -> str | None:
    """The vector form of one right-hand side, or None where it is not a known form."""
    for pattern, kind in _FORMS:
        m = pattern.match(rhs)
        if not m:
            continue
        g = m.groups()
        if kind == "copy":
            return _operand(g[0])
        if kind == "binary":
            return f"({_operand(g[0])}{g[1]}{_operand(g[2])})"
        if kind == "negate":
            return f"(-{_operand(g[0])})"
        if kind == "compare":
            a, b = _operand(g[0]), _operand(g[2])
            if g[1] in _MASKS:
                return f"cd_01((cd_mask)({a}{g[1]}{b}))"
            join = "&" if g[1] == "&&" else "|"
            return f"cd_01(cd_true({a}){join}cd_true({b}))"
        if kind == "not":
            return f"cd_01(~cd_true({_operand(g[0])}))"
        if kind == "select":
            return f"cd_pick(cd_true({_operand(g[0])}),{_operand(g[1])},{_operand(g[2])})"
        calls = _CALLS1 if kind == "call1" else _CALLS2
        if g[0] not in calls:
            return None
        return f"{calls[g[0]]}({','.join(_operand(o) for o in g[1:])})"
    return None


def outputs_body(code: str) -> list[str] | None:
    """The statements of ``cd_outputs``'s CasADi function in the uncut ``code`` (found as
    codegen/chunks.py finds a function to cut)."""
    internal = dict(chunks.EXPORTED.findall(code)).get("cd_outputs")
    lines = code.split("\n")
    start = next((i for i, s in enumerate(lines) if (m := chunks.SIGNATURE.match(s))
                  and m.group(1) == internal), None)
    return None if start is None else lines[start + 1:lines.index("}", start)]


def lane_code(body: list[str]) -> list[str] | None:
    """The vector statements of ``cd_outputs``'s body, or None if one has no vector form."""
    out = []
    for line in body:
        if line.strip() == "return 0;":
            continue
        m = _STATEMENT.match(line)
        rhs = m and _lanes_rhs(m.group(2))
        if rhs is None:
            return None
        k = re.fullmatch(r"res\[0\]\[(\d+)\]", m.group(1))
        out.append(f"  cd_out(R,{k.group(1)},{rhs});" if k else f"  {m.group(1)}={rhs};")
    return out


#: the generated files (the Makefile compiles them as the model's hot parts)
FILES = ("model_lanes0.c", "model_lanes1.c")
_GUARD = "#if defined(__GNUC__) && !defined(__TINYC__) && defined(__AVX2__)"
_PART_ARGS = ("(cd_lane T, const double *const *X, const double *const *Z, const double *P, "
              "const double *Q, double *const *R, cd_lane *restrict w)")


def _preamble() -> str:
    """Types and helpers: a lane vector, its masks (all ones where true), and the calls."""
    lanes = ", ".join("(s)" for _ in range(LANES))
    each = lambda f, n: ", ".join(f"{f}({', '.join(f'{a}[{k}]' for a in 'xy'[:n])})"
                                   for k in range(LANES))
    one = [f"static inline cd_lane cd_{f}(cd_lane x) {{ return (cd_lane){{{each(f, 1)}}}; }}"
           for f in sorted(v[3:] for k, v in _CALLS1.items() if not k.startswith("casadi"))]
    two = [f"static inline cd_lane cd_{f}(cd_lane x, cd_lane y) {{ return (cd_lane){{{each(f, 2)}}}; }}"
           for f in sorted(v[3:] for k, v in _CALLS2.items() if not k.startswith("casadi"))]
    return "\n".join([
        f"/* crashdae: cd_outputs at {LANES} output points at once (codegen/lanes.py) */",
        "#include <math.h>", _GUARD, f"#define CD_LANES {LANES}",
        # aligned as a double: the driver's buffers need no more
        f"typedef double cd_lane __attribute__((vector_size({8 * LANES}), aligned(8)));",
        f"typedef long long cd_mask __attribute__((vector_size({8 * LANES}), aligned(8)));",
        f"#define cd_all(s) ((cd_lane){{{lanes}}})",
        "/* entry j of the points' rows, and an output's values into the points' rows */",
        f"#define cd_in(rows, j) ((cd_lane){{{', '.join(f'rows[{k}][j]' for k in range(LANES))}}})",
        "static inline void cd_out(double *const *rows, long j, cd_lane v) {",
        "  " + " ".join(f"rows[{k}][j] = v[{k}];" for k in range(LANES)), "}",
        "static inline cd_lane cd_01(cd_mask m) { return (cd_lane)(m & (cd_mask)cd_all(1.0)); }",
        "static inline cd_mask cd_true(cd_lane c) { return (cd_mask)(c != cd_all(0.0)); }",
        "static inline cd_lane cd_pick(cd_mask m, cd_lane a, cd_lane b) {",
        "  return (cd_lane)((m & (cd_mask)a) | (~m & (cd_mask)b));", "}",
        "static inline cd_lane cd_sq(cd_lane x) { return x * x; }",
        "static inline cd_lane cd_fabs(cd_lane x) { return (cd_lane)((cd_mask)x & ~(cd_mask)cd_all(-0.0)); }",
        "/* as codegen/generate.py writes casadi_fmax and casadi_fmin: x > y || y != y ? x : y */",
        "static inline cd_lane cd_fmax(cd_lane x, cd_lane y) {",
        "  return cd_pick((cd_mask)(x > y) | (cd_mask)(y != y), x, y);", "}",
        "static inline cd_lane cd_fmin(cd_lane x, cd_lane y) {",
        "  return cd_pick((cd_mask)(x < y) | (cd_mask)(y != y), x, y);", "}",
        *one, *two, ""])


def lane_files(code: str) -> dict[str, str]:
    """{file: C} of ``cd_outputs_lanes`` for the uncut generated ``code`` (model.c):
    ``cd_outputs_lanes(t, y, p, q, out, w)`` with t the LANES points' times, y and out
    LANES row pointers (each point's unknowns, x then z, and its recorded outputs) and
    w of ``cd_outputs_lanes_work`` doubles; ``cd_outputs_lanes_n`` is LANES, or 0 where
    the file was compiled without the vector extension or the code has no vector form."""
    body = outputs_body(code)
    nx = re.search(r"^/\* cd_outputs:\(t,x(?:\[(\d+)\])?,", code, re.M)
    nx = int(nx.group(1) or 1) if nx else 0
    statements = lane_code(body) if body is not None else None
    n_w = 1 + max((int(i) for s in statements or [] for i in re.findall(r"w\[(\d+)\]", s)),
                  default=0)
    parts = [statements[k:k + chunks.CHUNK] for k in range(0, len(statements or []), chunks.CHUNK)]
    names = [f"cd_outputs_lanes_part{k}" for k in range(len(parts))]
    half = (len(parts) + 1) // 2
    files = {}
    for f, (lo, hi) in zip(FILES, ((0, half), (half, len(parts)))):
        defs = [f"void {n}{_PART_ARGS} {{\n" + "\n".join(parts[k]) + "\n}"
                for k, n in enumerate(names) if lo <= k < hi]
        files[f] = _preamble() + "\n\n".join(defs) + "\n#endif\n"
    files[FILES[0]] = files[FILES[0]].replace("\n#endif\n", "\n" + _entry(
        names, n_w, nx, statements is not None))
    return files


def _entry(names: list[str], n_w: int, nx: int, ok: bool) -> str:
    """The exported function calling the parts in order, its work size and lane count."""
    signature = ["int cd_outputs_lanes(const double *t, const double *const *y, const double *p,",
                 "                     const double *q, double *const *out, double *w)"]
    z_rows = ", ".join(f"y[{k}] + {nx}" for k in range(LANES))
    lines = [f"void {n}{_PART_ARGS};" for n in names] + signature[:1] + [signature[1] + " {",
        "  cd_lane T = *(const cd_lane *)t;",
        f"  const double *z[{LANES}] = {{{z_rows}}};",
        *[f"  {n}(T, y, z, p, q, out, (cd_lane *)w);" for n in names],
        "  return 0;", "}",
        f"const int cd_outputs_lanes_n = {'CD_LANES' if ok else '0'};",
        f"const long cd_outputs_lanes_work = {n_w * LANES};", "#else", *signature[:1],
        signature[1] + " { return -1; }",
        "const int cd_outputs_lanes_n = 0;", "const long cd_outputs_lanes_work = 0;", "#endif", ""]
    return "\n".join(lines)

"""Export a model's symbolic DAE as C: CasADi-generated Functions, tables, a driver.

``write_sources`` writes into a folder

* ``model.c`` and ``model_derived.c``: CasADi's C for the model Functions the driver calls (see
  ``c/crashdae_model.h``): residual F(t, y, y', p), iteration matrix
  dF/dy + cj dF/dy' (compressed sparse columns), recorded outputs, event functions, initial-value expressions and the algebraic
  system for consistent initial values, and the fixed-step BDF2 step's
  Newton system and check (``solve/fixed.py``'s ``bdf2_pair``).  One
  CodeGenerator, so that each Function's code is there once;
* ``model_info.c``: names, units and scales (the structure);
* with ``values``: ``model_run.c`` (defaults, settings, terminal events,
  history columns, summary rules) and ``parameters.txt``;
* the driver (``driver.c``, ``main.c``, headers), ``Makefile``, ``README.md``.

The ``native`` backend builds the same folder without values into a shared
library, so that a new parameter value never recompiles anything.
"""
from __future__ import annotations

import os
import re
import shutil
from functools import lru_cache
from pathlib import Path

import casadi as ca

from crashdae.core import schema as cfg
from crashdae.core.cache import load_pickle, store_pickle
from crashdae.core.dae import Model
from crashdae.codegen import chunks, lanes
from crashdae.codegen.bdf2 import bdf2_pair
from crashdae.analysis.peaks import SETTLED_REL, SETTLED_WINDOW_S
from crashdae.core.plan import AT_LEAST, AT_MOST, BELOW, HISTORY_NUMBERS, PARAMETER, RunPlan
from crashdae.core.relations import keys_of

C_DIR = Path(__file__).with_name("c")
DRIVER_FILES = ("crashdae_model.h", "driver.h", "driver.c", "main.c", "summary.h", "summary.c",
                "Makefile")
#: Functions a run calls seldom, their parts compiled with less optimisation (-Og, the
#: Makefile; -O1 in the native library, codegen/library.py COLD_FLAGS): the iteration
#: matrix (about once per 10 steps of IDAS; at every step of the fixed step's Newton
#: system and of a sensitivity run's exact corrector) and the initial values (once a run)
COLD_FUNCTIONS = ("cd_jacobian", "cd_x0", "cd_z_guess", "cd_ic_system")
#: the generated model's parts, compiled side by side (codegen/chunks.py)
PART_FILES = (tuple(f"model_part{k}.c" for k in range(chunks.PART_FILES))
              + tuple(f"model_cold{k}.c" for k in range(chunks.COLD_FILES)) + lanes.FILES)
#: files whose content decides a native library (values are not among them)
STRUCTURE_FILES = ("model.c", "model_derived.c", "model_info.c") + PART_FILES + DRIVER_FILES


@lru_cache(maxsize=16)
def model_functions(model: Model, record: tuple[str, ...]) -> list[ca.Function]:
    """The cd_* Functions of ``c/crashdae_model.h`` for ``model``.

    Subexpressions that depend on the parameters only (beam lengths and
    directions, stiffness factors, ...) are evaluated once per run:
    ``cd_derived(p) -> q``, and every other Function takes q after its own
    inputs (CasADi's ``extract_parametric``; it halves the iteration matrix's
    operations on the crash models)."""
    m = model
    t, p = m.t_sym, m.p_sym
    x = m.x_sym
    z = m.z_sym if m.nz else ca.SX.sym("z", 0)
    ny = m.nx + m.nz
    y, yp, cj = ca.SX.sym("y", ny), ca.SX.sym("yp", ny), ca.SX.sym("cj")
    g = ca.SX(m.g_expr) if m.nz else ca.SX(0, 1)
    exprs = {
        "residual": ca.densify(m.residual_fn(t, y, yp, p)),
        "jacobian": m.residual_jac_fn(t, y, yp, p, cj),
        "outputs": ca.densify(m.output_subset_fn(tuple(record))(t, x, z, p)),
        "events": ca.densify(m.event_fn(t, x, z, p)),
        "g": ca.densify(g),
        "dg_dz": ca.jacobian(g, z) if m.nz else ca.SX(0, 0),
    }
    hoisted, symbols, parametric = ca.extract_parametric(list(exprs.values()), p)
    e = dict(zip(exprs, hoisted))
    q = ca.vertcat(*symbols) if symbols else ca.SX.sym("q", 0)
    fn = lambda name, ins, names, outs, out_names: ca.Function(
        name, ins + [q], outs, names + ["q"], out_names)
    residual = fn("cd_residual", [t, y, yp, p], ["t", "y", "yp", "p"], [e["residual"]], ["res"])
    jacobian = fn("cd_jacobian", [t, y, yp, p, cj], ["t", "y", "yp", "p", "cj"], [e["jacobian"]],
                  ["jac"])
    txzp = ([t, x, z, p], ["t", "x", "z", "p"])
    outputs = fn("cd_outputs", *txzp, [e["outputs"]], ["outputs"])
    events = fn("cd_events", *txzp, [e["events"]], ["events"])
    ic = fn("cd_ic_system", [z, t, x, p], ["z", "t", "x", "p"], [e["g"], e["dg_dz"]],
            ["g", "dg_dz"])
    derived = ca.Function("cd_derived", [p], [ca.cse(ca.vertcat(*parametric)) if parametric
                                             else ca.SX(0, 1)], ["p"], ["q"])
    x0 = ca.Function("cd_x0", [p], [ca.densify(m.x0_fn(p))], ["p"], ["x0"])
    z_guess = ca.Function("cd_z_guess", [p], [ca.densify(m.z_guess_fn(p))], ["p"], ["z"])
    system, check = bdf2_pair(residual, jacobian, outputs, events, m.nx, m.np, prefix="cd_",
                              n_q=q.numel())
    return [derived, residual, jacobian, outputs, events, x0, z_guess, ic, system, check]


#: in a native library's folder: the cd_derived and cd_residual it was generated with
#: (0.74 MB compressed for the EH101, 5.4 MB pickled as they are)
KEPT_FUNCTIONS = "functions.pkl.gz"


def keep_parametric_residual(model: Model, record: tuple[str, ...], src: Path) -> None:
    """Keep ``model_functions``' cd_derived and cd_residual in the native library's sources
    ``src`` (they move with the folder: ``parametric_residual``)."""
    store_pickle(Path(src) / KEPT_FUNCTIONS, tuple(model_functions(model, record)[:2]))


def parametric_residual(model: Model, record: tuple[str, ...],
                        library_dir: Path | None = None) -> tuple[ca.Function, ca.Function]:
    """``model_functions``' cd_derived and cd_residual: what the sensitivity library is
    built from (solve/forward.py), read from the native library's folder where it kept
    them (0.11 s), else derived.  q's layout comes from every Function of the model
    library, so deriving them derives all (1.0-1.4 s for a crash model), and an unpickled
    model, whose Functions share fewer subexpressions than the built one's, hoists another
    q (8,270 entries against 6,205 for test 1 with design-1 gas bags): read from the
    folder, the layout is the library's."""
    if library_dir is not None:
        kept = load_pickle(Path(library_dir) / KEPT_FUNCTIONS)
        if kept is not None:
            return kept
    return tuple(model_functions(model, record)[:2])


def _c_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _c_array(ctype: str, name: str, items: list[str]) -> str:
    """A C array; an empty one gets one unused entry (C has no empty arrays)."""
    body = ",\n  ".join(items or (["0"] if "char" not in ctype else ['""']))
    return f"{ctype} {name}[] = {{\n  {body}\n}};\n"


def _num(v: float) -> str:
    return repr(float(v)) if abs(v) != float("inf") else ("INFINITY" if v > 0 else "-INFINITY")


def model_info_c(model: Model, record: tuple[str, ...], nq: int) -> str:
    m = model
    names = m.state_names + m.alg_names
    scales = list(m.x_scale) + list(m.z_scale)
    return "\n".join([
        f"/* {m.name}: structure of the exported model (written by crashdae export) */",
        '#include "crashdae_model.h"', "",
        f"const char *cd_model_name = {_c_string(m.name)};",
        f"const int cd_nx = {m.nx}, cd_nz = {m.nz}, cd_np = {m.np}, cd_nq = {nq}, "
        f"cd_nrec = {len(record)}, cd_nev = {len(m.events)};",
        _c_array("const char *", "cd_param_names", [_c_string(n) for n in m.param_names]),
        _c_array("const char *", "cd_param_units", [_c_string(q.unit) for q in m.parameters]),
        _c_array("const char *", "cd_unknown_names", [_c_string(n) for n in names]),
        _c_array("const double", "cd_unknown_scales", [_num(s) for s in scales]),
        _c_array("const char *", "cd_record_names", [_c_string(n) for n in record]),
        _c_array("const char *", "cd_event_names", [_c_string(e.name) for e in m.events]),
    ])


def model_run_c(model: Model, plan: RunPlan, p, record: tuple[str, ...]) -> str:
    m = model
    index = {n: i for i, n in enumerate(record)}
    ev_index = {e.name: i for i, e in enumerate(m.events)}
    for col, sig in plan.history.items():
        if sig not in index:
            raise ValueError(f"history column {col!r}: signal {sig!r} is not recorded")
    rules = [_rule_c(r, plan.summary_rules(), index, ev_index, m.param_names)
             for r in plan.summary_rules()]
    return "\n".join([
        f"/* {m.name}: values and reporting of one run (written by crashdae export) */",
        "#include <math.h>", '#include "crashdae_model.h"', "",
        _c_array("const double", "cd_param_defaults", [_num(v) for v in p]),
        _c_array("const int", "cd_event_terminal",
                 [str(int(e.name in plan.terminal)) for e in m.events]),
        _c_array("const char *", "cd_event_terminal_keys",
                 [_c_string(plan.terminal_keys.get(e.name, "")) for e in m.events]),
        f"const int cd_nhist = {len(plan.history)}, cd_nrules = {len(rules)};",
        _c_array("const char *", "cd_history_names", [_c_string(c) for c in plan.history]),
        _c_array("const int", "cd_history_signals", [str(index[s]) for s in plan.history.values()]),
        _c_array("const cd_rule", "cd_rules", rules) if rules else
        'const cd_rule cd_rules[] = {{"", "", CD_NULL, -1, -1, -1, "", 0, ""}};\n',
        f"const double cd_settled_window_s = {_num(SETTLED_WINDOW_S)}, "
        f"cd_settled_rel = {_num(SETTLED_REL)};",
        f"const long cd_history_numbers = {HISTORY_NUMBERS};",
        "const char *cd_setting_keys[CD_NSETTINGS] = {%s};" % ", ".join(
            _c_string(k) for k in plan.setting_keys),
        "const double cd_setting_defaults[CD_NSETTINGS] = {%s};" % ", ".join(
            _num(v) for v in plan.settings),
        f"const int cd_keep_every = {plan.keep_every};", ""])


def _rule_c(r, rules, index: dict, ev_index: dict, param_names) -> str:
    """One summary rule as a cd_rule: signals by record index (a PARAMETER's by parameter
    index), ``of`` a signal, or for AT_MOST/AT_LEAST/BELOW the index of the rule at that
    dotted path (it comes earlier)."""
    if r.kind in (AT_MOST, AT_LEAST, BELOW):
        paths = [q.path for q in rules]
        of = paths.index(r.of)
    else:
        of = index.get(r.of, -1)
    signal = (list(param_names).index(r.signal) if r.kind == PARAMETER
              else index.get(r.signal, -1))
    return "{%s, %s, %d, %d, %d, %d, %s, %s, %s}" % (
        _c_string(r.group), _c_string(r.key), r.kind, signal, of, ev_index.get(r.before, -1),
        _c_string(r.time_group), _num(r.level), _c_string(r.text))


def checks_c(model: Model, plan: RunPlan, checks) -> str:
    """The loaders' checks as tables for ``simulate`` (crashdae/core/relations.py): each
    parameter's and run setting's bounds (refusing, or warning), and the relations
    between keys, whose margins cd_margins(p) computes (model_checks.c)."""
    bounds, relations, schema = checks.bounds, checks.relations, checks.schema
    rows = [(0, b.index, b.bounds, b.warn) for b in bounds]
    for k, key in enumerate(plan.setting_keys):
        if key and key in schema:
            refusing, warning = cfg.bounds_of(schema[key])
            rows += [(1, k, b, False) for b in refusing] + [(1, k, b, True) for b in warning]
    entry = lambda kind, i, b, warn: "{%d, %d, %s, %s, %d, %d, %d, %s, %s}" % (
        kind, i, _num(b.lo), _num(b.hi), b.lo_open, b.hi_open, warn, _c_string(b.text),
        _c_string(b.note))
    index = {n: i for i, n in enumerate(model.param_names)}
    return "\n".join([
        f"/* {model.name}: the checks of its values (written by crashdae export) */",
        "#include <math.h>", '#include "crashdae_model.h"', "",
        f"const int cd_nbounds = {len(rows)}, cd_nmargins = {len(relations)};",
        _c_array("const cd_bound", "cd_bounds", [entry(*r) for r in rows]) if rows else
        'const cd_bound cd_bounds[] = {{0, 0, 0, 0, 0, 0, 0, "", ""}};\n',
        _c_array("const char *", "cd_margin_keys", [_c_string(r.key) for r in relations]),
        "const int cd_margin_reads[][CD_MARGIN_READS] = {\n  %s\n};\n" % ",\n  ".join(
            "{%s}" % ", ".join(map(str, _reads(r, index, checks.values))) for r in relations)
        if relations else "const int cd_margin_reads[][CD_MARGIN_READS] = {{-1}};\n",
        _c_array("const char *", "cd_margin_reasons", [_c_string(r.reason) for r in relations]),
        ""])


#: parameters a relation reads, for naming where a bad one came from (crashdae_model.h)
MARGIN_READS = 6


def _reads(relation, index: dict, values: dict) -> list[int]:
    """Indices of the parameters ``relation`` reads, padded with -1."""
    found = [index[k] for k in keys_of(relation, values) if k in index][:MARGIN_READS]
    return found + [-1] * (MARGIN_READS - len(found))


def parameter_file(model: Model, plan: RunPlan, p, origin: str) -> str:
    """Every parameter by its --set key, with value and unit; then the run settings."""
    lines = [f"# {model.name}", f"# exported by crashdae from {origin}",
             "# KEY = VALUE    # unit: meaning   (crashdae's --set keys; list entries as KEY[i])",
             "# Edit a value or pass KEY=VALUE to simulate: nothing is regenerated.", ""]
    for prm, value in zip(model.parameters, p):
        note = ": ".join(x for x in (prm.unit, prm.doc) if x)
        lines.append(f"{prm.name} = {float(value)!r}" + (f"    # {note}" if note else ""))
    lines += ["", "# run settings"]
    what = ("end time (s)", "output grid step (s)", "relative tolerance (IDA)",
            "absolute tolerance on scaled unknowns (IDA)", "largest IDA step (s), 0 = none")
    for key, value, doc in zip(plan.setting_keys, plan.settings, what):
        if key:
            lines.append(f"{key} = {float(value)!r}    # {doc}")
    for event, key in plan.terminal_keys.items():
        lines.append(f"{key} = {'true' if event in plan.terminal else 'false'}"
                     f"    # event {event} ends the run")
    return "\n".join(lines) + "\n"


def write_sources(model: Model, record: tuple[str, ...], directory, plan: RunPlan | None = None,
                  p=None, origin: str = "", checks=None, cut: bool = True) -> Path:
    """Write the exported model into ``directory``; with a ``plan`` also its values
    (``model_run.c``, ``parameters.txt``, ``README.md``) and, from ``checks``
    (validity.ExportChecks), the checks of values (``model_checks.c``) for the
    standalone program.  ``cut=False``: CasADi's code as it comes, one C function per
    Function (empty part files; ``crashdae bench`` compares the two)."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    functions = model_functions(model, record)
    # cd_derived, called by no other Function and once per run, in a file of its own
    # (compiled without optimisation: the Makefile; cut, it would compile slower); the
    # others cut into parts
    generate_c(out, "model_derived.c", functions[:1])
    generate_c(out, "model.c", functions[1:], cut=cut, cold=COLD_FUNCTIONS)
    if not cut:
        for name in set(PART_FILES) - set(lanes.FILES):
            (out / name).write_text("/* crashdae: generated uncut, nothing in this part */\n")
    (out / "model_info.c").write_text(model_info_c(model, record, functions[0].nnz_out(0)))
    for name in DRIVER_FILES:
        shutil.copyfile(C_DIR / name, out / name)
    if plan is not None:
        p = model.parameter_vector() if p is None else p
        (out / "model_run.c").write_text(model_run_c(model, plan, p, record))
        generate_c(out, "model_margins.c", [checks.margins])
        (out / "model_checks.c").write_text(checks_c(model, plan, checks))
        (out / "parameters.txt").write_text(parameter_file(model, plan, p, origin))
        (out / "README.md").write_text(readme(model, plan, origin))
    return out


def generate_c(out: Path, name: str, functions, cut: bool = False,
               cold: tuple[str, ...] = ()) -> None:
    """CasADi's C for ``functions`` in out/name (one CodeGenerator: shared code once);
    with ``cut``, intermediates in the work vector and long functions cut into parts
    in <stem>_part<k>.c, those of the ``cold`` Functions in <stem>_cold<k>.c
    (codegen/chunks.py)."""
    cg = ca.CodeGenerator(name, {"with_header": False, "casadi_real": "double",
                                 "casadi_int": "long long int", "avoid_stack": cut})
    for fn in functions:
        cg.add(fn)
    cg.generate(str(out) + os.sep)
    source = out / name
    code = _without_null_checks(_comparisons_inline(_inline_helpers(source.read_text())))
    if "int cd_outputs(" in code:            # the outputs at four points (codegen/lanes.py)
        for lane_name, lane_code in lanes.lane_files(code).items():
            (out / lane_name).write_text(lane_code)
    if cut:
        stem = name[:-len(".c")]
        code, parts = chunks.split_functions(code, stem, cold=cold)
        for part_name, part in parts.items():
            (out / part_name).write_text(part)
    source.write_text(code)


def _inline_helpers(code: str) -> str:
    """Make CasADi's scalar helpers (casadi_sq, casadi_fmax, ...) static inline: as
    plain external functions gcc calls them 2,700 times per residual instead of
    inlining them (12% of a crash run)."""
    return re.sub(r"^(casadi_real casadi_\w+\(casadi_real x[^)]*\) \{)", r"static inline \1",
                  code, flags=re.M)


#: fmax and fmin as x86-64's glibc computes them (maxsd / minsd, which return y when the two
#: compare equal, as for +0 and -0, and the operand that is not NaN): written out so
#: that gcc need not call libm, whose calls were 1.2% of a crash run's instructions and
#: make the straight-line code around them save its registers
_COMPARISONS = {"return fmax(x, y);": "return x > y || y != y ? x : y;",
                "return fmin(x, y);": "return x < y || y != y ? x : y;"}


def _comparisons_inline(code: str) -> str:
    """CasADi's casadi_fmax and casadi_fmin without the call into libm (_COMPARISONS):
    the same values bit for bit on x86-64 (on other processors libm's fmax may return
    +0 where these return -0, the only case in which they can differ)."""
    for call, inline in _COMPARISONS.items():
        code = code.replace(call, inline)
    return code


def _without_null_checks(code: str) -> str:
    """Drop the per-element null tests of CasADi's scalar code, ``if (res[0]!=0)
    res[0][k]=...`` and ``arg[3]? arg[3][k] : 0``: every caller (the driver, the
    library's Python wrappers, CasADi's own calls between the Functions) passes every
    input and output, and the 24,000 branches cost gcc a fifth of its time on the
    EH101.  The values are bitwise the same."""
    code = re.sub(r"if \(res\[\d+\]!=0\) (?=res\[\d+\]\[\d+\]=)", "", code)
    return re.sub(r"arg\[\d+\]\? (arg\[\d+\]\[\d+\]) : 0;", r"\1;", code)


def readme(model: Model, plan: RunPlan, origin: str) -> str:
    return (C_DIR / "README.template.md").read_text().format(
        model=model.name, origin=origin, nx=model.nx, nz=model.nz, np=model.np,
        nev=len(model.events), nrec=len(plan.recorded(model)),
        columns=", ".join(["t_s", *plan.history]))

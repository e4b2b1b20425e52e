"""`crashdae study scaling`: cost against model size, on the EH101 refined 2x and 4x.

The refined aircraft are synthetic scaling cases, not new aircraft: every beam
that does not end at an occupant or the engine is cut into 2 (4) beams of the
same section by 1 (3) new mass points on it, and half of each end point's mass
is spread evenly over the new points of its beams (total mass and every belly,
gear, seat and airbag element unchanged; the mass distribution, and so the
centre of gravity, moves a little).
For each size, test 1 with design-1 gas bags: unknowns, iteration-matrix
nonzeros, generated C, the library's build from nothing (wall time and the
compiler's peak memory), one residual and one iteration-matrix evaluation,
and a native run (solver wall, steps, per step).  Writes the refined model
files, report.md and scaling.png (log-log against the number of unknowns).
"""
from __future__ import annotations

import resource
import statistics
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

from crashdae import cases
from crashdae.codegen.ccode import LibraryFunction
from crashdae.core.files import MODELS_DIR
from crashdae.core.schema import toml_value
from crashdae.solve.native import NativeLibrary
from crashdae.workflows.run import simulate

SOURCE = MODELS_DIR / "eh101.toml"
FACTORS = (1, 2, 4)
#: mass points whose mass is a result's subject: their beams are not cut
KEPT_ROLES = ("pilot_node", "passenger_node", "engine_node")
OPTIONS = {"test": "1", "airbags": "design1", "airbag_model": "gas"}


def refined_nodes_and_beams(aircraft: dict, factor: int) -> tuple[dict, list]:
    """The [nodes] table and the beam list of the aircraft with its beams cut ``factor`` times."""
    nodes = {n: dict(v) for n, v in aircraft["nodes"].items()}
    kept = {aircraft["aircraft"][r] for r in KEPT_ROLES}
    beams = aircraft["structure"]["beams"]
    cut = [b for b in beams if factor > 1 and b[0] not in kept and b[1] not in kept]
    degree = {n: sum(n in b[:2] for b in cut) for n in nodes}
    given = {n: nodes[n]["mass_kg"] / 2 for n in nodes if degree[n]}
    for n in given:
        nodes[n]["mass_kg"] -= given[n]
    out = [b for b in beams if b not in cut]
    for a, b, section in cut:
        pool = given[a] / degree[a] + given[b] / degree[b]
        chain = [a]
        for k in range(1, factor):
            name = f"{a}_{b}_{k}"
            s = k / factor
            nodes[name] = {axis: (1 - s) * nodes[a][axis] + s * nodes[b][axis]
                           for axis in ("x_m", "y_m", "z_m")} | {"mass_kg": pool / (factor - 1)}
            chain.append(name)
        chain.append(b)
        out += [[p, q, section] for p, q in zip(chain, chain[1:])]
    return nodes, out


def refined_file(text: str, factor: int) -> str:
    """The aircraft file with its [nodes] table and ``beams`` list replaced."""
    nodes, beams = refined_nodes_and_beams(tomllib.loads(text), factor)
    lines = text.split("\n")
    start = lines.index("[nodes]")
    end = next(i for i in range(start + 1, len(lines)) if lines[i].startswith("["))
    node_lines = [f"{n} = {{ " + ", ".join(f"{k} = {toml_value(v)}" for k, v in d.items()) + " }"
                  for n, d in nodes.items()]
    lines[start + 1:end] = node_lines + [""]
    b0 = next(i for i, s in enumerate(lines) if s.startswith("beams = ["))
    b1 = next(i for i in range(b0, len(lines)) if lines[i] == "]")
    lines[b0:b1 + 1] = ["beams = ["] + [f'  ["{a}", "{b}", "{s}"],' for a, b, s in beams] + ["]"]
    return "\n".join(lines)


def _build(model, record) -> tuple[NativeLibrary, float, float, float]:
    """The library from an empty cache, removed afterwards (the loaded library stays
    mapped): (library, wall s, generated C in MB, compiler's peak memory MB so far)."""
    with tempfile.TemporaryDirectory(prefix="crashdae-scaling-") as tmp:
        t0 = time.perf_counter()
        lib = NativeLibrary(model, record, Path(tmp))
        wall = time.perf_counter() - t0
        generated_mb = sum(f.stat().st_size for f in lib.directory.glob("model*.c")) / 1e6
    peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return lib, wall, generated_mb, peak_mb


def measure(path: Path, factor: int, repeats: int) -> dict:
    case = cases.load(path, OPTIONS)
    m = case.model()
    record = tuple(m.output_names)
    lib, build_s, generated_mb, peak_mb = _build(m, record)
    residual, jacobian = (LibraryFunction(lib.dll, n) for n in ("cd_residual", "cd_jacobian"))
    derived = LibraryFunction(lib.dll, "cd_derived")
    p = case.parameters(m)
    x0, z0 = m.initial_state(p)
    y, yp, q = np.concatenate([x0, z0]), np.zeros(m.nx + m.nz), derived(p)[0].copy()
    simulate(case, solver="native")
    runs = [simulate(case, solver="native").result.stats for _ in range(repeats)]
    wall = statistics.median(r["solver_wall_s"] for r in runs)
    return {"factor": factor, "nodes": len(case.node_names()),
            "beams": len(case.aircraft["structure.beams"]), "unknowns": m.nx + m.nz,
            "jacobian_nnz": int(jacobian.outputs[0].size),
            "generated_MB": generated_mb,
            "build_s": build_s, "compiler_peak_MB": peak_mb,
            "residual_us": residual.per_call_us(0.0, y, yp, p, q),
            "jacobian_us": jacobian.per_call_us(0.0, y, yp, p, 0.0, q),
            "solver_wall_s": wall, "steps": runs[-1]["steps"],
            "per_step_us": wall / runs[-1]["steps"] * 1e6}


def run(out_dir, quick: bool = False, progress: bool = True, jobs: int = 1) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    text = SOURCE.read_text()
    rows = []
    for factor in (FACTORS[:2] if quick else FACTORS):
        path = out / f"eh101_refined_x{factor}.toml"
        path.write_text(refined_file(text, factor) if factor > 1 else text)
        if progress:
            print(f"scaling: x{factor} ({path.name}): building and running ...", flush=True)
        rows.append(measure(path, factor, 1 if quick else 3))
    _plot(rows, out / "scaling.png")
    (out / "report.md").write_text(report(rows))
    return out / "report.md"


COLUMNS = (("factor", "refinement", "{:d}x"), ("nodes", "mass points", "{:d}"),
           ("beams", "beams", "{:d}"), ("unknowns", "unknowns", "{:d}"),
           ("jacobian_nnz", "dF/dy nonzeros", "{:d}"), ("generated_MB", "C (MB)", "{:.1f}"),
           ("build_s", "build (s)", "{:.1f}"), ("compiler_peak_MB", "cc peak (MB)", "{:.0f}"),
           ("residual_us", "residual (us)", "{:.1f}"), ("jacobian_us", "dF/dy (us)", "{:.1f}"),
           ("steps", "steps", "{:d}"), ("per_step_us", "per step (us)", "{:.0f}"),
           ("solver_wall_s", "run (s)", "{:.3f}"))


def report(rows: list[dict]) -> str:
    head = "| " + " | ".join(c[1] for c in COLUMNS) + " |"
    lines = ["# Cost against model size (synthetic refinements of the EH101)", "",
             __doc__.split("\n\n")[1].replace("\n", " "), "", head,
             "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(f.format(r[k]) for k, _, f in COLUMNS) + " |" for r in rows]
    lines += ["", "Growth exponents d log(cost) / d log(unknowns) between the smallest and "
              "the largest size:", ""]
    first, last = rows[0], rows[-1]
    ratio = np.log(last["unknowns"] / first["unknowns"])
    for key in ("generated_MB", "build_s", "residual_us", "jacobian_us", "per_step_us",
                "solver_wall_s"):
        lines.append(f"- {key}: {np.log(last[key] / first[key]) / ratio:.2f}")
    return "\n".join(lines + ["", "![cost against size](scaling.png)", ""])


def _plot(rows: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    n = np.array([r["unknowns"] for r in rows], float)
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for key, label in (("build_s", "library build (s)"), ("residual_us", "residual (us)"),
                       ("jacobian_us", "iteration matrix (us)"),
                       ("per_step_us", "per IDAS step (us)"), ("solver_wall_s", "run (s)")):
        v = np.array([r[key] for r in rows], float)
        ax.loglog(n, v, "o-", label=label)
    ax.loglog(n, n / n[0] * rows[0]["per_step_us"], "k:", label="linear")
    ax.set_xlabel("unknowns (states + algebraic)")
    ax.set_title("EH101 refined 1x / 2x / 4x: cost against size")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)

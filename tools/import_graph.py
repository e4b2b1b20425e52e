"""Figures of the package's wiring: modules, import cycles, imports inside
functions, functions longer than a screen.

    python tools/import_graph.py [--list]

Every ``import``/``from`` of a crashdae module is an edge, wherever it stands
(module level or inside a function); cycles are the strongly connected
components of that graph with more than one module.  A function's length is
its lines from ``def`` to its last line, docstring included.
"""
from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "crashdae"
MAX_FUNCTION_LINES = 60


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _resolve(node: ast.ImportFrom, here: str, is_package: bool) -> str:
    if not node.level:
        return node.module or ""
    base = here.split(".") if is_package else here.split(".")[:-1]
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports(name: str, path: Path, known: set[str]) -> list[tuple[str, bool, int]]:
    """(imported crashdae module, inside a function, line) for every import of ``path``."""
    tree = ast.parse(path.read_text())
    inside: set[int] = set()
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            inside.update(id(n) for n in ast.walk(fn) if n is not fn)
    out = []
    for node in ast.walk(tree):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(node, name, path.name == "__init__.py")
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base
                       for a in node.names]
        for t in targets:
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name and t.startswith("crashdae"):
                out.append((t, id(node) in inside, node.lineno))
    return out


def graph() -> tuple[dict[str, set[str]], list[tuple[str, str, int]]]:
    mods = modules()
    edges: dict[str, set[str]] = {m: set() for m in mods}
    local = []
    for name, path in mods.items():
        for target, in_function, line in imports(name, path, set(mods)):
            edges[name].add(target)
            if in_function:
                local.append((name, target, line))
    return edges, local


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in edges:
        if v not in index:
            visit(v)
    return out


def package_edges(edges: dict[str, set[str]]) -> dict[str, set[str]]:
    """The graph with each module replaced by its top-level part (crashdae.solve.idas ->
    crashdae.solve): a cycle here is one between packages."""
    top = lambda m: ".".join(m.split(".")[:2])
    out: dict[str, set[str]] = {}
    for a, targets in edges.items():
        out.setdefault(top(a), set()).update(top(b) for b in targets if top(b) != top(a))
    return out


def long_functions(limit: int = MAX_FUNCTION_LINES) -> list[tuple[str, str, int]]:
    out = []
    for name, path in modules().items():
        for fn in ast.walk(ast.parse(path.read_text())):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = fn.end_lineno - fn.lineno + 1
                if n > limit:
                    out.append((name, fn.name, n))
    return sorted(out, key=lambda r: -r[2])


def lines_of_code() -> int:
    files = [p for p in PACKAGE.rglob("*") if p.is_file() and p.suffix in (".py", ".c", ".h")
             or p.name in ("Makefile", "README.template.md")]
    return sum(len(p.read_text().splitlines()) for p in files)


def main(argv) -> int:
    edges, local = graph()
    cyc = cycles(edges)
    pkg = cycles(package_edges(edges))
    longs = long_functions()
    print(f"modules: {len(edges)}; import edges: {sum(map(len, edges.values()))}; "
          f"lines in crashdae/ (py, c, h, Makefile, template): {lines_of_code()}")
    print(f"cycles: {len(cyc)}" + "".join(f"\n  {' <-> '.join(c)}" for c in cyc))
    print(f"cycles between top-level modules and packages: {len(pkg)}"
          + "".join(f"\n  {' <-> '.join(c)}" for c in pkg))
    print(f"imports inside functions: {len(local)}")
    if "--list" in argv:
        for mod, target, line in local:
            print(f"  {mod}:{line} -> {target}")
    print(f"functions over {MAX_FUNCTION_LINES} lines: {len(longs)}"
          + "".join(f"\n  {m}.{f}: {n}" for m, f, n in longs))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

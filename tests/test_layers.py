"""The house plan (docs/design.md): layers that import only downwards, no cycles, and
imports inside functions only for the optional heavy libraries."""
import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import import_graph  # noqa: E402

#: the only modules a function may import for itself: heavy to import and needed by few
#: commands (plots, clusters, global sensitivity, scipy's signal and optimize packages)
LAZY = {"matplotlib", "distributed", "dask", "SALib", "scipy"}


def test_layers_contract_is_kept():
    """import-linter's layers contract of pyproject.toml (imports in functions count)."""
    lint = Path(sys.executable).with_name("lint-imports")
    done = subprocess.run([str(lint), "--no-cache"], cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-1000:]
    assert "0 broken" in done.stdout


def test_no_import_cycles_between_modules_or_packages():
    edges, _ = import_graph.graph()
    assert import_graph.cycles(edges) == []
    assert import_graph.cycles(import_graph.package_edges(edges)) == []


def test_imports_inside_functions_only_for_the_lazy_libraries():
    found = []
    for name, path in import_graph.modules().items():
        tree = ast.parse(path.read_text())
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                if isinstance(node, ast.Import):
                    tops = [a.name.split(".")[0] for a in node.names]
                elif isinstance(node, ast.ImportFrom):
                    tops = ["." if node.level else (node.module or "").split(".")[0]]
                else:
                    continue
                found += [f"{name}:{node.lineno} {t}" for t in tops if t not in LAZY]
    assert found == []


def test_no_function_is_longer_than_a_screen():
    """A function past 60 lines (def to last line, docstring included) holds several
    steps that deserve names (issue 19)."""
    assert import_graph.MAX_FUNCTION_LINES == 60
    assert import_graph.long_functions() == []

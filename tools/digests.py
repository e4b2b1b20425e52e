"""Digests of a fixed set of runs, to show that a refactor changes no result.

    python tools/digests.py record tools/digests-baseline.json   # before the first move
    python tools/digests.py compare tools/digests-baseline.json  # after every step
    python tools/digests.py compare tools/digests-baseline.json ida fixed  # runs named so
    python tools/digests.py keep DIR            # the canonical files themselves, before a change
    python tools/digests.py contains DIR        # after: every value kept is unchanged
    python tools/digests.py within DIR 1e-4     # after a speed change: every number kept
                                                # within 1e-4 relative (columns: of their
                                                # largest value), largest change printed
    python tools/digests.py update tools/digests-baseline.json fixed  # then: the named
                                                # runs' digests recorded anew, the rest kept

``keep``/``contains`` are for a change that adds results (new summary keys): every
value of a kept JSON file must be equal in the new one (new keys are listed, not
refused); every other file must be byte for byte the same.

Every run goes through the command line (``crashdae ...``), so the script works
whatever the package layout.  Each run writes its files into a temporary folder;
the digest is the sha256 of each file's bytes, except that measured times
(``wall_s``, ``*_wall_s``, ``process_s``, ``build_s``) are removed from JSON files and from the sweep's
``wall_s`` column first: they are measurements, not results.  Digests depend on
the machine's compiler and libraries: compare only with a record made on the
same machine kind.  They also depended on its CPU: OpenBLAS picks its kernels by
the CPU it finds, and the summaries' filters and fits round differently with them
(an AVX-512 machine's kernels changed 10 of 36 digests of the same code; the solver
histories were the same).  So on x86-64 the runs use OpenBLAS's Haswell kernels,
which every x86-64 build of it has (``RUN_ENV``).
"""
from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EH101 = "models/eh101.toml"
SHORT = ["--set", "scenario.t_end_s=0.05"]          # crash runs on the fixed step / CasADi
TIMES = {"wall_s", "process_s", "build_s"}
#: the runs' environment: OpenBLAS's kernels fixed on x86-64 (module docstring)
#: (a caller's own OPENBLAS_CORETYPE wins)
RUN_ENV = {**({"OPENBLAS_CORETYPE": "Haswell"} if platform.machine() in ("x86_64", "AMD64")
              else {}), **os.environ}

#: name -> (crashdae arguments, files written to --out); {out} is the run's folder
RUNS: dict[str, tuple[list[str], list[str]]] = {
    "bag design1 idas": (["bag", "models/airbags/design1.toml"], ["history.csv", "summary.json"]),
    "bag design2 ida": (["bag", "models/airbags/design2.toml", "--solver", "ida"],
                        ["history.csv", "summary.json"]),
    "bag design3 native": (["bag", "models/airbags/design3.toml", "--solver", "native"],
                           ["history.csv", "summary.json"]),
    "bag design1 fixed": (["bag", "models/airbags/design1.toml", "--solver", "fixed"],
                          ["history.csv", "summary.json"]),
    "springs design2": (["springs", "models/airbags/design2.toml", "--springs-per-bag", "2",
                         "--json"], []),
    "crash t1 none idas": (["crash", EH101, "--test", "1", *SHORT], ["history.csv", "summary.json"]),
    "crash t1 design1 spring ida": (["crash", EH101, "--test", "1", "--airbags", "design1",
                                     "--airbag-model", "spring", "--solver", "ida", *SHORT],
                                    ["history.csv", "summary.json"]),
    "crash t2 design2 gas native": (["crash", EH101, "--test", "2", "--airbags", "design2",
                                     "--solver", "native"], ["history.csv", "summary.json"]),
    "crash t3 design3 gas stroking native": (["crash", EH101, "--test", "3", "--airbags",
                                              "design3", "--seats", "stroking", "--solver",
                                              "native"], ["history.csv", "summary.json"]),
    "crash t3 none stroking fixed": (["crash", EH101, "--test", "3", "--seats", "stroking",
                                      "--solver", "fixed", *SHORT],
                                     ["history.csv", "summary.json"]),
    # to the end: the gear legs fail (the oleo failure law of components/gear.py)
    "crash t3 none native": (["crash", EH101, "--test", "3", "--solver", "native"],
                             ["history.csv", "summary.json"]),
    "crash requirement down design2 spring native": (
        ["crash", EH101, "--test", "models/scenarios/requirement_gear_down.toml", "--airbags",
         "design2", "--airbag-model", "spring", "--seats", "stroking", "--solver", "native"],
        ["history.csv", "summary.json"]),
    "crash t1 design1 gas idas": (["crash", EH101, "--test", "1", "--airbags", "design1",
                                   "--solver", "idas", *SHORT], ["history.csv", "summary.json"]),
    "sens bag design1 native": (["sens", "models/airbags/design1.toml", "--json"], []),
    "sens crash t1 design1 native": (["sens", EH101, "--test", "1", "--airbags", "design1",
                                      "--json"], []),
    "sens bag design2 idas": (["sens", "models/airbags/design2.toml", "--solver", "idas",
                               "--json"], []),
    "sweep bag design1": (["sweep", "models/airbags/design1.toml", "--param",
                           "bag.semi_axis_y_m=0.45:0.6:3", "--workers", "1", "--quiet"],
                          ["runs.csv", "sweep.json"]),
    "sweep crash t1 design1": (["sweep", EH101, "--test", "1", "--airbags", "design1", "--param",
                                "airbag.bag.p0_gauge_Pa=3000:5000:2", "--workers", "1",
                                "--quiet", *SHORT], ["runs.csv", "sweep.json"]),
}
#: exported programs: (export arguments, simulate arguments)
EXPORTS = {
    "export bag design1 simulate": (["models/airbags/design1.toml"], []),
    "export crash t3 design1 stroking simulate": (
        [EH101, "--test", "3", "--airbags", "design1", "--seats", "stroking"], []),
    "export crash t1 design1 simulate fixed": (
        [EH101, "--test", "1", "--airbags", "design1", "--set", "scenario.t_end_s=0.02"],
        ["--fixed", "1e-5"]),
}


def _strip_times(doc):
    if isinstance(doc, dict):
        return {k: _strip_times(v) for k, v in doc.items()
                if k not in TIMES and not k.endswith("_wall_s")}
    if isinstance(doc, list):
        return [_strip_times(v) for v in doc]
    return doc


def _canonical(name: str, data: bytes, *folders: Path) -> bytes:
    """The file's bytes without measured times and without the run's temporary folders."""
    text = data.decode()
    for folder in folders:
        text = text.replace(str(folder), "<out>")
    if name.endswith(".json"):
        return (json.dumps(_strip_times(json.loads(text)), indent=1, sort_keys=True)).encode()
    if name == "runs.csv":
        rows = list(csv.reader(io.StringIO(text)))
        keep = [j for j, c in enumerate(rows[0]) if c != "wall_s"]
        return "\n".join(",".join(r[j] for j in keep) for r in rows).encode()
    return text.encode()


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _crashdae(args: list[str]) -> subprocess.CompletedProcess:
    done = subprocess.run([sys.executable, "-m", "crashdae", *args], cwd=ROOT, capture_output=True,
                          env=RUN_ENV)
    if done.returncode:
        raise RuntimeError(f"crashdae {' '.join(args)} exited {done.returncode}: "
                           f"{done.stderr.decode().strip()[-400:]}")
    return done


def _run(args: list[str], files: list[str], tmp: Path) -> dict[str, bytes]:
    out = tmp / "out"
    done = _crashdae(args + (["--out", str(out)] if files else []))
    # printed text holds wall times: only a printed JSON document is compared
    got = {"stdout": _canonical("stdout.json", done.stdout, out)} if "--json" in args else {}
    for name in files:
        got[name] = _canonical(name, (out / name).read_bytes(), out)
    return got


def _export(export_args: list[str], simulate_args: list[str], tmp: Path) -> dict[str, bytes]:
    folder = tmp / "export"
    _crashdae(["export", *export_args, "--out", str(folder), "--build"])
    run = tmp / "run"
    run.mkdir()
    subprocess.run([str(folder / "simulate"), "--out", str(run), *simulate_args], check=True,
                   capture_output=True)
    return {name: _canonical(name, (run / name).read_bytes(), run, folder)
            for name in ("history.csv", "summary.json")}


def collect(words: list[str]) -> dict[str, dict[str, bytes]]:
    """The canonical files of every run whose name holds one of ``words`` (all runs if
    none)."""
    out = {}
    jobs = [(n, lambda tmp, a=a, f=f: _run(a, f, tmp)) for n, (a, f) in RUNS.items()]
    jobs += [(n, lambda tmp, e=e, s=s: _export(e, s, tmp)) for n, (e, s) in EXPORTS.items()]
    jobs = [(n, job) for n, job in jobs if not words or any(w in n.split() for w in words)]
    for name, job in jobs:
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            out[name] = job(Path(tmp))
        print(f"  {name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    return out


def _changed(old, new, where=""):
    """(paths whose kept value changed or went, paths new has that old had not)."""
    if isinstance(old, dict) and isinstance(new, dict):
        changed, added = [], [f"{where}.{k}" for k in new if k not in old]
        for k, v in old.items():
            c, a = _changed(v, new[k], f"{where}.{k}") if k in new else ([f"{where}.{k}"], [])
            changed, added = changed + c, added + a
        return changed, added
    return ([] if old == new else [where or "."]), []


def _kept_pairs(folder: Path, got: dict[str, dict[str, bytes]]):
    """(run, file name, kept bytes, new bytes) of every file that ``folder`` kept."""
    for run, files in got.items():
        for name, data in files.items():
            kept = folder / run / name
            if kept.exists():
                yield run, name, kept.read_bytes(), data


def contains(folder: Path, got: dict[str, dict[str, bytes]]) -> int:
    """Every kept file's values unchanged in ``got`` (JSON: new keys allowed)."""
    bad, runs = 0, 0
    for run, name, old, data in _kept_pairs(folder, got):
        runs += 1
        if name.endswith(".json") or name == "stdout":
            changed, added = _changed(json.loads(old), json.loads(data))
        else:
            changed, added = ([] if old == data else ["(bytes)"]), []
        bad += bool(changed)
        print(f"{'CHANGED' if changed else 'same'}: {run}: {name}"
              + (f": {', '.join(changed[:5])}" if changed else "")
              + (f" (new: {', '.join(sorted(set(a.split('.')[1] for a in added)))})" if added else ""))
    print(f"{runs - bad} of {runs} files keep every value")
    return 1 if bad else 0


def _flat_numbers(doc, where=""):
    """{path: number} of a JSON document (booleans and strings: compared as they are)."""
    if isinstance(doc, dict):
        return {k: v for key, val in doc.items() for k, v in _flat_numbers(val, f"{where}.{key}").items()}
    if isinstance(doc, list):
        return {k: v for i, val in enumerate(doc) for k, v in _flat_numbers(val, f"{where}[{i}]").items()}
    return {where or ".": doc}


def _relative_changes(name: str, old: bytes, new: bytes) -> dict[str, float]:
    """Each kept value's relative change (inf: gone, not a number, or text that differs).
    JSON numbers relative to themselves; CSV columns relative to the column's largest |value|."""
    if name.endswith(".json") or name == "stdout":
        a, b = _flat_numbers(json.loads(old)), _flat_numbers(json.loads(new))
        out = {}
        for k, v in a.items():
            w = b.get(k, object())
            num = lambda z: isinstance(z, (int, float)) and not isinstance(z, bool)
            if num(v) and num(w):
                out[k] = abs(v - w) / max(abs(v), abs(w)) if v != w else 0.0
            else:
                out[k] = 0.0 if v == w else float("inf")
        return out
    rows_a = list(csv.reader(io.StringIO(old.decode())))
    rows_b = list(csv.reader(io.StringIO(new.decode())))
    if rows_a[0] != rows_b[0] or len(rows_a) != len(rows_b):
        return {"(columns or rows)": float("inf")}
    try:
        A = [[float(c) for c in r] for r in rows_a[1:]]
        B = [[float(c) for c in r] for r in rows_b[1:]]
    except ValueError:
        return {"(text)": 0.0 if old == new else float("inf")}
    out = {}
    for j, col in enumerate(rows_a[0]):
        scale = max((abs(r[j]) for r in A), default=0.0)
        diff = max((abs(r[j] - q[j]) for r, q in zip(A, B)), default=0.0)
        out[col] = diff / scale if scale else (0.0 if diff == 0 else float("inf"))
    return out


def within(folder: Path, got: dict[str, dict[str, bytes]], rtol: float) -> int:
    """Every kept number within ``rtol`` relative in ``got``; the largest change of each file."""
    bad, runs = 0, 0
    for run, name, old, data in _kept_pairs(folder, got):
        runs += 1
        changes = _relative_changes(name, old, data)
        worst = max(changes, key=changes.get) if changes else "-"
        value = changes.get(worst, 0.0)
        bad += value > rtol
        print(f"{'OUTSIDE' if value > rtol else 'within'}: {run}: {name}: largest relative "
              f"change {value:.2e} ({worst})")
    print(f"{runs - bad} of {runs} files within {rtol:g}")
    return 1 if bad else 0


def main(argv: list[str]) -> int:
    if len(argv) < 2 or argv[0] not in ("record", "compare", "keep", "contains", "within",
                                        "update"):
        print("\n".join(__doc__.strip().splitlines()[2:12]), file=sys.stderr)
        return 2
    mode, path, words = argv[0], argv[1], argv[2:]
    rtol = None
    if mode == "within":
        if not words:
            print("within DIR RTOL: give the relative tolerance", file=sys.stderr)
            return 2
        rtol, words = float(words[0]), words[1:]
    if mode == "record" and words or mode == "update" and not words:
        print("record takes no run names; update needs them", file=sys.stderr)
        return 2
    files = collect(words)
    if mode == "keep":
        for run, named in files.items():
            (Path(path) / run).mkdir(parents=True, exist_ok=True)
            for name, data in named.items():
                (Path(path) / run / name).write_bytes(data)
        print(f"kept {sum(len(v) for v in files.values())} files of {len(files)} runs in {path}")
        return 0
    if mode == "contains":
        return contains(Path(path), files)
    if mode == "within":
        return within(Path(path), files, rtol)
    got = {run: {name: _digest(data) for name, data in named.items()} for run, named in files.items()}
    if mode == "record":
        Path(path).write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")
        print(f"recorded {sum(len(v) for v in got.values())} digests of {len(got)} runs in {path}")
        return 0
    if mode == "update":
        record = json.loads(Path(path).read_text())
        Path(path).write_text(json.dumps({**record, **got}, indent=1, sort_keys=True) + "\n")
        print(f"recorded anew: {', '.join(sorted(got))}")
        return 0
    want = {run: d for run, d in json.loads(Path(path).read_text()).items() if run in got}
    differ = [(run, f) for run in want for f in want[run] if got.get(run, {}).get(f) != want[run][f]]
    for run, f in differ:
        print(f"DIFFERS: {run}: {f}")
    total = sum(len(v) for v in want.values())
    print(f"{total - len(differ)} of {total} digests of {len(want)} runs identical")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

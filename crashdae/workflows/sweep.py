"""Parameter sweeps: a full factorial grid or rows from a CSV, run in parallel
(local processes, or an existing Dask distributed cluster), each finished run
appended at once to DIR/runs.csv.

An interrupted sweep resumes where it stopped: rows already in runs.csv are not
run again, a torn last line is dropped, nothing is counted twice.  A failing run
(bad value, solver failure) is recorded with its one-line reason and the sweep
goes on.  Each worker process builds the model and its compiled library once
(``aircraft.crash_model`` and the native library are cached per structure), so a
run costs a solve, not a build.
"""
from __future__ import annotations

import csv
import io
import itertools
import json
import os
import time
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from crashdae import cases
from crashdae.core.files import atomic_write_text, claim_folder
from crashdae.core.result import SolverError
from crashdae.core.schema import ConfigError
from crashdae.core.terminal import warning_lines
from crashdae.core.process import adaptive_allocation, one_blas_thread
from crashdae.workflows.run import prepare, simulate

SPEC_FILE = "sweep.json"
RUNS_FILE = "runs.csv"
#: from this many rows on, a row records only the signals its columns' rules read
#: (workflows/run.py ``only``): a crash row's solve 0.19 -> ~0.15 s, for one more
#: library to compile per structure (about 13 s of a 2-worker pool's time: worth it
#: beyond ~300 rows)
NARROW_RECORD_ROWS = 300
#: what a Dask worker that serves sweeps imports at its start
#: (``dask worker --preload crashdae.workflows.sweep``): otherwise its first row
#: imports crashdae, CasADi and SciPy (0.42-0.53 s), which a local pool's workers,
#: forked from this process, never do; its ``dask_setup`` then quietens the worker
#: (and a nanny or scheduler preloaded with it too)
WORKER_PRELOAD = __name__
#: a LocalCluster's keywords for the same: `dask scheduler --preload M` and `dask worker
#: ADDR --preload M --preload-nanny M` on the command line
CLUSTER_PRELOADS = {"preload": [WORKER_PRELOAD], "preload_nanny": [WORKER_PRELOAD],
                    "scheduler_kwargs": {"preload": [WORKER_PRELOAD]}}
#: a Dask server's periodic work besides the rows (docs/performance.md item 31): the
#: worker's statistical profiler (every 10 ms) is dropped, and these are slowed to the
#: given milliseconds (defaults 20, 500 and 100).  An idle default 2-worker cluster
#: took 1.0 s of CPU in 5 s, 10% of a 2-core machine that its rows then lack; 0.1 s so.
QUIET_CALLBACKS_MS = {"tick": 1000, "monitor": 5000, "memory_monitor": 1000}
PROFILER_CALLBACKS = ("profile", "profile-cycle")
#: a Dask sweep's task is a chunk of rows (``dask_chunks``): at most DASK_CHUNK_ROWS (an
#: interrupted sweep runs the chunks it had not recorded again) and at most
#: 1 / DASK_CHUNKS_PER_WORKER of a worker's share of the rows left
DASK_CHUNK_ROWS = 16
DASK_CHUNKS_PER_WORKER = 4


@dataclass
class SweepSpec:
    """What a sweep runs: the case (source, options, overrides), and one dict of --set
    values per row."""

    source: str
    options: dict = field(default_factory=dict)
    overrides: list = field(default_factory=list)
    solver: str = "native"
    keys: list = field(default_factory=list)
    rows: list = field(default_factory=list)     # list of lists of value strings

    def case(self, overrides: list[str] | None = None):
        """The sweep's case with ``overrides`` (default: the sweep's own)."""
        return cases.load(self.source, self.options,
                          self.overrides if overrides is None else overrides)

    @property
    def results(self) -> dict[str, str]:
        """Result column -> its dotted place in the run's summary."""
        if getattr(self, "_results", None) is None:
            self._results = self.case().sweep_columns()
        return self._results

    def columns(self) -> list[str]:
        return ["row", *self.keys, "status", "error", *self.results, "wall_s"]


def parse_range(text: str) -> tuple[str, list[str]]:
    """``KEY=start:stop:n`` -> (KEY, n values from start to stop)."""
    if "=" not in text:
        raise ConfigError("--param", text, "expected KEY=start:stop:n")
    key, rng = (s.strip() for s in text.split("=", 1))
    parts = rng.split(":")
    try:
        start, stop, n = float(parts[0]), float(parts[1]), int(parts[2])
        if len(parts) != 3:
            raise ValueError
    except (ValueError, IndexError):
        raise ConfigError("--param", key, f"expected start:stop:n, got {rng!r}") from None
    if n < 1 or not (np.isfinite(start) and np.isfinite(stop)):
        raise ConfigError("--param", key, f"need finite start and stop and n >= 1 (got {rng!r})")
    return key, [repr(float(v)) for v in np.linspace(start, stop, n)]


def grid_rows(ranges: list[str]) -> tuple[list[str], list[list[str]]]:
    pairs = [parse_range(r) for r in ranges]
    keys = [k for k, _ in pairs]
    return keys, [list(row) for row in itertools.product(*[v for _, v in pairs])]


def sample_rows(path) -> tuple[list[str], list[list[str]]]:
    """Rows of a CSV with a header of --set keys; values kept as text (a bad one fails
    its row, not the sweep)."""
    try:
        with open(path, newline="") as fh:
            table = list(csv.reader(fh))
    except OSError as exc:
        raise ConfigError(str(path), "", f"cannot read: {exc.strerror}") from None
    if not table or not table[0]:
        raise ConfigError(str(path), "", "no header row of keys")
    keys = [k.strip() for k in table[0]]
    rows = [r for r in table[1:] if any(c.strip() for c in r)]
    for i, r in enumerate(rows):
        if len(r) != len(keys):
            raise ConfigError(str(path), f"row {i + 1}", f"{len(r)} values for {len(keys)} keys")
    return keys, [[c.strip() for c in r] for r in rows]


# -- one run -------------------------------------------------------------------------
def run_row(spec: SweepSpec, index: int) -> dict:
    """Run row ``index``; never raises: failures come back as status and reason (the
    reason column of a row that ran holds its range warnings, if any)."""
    values = spec.rows[index]
    out = {"row": index, **dict(zip(spec.keys, values)), "status": "ok", "error": ""}
    wall0 = time.perf_counter()
    try:
        overrides = list(spec.overrides) + [f"{k}={v}" for k, v in zip(spec.keys, values)]
        with warnings.catch_warnings(record=True) as caught, one_blas_thread():
            warnings.simplefilter("always")
            out.update(_simulate(spec, overrides))
        out["error"] = "; ".join(warning_lines(caught))[:300]    # status ok: warnings only
    except ConfigError as exc:
        out.update(status="bad input", error=str(exc))
    except SolverError as exc:
        out.update(status="solver failed", error=str(exc).splitlines()[0][:300])
    except (ValueError, RuntimeError, ArithmeticError) as exc:
        out.update(status="failed", error=f"{type(exc).__name__}: {str(exc).splitlines()[0][:300]}")
    out["wall_s"] = f"{time.perf_counter() - wall0:.4f}"
    return out


def dask_rows(spec: SweepSpec, indices: list[int]) -> list[dict]:
    """``run_row`` of each of ``indices`` as one Dask task (``dask_chunks``): glibc's
    adaptive allocation first (core/process.py)."""
    adaptive_allocation()
    return [run_row(spec, i) for i in indices]


def dask_chunks(todo: list[int], workers: int) -> list[list[int]]:
    """``todo`` cut into a Dask sweep's tasks: a task costs the scheduler, the client
    and the worker's own loop some milliseconds of CPU besides its rows, which on a
    2-core machine the rows lack (docs/performance.md item 41), so rows go in chunks;
    each chunk is ``1 / DASK_CHUNKS_PER_WORKER`` of a worker's share of what is left
    (at most ``DASK_CHUNK_ROWS``), so the last ones are single rows and the workers
    end together."""
    chunks, start = [], 0
    while start < len(todo):
        left = len(todo) - start
        size = min(DASK_CHUNK_ROWS, -(-left // (DASK_CHUNKS_PER_WORKER * max(workers, 1))))
        chunks.append(todo[start:start + size])
        start += size
    return chunks


def dask_setup(server) -> None:
    """Dask's hook for a preload, on a worker, nanny or scheduler started with
    ``--preload crashdae.workflows.sweep`` (``--preload-nanny`` for a nanny): its
    diagnostics quietened (``QUIET_CALLBACKS_MS``) before they start.  A row's time is
    in compiled code, which the profiler cannot see into; a memory limit is then
    checked every second, not ten times a second."""
    for name in PROFILER_CALLBACKS:
        server.periodic_callbacks.pop(name, None)
    for name, ms in QUIET_CALLBACKS_MS.items():
        if name in server.periodic_callbacks:
            server.periodic_callbacks[name].callback_time = ms


class ClusterWarning(UserWarning):
    """A cluster that runs a sweep slower than it could."""


def check_preloaded(client) -> None:
    """One warning if some of the cluster's workers run Dask's profiler, i.e. were started
    without ``--preload`` of this module (``dask_setup``)."""
    # a lambda goes by value (with the tuple it reads): no import of crashdae needed there
    profiled = client.run(lambda dask_worker: bool(
        set(PROFILER_CALLBACKS) & set(dask_worker.periodic_callbacks)))
    if any(profiled.values()):
        warnings.warn(ClusterWarning(
            f"--scheduler: {sum(profiled.values())} of {len(profiled)} workers were started "
            f"without --preload {WORKER_PRELOAD}: Dask's profiler and ticks then take CPU "
            f"from the rows (10% of a 2-core machine; docs/theory.md, Sweeps)"), stacklevel=2)


def check_keys(spec: SweepSpec, origin: str) -> None:
    """Refused before any run: no rows, a key swept twice, a swept key also given by --set,
    a key the case does not have.  A bad *value* fails only its own row."""
    if not spec.rows:
        raise ConfigError(origin, "", "no rows to run")
    given = {o.split("=", 1)[0].strip() for o in spec.overrides}
    for i, key in enumerate(spec.keys):
        if key in spec.keys[:i]:
            raise ConfigError(origin, key, "swept twice")
        if key in given:
            raise ConfigError("--set", key, f"also swept by {origin}; give it once")
        try:
            spec.case(list(spec.overrides) + [f"{key}={spec.rows[0][i]}"])
        except ConfigError as exc:
            if exc.key.endswith(key) and (exc.reason.startswith("unknown key")
                                       or exc.reason == "no airbags in this case"):
                raise ConfigError(origin, key, exc.reason) from None


def _simulate(spec: SweepSpec, overrides: list[str]) -> dict:
    paths = list(spec.results.values())
    values = simulate(spec.case(overrides), solver=spec.solver, only=_only(spec)).values(paths)
    return {column: values[path] for column, path in spec.results.items()}


def _only(spec: SweepSpec) -> list[str] | None:
    """What a row records: only its columns' signals from NARROW_RECORD_ROWS rows on."""
    return list(spec.results.values()) if len(spec.rows) >= NARROW_RECORD_ROWS else None


# -- the runs file ---------------------------------------------------------------------
def _line(spec: SweepSpec, row: dict) -> str:
    buf = io.StringIO()
    cell = lambda v: "" if v is None else (repr(v) if isinstance(v, float) else str(v))
    csv.writer(buf).writerow([cell(row.get(c)) for c in spec.columns()])
    return buf.getvalue()


def finished_rows(out: Path, spec: SweepSpec) -> set[int]:
    """Rows runs.csv already holds; a torn last line (an interrupted write) is cut off."""
    path = out / RUNS_FILE
    if not path.exists():
        path.write_text(_line(spec, {c: c for c in spec.columns()}))
        return set()
    text = path.read_text()
    complete = text[:text.rfind("\n") + 1] if not text.endswith("\n") else text
    if complete != text:
        path.write_text(complete)
    rows = list(csv.reader(io.StringIO(complete)))
    if not rows or rows[0] != spec.columns():
        raise ConfigError(str(path), "", "its columns do not match this sweep")
    done = set()
    for r in rows[1:]:
        if len(r) == len(rows[0]):
            done.add(int(r[0]))
    return done


def run(spec: SweepSpec, out_dir, workers: int = 1, scheduler: str | None = None,
        progress: bool = True, connect_timeout_s: float = 20.0) -> dict:
    """Run every row not yet in DIR/runs.csv; returns counts of the whole sweep."""
    client = dask_client(scheduler, connect_timeout_s) if scheduler else None  # before any file
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    claim_folder(out, SPEC_FILE, asdict(spec), "sweep (resume needs the same request)")
    done = finished_rows(out, spec)
    todo = [i for i in range(len(spec.rows)) if i not in done]
    bar = tqdm(total=len(spec.rows), initial=len(done), unit="run", disable=not progress,
               dynamic_ncols=True, desc="sweep")
    with open(out / RUNS_FILE, "a", newline="") as fh:
        def record(row):
            fh.write(_line(spec, row))
            fh.flush()
            os.fsync(fh.fileno())
            bar.update(1)
        if client is not None:
            _run_dask(spec, todo, client, record)
        elif workers <= 1:
            warm(spec)
            for i in todo:
                record(run_row(spec, i))
        else:
            _run_local(spec, todo, workers, record)
    bar.close()
    sort_when_finished(out, spec)
    return summarise(out, spec)


def sort_when_finished(out: Path, spec: SweepSpec) -> None:
    """runs.csv in row order once every row is in it (appended in completion order)."""
    path = out / RUNS_FILE
    lines = path.read_text().splitlines(keepends=True)
    body = sorted(lines[1:], key=lambda line: int(line.split(",", 1)[0]))
    if len(body) == len(spec.rows) and body != lines[1:]:
        atomic_write_text(path, "".join(lines[:1] + body))


def warm(spec: SweepSpec) -> None:
    """Build the base case's model and solver, with the library its rows use, once in
    this process (workflows/run.py ``prepare``, the optimised library first): forked
    local workers inherit them (Dask workers build their own, once each)."""
    try:
        prepare(spec.case(), spec.solver, only=_only(spec))
    except ConfigError:
        return                          # the rows themselves will say what is wrong


#: a local pool worker's sweep, inherited at the fork: a task is then the row's index
#: alone, not the spec with every row (660 kB pickled and unpickled a task for 6,000
#: rows of 5 keys, 11 ms against a row's 160 ms)
_WORKER_SPEC: SweepSpec | None = None


def _hold_spec(spec: SweepSpec) -> None:
    global _WORKER_SPEC
    _WORKER_SPEC = spec


def _held_row(index: int) -> dict:
    return run_row(_WORKER_SPEC, index)


def _run_local(spec, todo, workers, record) -> None:
    warm(spec)
    # fork: the workers start with the built model and compiled library of this process
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("fork"),
                             initializer=_hold_spec, initargs=(spec,)) as pool:
        futures = [pool.submit(_held_row, i) for i in todo]
        try:
            for fut in as_completed(futures):
                record(fut.result())
        except KeyboardInterrupt:
            for fut in futures:
                fut.cancel()
            raise


def dask_client(scheduler: str, timeout_s: float):
    from distributed import Client
    try:
        return Client(scheduler, timeout=f"{timeout_s}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError("--scheduler", scheduler, f"cannot connect: {exc}") from None


def for_workers(spec: SweepSpec) -> SweepSpec:
    """The spec with the files it names (relative to this process's folder) made
    absolute: a cluster's workers run in folders of their own."""
    absolute = lambda v: str(Path(v).resolve()) if isinstance(v, str) and Path(v).is_file() else v
    return replace(spec, source=absolute(spec.source),
                   options={k: absolute(v) for k, v in spec.options.items()})


def _run_dask(spec, todo, client, record) -> None:
    from distributed import as_completed
    try:
        check_preloaded(client)
        held = client.scatter(for_workers(spec), broadcast=True, hash=False)   # once per worker
        workers = sum(client.nthreads().values())
        futures = [client.submit(dask_rows, held, chunk, pure=False)
                   for chunk in dask_chunks(todo, workers)]
        for fut in as_completed(futures):
            for row in fut.result():
                record(row)
    finally:
        client.close()


def summarise(out: Path, spec: SweepSpec) -> dict:
    with open(out / RUNS_FILE, newline="") as fh:
        rows = list(csv.DictReader(fh))
    failed = [r for r in rows if r["status"] != "ok"]
    return {"rows": len(spec.rows), "finished": len(rows), "failed": len(failed),
            "runs_csv": str(out / RUNS_FILE)}


def results_table(out_dir, spec: SweepSpec, most: int = 20, results: int = 4) -> str:
    """The finished runs as a small table: swept keys, status and the first ``results``
    result columns; past ``most`` rows, the lowest and highest by the first result."""
    rows = read_runs(out_dir)
    shown = list(spec.results)[:results]
    title = "every run"
    ok = [r for r in rows if r["status"] == "ok" and r[shown[0]] != ""]
    if len(rows) > most and ok:
        ranked = sorted(ok, key=lambda r: float(r[shown[0]]))
        half = most // 2
        rows = ranked[:half] + ranked[-half:] if len(ranked) > most else ranked
        title = f"lowest and highest {half} by {shown[0]}, of {len(ok)} finished"
    columns = ["row", *spec.keys, "status", *shown]
    width = {c: max(len(c), *(len(_short(r[c])) for r in rows)) for c in columns}
    lines = [f"{title}:", "  ".join(f"{c:>{width[c]}s}" for c in columns)]
    lines += ["  ".join(f"{_short(r[c]):>{width[c]}s}" for c in columns) for r in rows]
    return "\n".join(lines)


def _short(text: str) -> str:
    """A cell as printed: numbers to 5 significant digits."""
    try:
        return f"{float(text):.5g}"
    except ValueError:
        return text


def read_runs(out_dir) -> list[dict]:
    """runs.csv as dicts, ordered by row."""
    with open(Path(out_dir) / RUNS_FILE, newline="") as fh:
        return sorted(csv.DictReader(fh), key=lambda r: int(r["row"]))

"""Sweeps: bad rows recorded and counted, resume after a real interruption, Dask."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import given, strategies as st

from crashdae import bag
from crashdae.workflows import sweep
from crashdae.app.cli import main

BAG = "models/airbags/design1.toml"
GRID = ["--param", "bag.semi_axis_y_m=0.45:0.6:4", "--param", "bag.p0_gauge_Pa=2000:8000:4"]
RESULTS = bag.load_case(BAG).sweep_columns()


def _rows(out):
    return {int(r["row"]): r for r in sweep.read_runs(out)}


def test_bad_rows_are_recorded_and_the_sweep_exits_non_zero(tmp_path, capsys):
    samples = tmp_path / "rows.csv"
    # row 3: a fabric 500x as stretchy as Nieboer's, on which the fixed step fails
    samples.write_text("bag.semi_axis_y_m,bag.stretch_m2_per_N\n"
                       "0.5,2e-6\n-0.4,2e-6\nabc,2e-6\n0.5,1e-3\n0.55,2e-6\n")
    code = main(["sweep", BAG, "--samples", str(samples), "--out", str(tmp_path / "s"),
                 "--workers", "2", "--quiet", "--solver", "fixed"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 3
    assert err[-1] == (f"error: sweep: 3 of 5 runs failed (status and reason in "
                       f"{tmp_path / 's' / 'runs.csv'})")
    rows = _rows(tmp_path / "s")
    assert len(rows) == 5
    assert rows[0]["status"] == rows[4]["status"] == "ok"
    assert rows[1]["status"] == "bad input" and "must be > 0" in rows[1]["error"]
    assert rows[2]["status"] == "bad input" and "expected a number" in rows[2]["error"]
    assert rows[3]["status"] == "solver failed" and "failed at t =" in rows[3]["error"]
    assert float(rows[0]["peak_force_N"]) > 0 and rows[1]["peak_force_N"] == ""


def test_interrupted_sweep_resumes_to_the_same_rows(tmp_path):
    """Kill a real sweep (SIGKILL: no clean-up) once a few rows are written, resume it,
    and compare row by row with an uninterrupted sweep."""
    whole = tmp_path / "whole"
    assert main(["sweep", BAG, *GRID, "--out", str(whole), "--workers", "1", "--quiet"]) == 0
    cut = tmp_path / "cut"
    cmd = [sys.executable, "-m", "crashdae", "sweep", BAG, *GRID, "--out", str(cut),
           "--workers", "1", "--quiet", "--solver", "idas"]
    # idas (slower per run) so that the kill lands mid-sweep
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    runs = cut / "runs.csv"
    deadline = time.time() + 120
    while time.time() < deadline:
        if runs.exists() and runs.read_text().count("\n") >= 4:     # header + 3 rows
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = _rows(cut)
    assert 3 <= len(before) < 16, "the kill did not land mid-sweep"
    # resume with the same request (solver included): only the missing rows run
    assert main(["sweep", BAG, *GRID, "--out", str(cut), "--workers", "2", "--quiet",
                 "--solver", "idas"]) == 0
    after = _rows(cut)
    assert sorted(after) == list(range(16))
    assert sum(1 for _ in sweep.read_runs(cut)) == 16              # nothing counted twice
    for i, row in before.items():
        assert after[i] == row                                      # nothing redone
    reference = _rows(whole)
    for i in range(16):
        for key in RESULTS:            # idas against native: the solvers' tolerance apart
            assert float(after[i][key]) == pytest.approx(float(reference[i][key]), rel=1e-5)


def test_resume_refuses_a_different_request(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["sweep", BAG, "--param", "bag.semi_axis_y_m=0.45:0.5:2", "--out", str(out),
                 "--workers", "1", "--quiet"]) == 0
    assert main(["sweep", BAG, "--param", "bag.semi_axis_y_m=0.45:0.6:2", "--out", str(out),
                 "--workers", "1", "--quiet"]) == 2
    assert "different sweep" in capsys.readouterr().err


@given(st.lists(st.integers(0, 10_000), unique=True, max_size=400), st.integers(1, 8))
def test_a_dask_sweep_runs_every_row_once_in_chunks_that_shrink_to_one(todo, workers):
    chunks = sweep.dask_chunks(todo, workers)
    assert [i for chunk in chunks for i in chunk] == todo          # each once, in order
    sizes = [len(c) for c in chunks]
    assert all(1 <= n <= sweep.DASK_CHUNK_ROWS for n in sizes)
    assert sizes == sorted(sizes, reverse=True)
    # the last chunks are single rows: each worker's last task is one row long
    assert not todo or sizes[-min(workers, len(todo)):] == [1] * min(workers, len(todo))


def test_dask_local_cluster_gives_the_local_rows(tmp_path, monkeypatch, capsys):
    """The cluster's servers start preloaded (sweep.CLUSTER_PRELOADS) in another folder
    than the client's, which names the bag file relative to its own (the workers get it
    absolute); the preload leaves the workers without Dask's profiler and slows the
    servers' ticks and monitors, and the rows are the local ones."""
    distributed = pytest.importorskip("distributed")
    local = tmp_path / "local"
    assert main(["sweep", BAG, *GRID, "--out", str(local), "--workers", "2", "--quiet"]) == 0
    here = Path.cwd()
    monkeypatch.chdir(tmp_path)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None, **sweep.CLUSTER_PRELOADS) as cluster:
        monkeypatch.chdir(here)
        with distributed.Client(cluster.scheduler_address) as client:
            # lambdas go by value: the workers, in another folder, need not import this file
            servers = [*client.run(lambda dask_worker: {
                           k: pc.callback_time for k, pc in dask_worker.periodic_callbacks.items()}
                       ).values(), client.run_on_scheduler(lambda dask_scheduler: {
                           k: pc.callback_time for k, pc in dask_scheduler.periodic_callbacks.items()})]
        for callbacks in servers:
            assert not set(sweep.PROFILER_CALLBACKS) & set(callbacks)
            assert callbacks["tick"] == sweep.QUIET_CALLBACKS_MS["tick"]
            assert callbacks["monitor"] == sweep.QUIET_CALLBACKS_MS["monitor"]
        out = tmp_path / "dask"
        capsys.readouterr()
        assert main(["sweep", BAG, *GRID, "--out", str(out), "--scheduler",
                     cluster.scheduler_address, "--quiet"]) == 0
        assert "warning" not in capsys.readouterr().err
    a, b = _rows(local), _rows(out)
    assert sorted(a) == sorted(b) == list(range(16))
    for i in a:
        for key in RESULTS:
            assert a[i][key] == b[i][key]                  # same backend: the same digits


def test_a_cluster_started_without_the_preload_is_named_in_one_warning():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster.scheduler_address) as client:
        with pytest.warns(sweep.ClusterWarning, match="1 of 1 workers were started without "
                          "--preload crashdae.workflows.sweep"):
            sweep.check_preloaded(client)


def test_unreachable_scheduler_is_refused_before_any_file(tmp_path):
    from crashdae.core.schema import ConfigError
    spec = sweep.SweepSpec(BAG, keys=["bag.semi_axis_y_m"], rows=[["0.5"]])
    out = tmp_path / "s"
    with pytest.raises(ConfigError, match="cannot connect"):
        sweep.run(spec, out, scheduler="tcp://127.0.0.1:9", progress=False,
                  connect_timeout_s=1)
    assert not out.exists()


def _at(doc, path):
    for part in path.split("."):
        doc = doc[part]
    return doc


def test_crash_sweep_columns_are_the_summary_names_sorted_by_row(tmp_path, capsys):
    """runs.csv's result columns are summary.json's dotted paths with the same values;
    its rows are in grid order once complete; the terminal shows them as a table."""
    from crashdae import crash
    short = ["scenario.t_end_s=0.03"]
    out = tmp_path / "s"
    assert main(["sweep", "models/eh101.toml", "--airbags", "design1", "--param",
                 "airbag.bag.p0_gauge_Pa=3000:5000:3", "--set", short[0], "--out", str(out),
                 "--workers", "2", "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "row  airbag.bag.p0_gauge_Pa  status  peaks_g.pilot" in printed
    lines = (out / "runs.csv").read_text().splitlines()
    assert [line.split(",")[0] for line in lines[1:]] == ["0", "1", "2"]
    row = sweep.read_runs(out)[2]
    summary = crash.simulate(crash.load("models/eh101.toml", 1, "design1", overrides=[
        *short, "airbag.bag.p0_gauge_Pa=5000.0"]), solver="native").summary()
    columns = [c for c in lines[0].split(",") if c not in
               ("row", "airbag.bag.p0_gauge_Pa", "status", "error", "wall_s")]
    assert "occupants.pilot.dri" in columns and "peaks_g.passenger" in columns
    for column in columns:
        want = _at(summary, column)
        assert (row[column] == "") if want is None else float(row[column]) == want, column


def test_each_row_computes_with_one_blas_thread(tmp_path, monkeypatch):
    """core/process.py: a row runs with one BLAS thread whatever its caller's limit (here
    2, set around the sweep), so that a worker's OpenBLAS threads do not spin on the
    other worker's core; the caller's limit is back afterwards."""
    import numpy  # noqa: F401  (OpenBLAS loaded)
    from threadpoolctl import threadpool_info, threadpool_limits
    blas = lambda: {i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}
    seen = []
    monkeypatch.setattr(sweep, "_simulate", lambda spec, overrides: seen.append(blas()) or {})
    spec = sweep.SweepSpec(BAG, keys=["bag.semi_axis_y_m"], rows=[["0.5"], ["0.55"]])
    with threadpool_limits(limits=2, user_api="blas"):
        outside = blas()
        sweep.run(spec, tmp_path / "s", progress=False)
        assert blas() == outside
    assert outside == {min(2, os.cpu_count())} and seen == [{1}, {1}]


def test_a_dask_task_keeps_numpy_arrays_on_the_heap():
    """core/process.py: a process started with MALLOC_TRIM_THRESHOLD_ set (as a Dask
    nanny starts its worker) maps every 200 kB numpy temporary afresh, 49 pages each
    (two a loop: y * 2 and + 1); after adaptive_allocation(), which dask_rows calls, the
    heap keeps them: fewer page faults than loops."""
    code = ("import resource, numpy as np\n"
            "from crashdae.core.process import adaptive_allocation\n"
            "y = np.ones(25001)\n"
            "def faults():\n"
            "    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt\n"
            "    for _ in range(100):\n"
            "        (y * 2.0 + 1.0).sum()\n"
            "    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0\n"
            "before = faults()\n"
            "assert adaptive_allocation()\n"
            "faults()\n"
            "print(before, faults())\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**os.environ, "MALLOC_TRIM_THRESHOLD_": "65536"}, check=True)
    before, after = map(int, out.stdout.split())
    assert before >= 100 * 49 and after < 100, (before, after)


@pytest.mark.parametrize("source, options", [
    (BAG, {}), ("models/eh101.toml", {"test": "1", "airbags": "design1", "seats": "stroking"})])
def test_a_rows_values_are_the_whole_summarys(source, options):
    """Run.values (a sweep row's columns, read from their own rules where each is placed
    by one) gives the whole summary's values to the bit; both kinds' columns take that
    path (a crash summary's readings, filters first, are 90% of its time), and a path
    that only a reading places (the CFC-filtered peaks) takes the whole summary.  A run
    that records only the signals those rules read (a long sweep's rows: simulate's
    ``only``, another compiled library) gives the same values to the bit."""
    from crashdae.analysis.summary import read_paths, signals_read
    from crashdae.workflows.run import simulate
    case = sweep.SweepSpec(source, options).case()
    run = simulate(case, solver="native")
    paths = list(case.sweep_columns().values())
    summary = run.summary()
    whole = {}
    for path in paths:
        doc = summary
        for part in path.split("."):
            doc = doc[part]
        whole[path] = doc
    assert run.values(paths) == whole
    rules = case.plan(run.model).summary_rules()
    assert len(signals_read(rules, paths)) < len(case.plan(run.model).recorded(run.model))
    assert simulate(case, solver="native", only=paths).values(paths) == whole
    assert read_paths(run.result, rules, paths) is not None
    if source != BAG:
        filtered = "filtered_peaks_g.CFC60.pilot"
        assert read_paths(run.result, rules, paths + [filtered]) is None
        assert run.values([filtered]) == {filtered: summary["filtered_peaks_g"]["CFC60"]["pilot"]}


class _SpecNotPickled(sweep.SweepSpec):
    """A spec that fails if pickled: a task must carry its row's index, not the spec."""

    def __reduce_ex__(self, protocol):
        raise AssertionError("the sweep's spec was pickled for a task")


def test_a_local_task_is_the_rows_index_not_the_spec(tmp_path):
    """workflows/sweep.py: the pool's workers hold the spec from the fork; pickling it with
    every row into each task cost 11 ms a row for 6,000 rows of 5 keys."""
    rows = [["0.5"], ["0.55"], ["0.6"]]
    spec = _SpecNotPickled(BAG, keys=["bag.semi_axis_y_m"], rows=rows)
    counts = sweep.run(spec, tmp_path / "s", workers=2, progress=False)
    assert counts["finished"] == 3 and counts["failed"] == 0, counts
    plain = sweep.SweepSpec(BAG, keys=["bag.semi_axis_y_m"], rows=rows)
    sweep.run(plain, tmp_path / "plain", workers=1, progress=False)
    kept = lambda out: [{k: v for k, v in r.items() if k != "wall_s"} for r in sweep.read_runs(out)]
    assert kept(tmp_path / "s") == kept(tmp_path / "plain")

"""crashdae optimize (workflows/optimize): the specification's checks, one short
optimisation end to end (files, resume, a different request refused, the optimum a
design file the crash takes), and the measures' gradients against central
differences of full runs."""
import json
from pathlib import Path

import numpy as np
import pytest

from crashdae.core.schema import ConfigError
from crashdae.workflows.optimize.gradcheck import gradient_check
from crashdae.workflows.optimize.problem import Evaluator
from crashdae.workflows.optimize.spec import load_spec
from crashdae.workflows.optimize.workflow import optimize
from conftest import crashdae

ROOT = Path(__file__).resolve().parents[1]
EH101 = ROOT / "models" / "eh101.toml"

#: test 1 cut at 0.15 s (the occupants' DRI and lumbar peaks are at 0.10-0.13 s, the
#: bags' largest crush at 0.156 s is then the cut's), two vent variables, 3 iterations
SHORT = f'''
description = "test: design 1's vent on a short test 1"
aircraft = "{EH101}"
airbags = "design1"
set = ["airbag.bag.vent.model='orifice'", "airbag.bag.vent.rate_Pa_per_s=0"]
[variables."airbag.bag.vent.area_m2"]
lower = 0.005
upper = 0.08
scale = 0.01
start = 0.03
[variables."airbag.bag.vent.burst_gauge_Pa"]
lower = 5000.0
upper = 80000.0
scale = 10000.0
start = 40000.0
[[cases]]
name = "short1"
test = "1"
set = ["scenario.t_end_s=0.15"]
[objective]
kind = "worst_dri"
[constraints]
dri_max = false
[optimizer]
max_iterations = 3
'''


@pytest.fixture(scope="module")
def optimised(tmp_path_factory):
    folder = tmp_path_factory.mktemp("opt")
    spec = folder / "short.toml"
    spec.write_text(SHORT)
    doc = optimize(spec, folder / "out", workers=1)
    return spec, folder / "out", doc


def test_the_optimum_is_reported_verified_and_written(optimised):
    spec, out, doc = optimised
    assert set(doc["variables"]) == {"airbag.bag.vent.area_m2", "airbag.bag.vent.burst_gauge_Pa"}
    assert doc["evaluations"] >= 2 and doc["feasible"] in (True, False)
    assert doc["kkt_residual"] is not None and doc["kkt_residual"] >= 0
    # the worst DRI objective is tau / 17.7: at the optimum tau is the worst KS DRI
    worst = max(doc["verification"]["optimum"]["summary"]["dri"], 0)
    assert doc["objective"] * 17.7 == pytest.approx(worst, rel=0.01)
    assert len(doc["verification"]["perturbations"]) == 4
    for name in ("evaluations.jsonl", "history.csv", "optimum.toml", "report.md",
                 "convergence.png", "occupants.png", "result.json"):
        assert (out / name).stat().st_size > 0, name
    rows = (out / "history.csv").read_text().splitlines()
    assert rows[0].startswith("start,iteration,airbag.bag.vent.area_m2")
    assert len(rows) >= 2


def test_the_optimum_file_is_a_design_the_crash_takes(optimised):
    _, out, doc = optimised
    run = crashdae("crash", str(EH101), "--airbags", str(out / "optimum.toml"), "--solver",
                   "native", "--seats", "stroking", "--set", "scenario.t_end_s=0.15", "--json")
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    dri = max(o["dri"] for o in summary["occupants"].values())
    assert dri == pytest.approx(doc["verification"]["optimum"]["summary"]["dri"], rel=1e-6)


def test_a_second_run_resumes_from_the_recorded_evaluations(optimised):
    spec, out, doc = optimised
    again = optimize(spec, out, workers=1)
    assert again["solved_here"] == 0
    assert again["variables"] == doc["variables"]


def test_another_request_in_the_same_folder_is_refused(optimised):
    spec, out, _ = optimised
    run = crashdae("optimize", str(spec), "--out", str(out), "--starts", "3")
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        f"error: --out: {out}: holds the results of a different optimisation (spec or options "
        "changed) (request.json differs): give another folder"]


def test_measure_gradients_match_central_differences_of_full_runs(optimised, tmp_path):
    """At the start design (clearance 2% from bottoming: the differences' steps stay off
    the C1 onset of a bag's flattening, where the optimum sits and second derivatives
    jump)."""
    spec, out, doc = optimised
    evaluator = Evaluator(load_spec(spec), tmp_path)
    rows = gradient_check(evaluator, [0.03, 40000.0])
    assert len(rows) > 10
    bad = [r for r in rows if not r["ok"]]
    assert bad == [], bad[:3]


@pytest.mark.parametrize("edit, key", [
    ('[variables."airbag.bag.vent.area_m2"]\nlower = 0.005', "variables.airbag.bag.vent.area_m2"),
    ("[optimizer]\nmax_iterations = 3", "optimizer.method"),
    ('[objective]\nkind = "worst_dri"', "objective.kind"),
    ("[constraints]\ndri_max = false", "constraints.dri_maxx"),
])
def test_a_bad_specification_is_refused_in_one_line(tmp_path, edit, key):
    broken = {
        "variables.airbag.bag.vent.area_m2": SHORT.replace("upper = 0.08\n", "upper = 0.001\n", 1),
        "optimizer.method": SHORT.replace(edit, edit + '\nmethod = "newton"'),
        "objective.kind": SHORT.replace(edit, '[objective]\nkind = "smallest"'),
        "constraints.dri_maxx": SHORT.replace(edit, "[constraints]\ndri_maxx = 17"),
    }[key]
    path = tmp_path / "bad.toml"
    path.write_text(broken)
    with pytest.raises(ConfigError) as err:
        load_spec(path)
    assert err.value.key == key
    run = crashdae("optimize", str(path), "--out", str(tmp_path / "out"))
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {path}: {key}: ")
    assert not (tmp_path / "out").exists()


def test_load_cases_on_a_dask_cluster_give_the_local_measures(optimised, tmp_path):
    distributed = pytest.importorskip("distributed")
    spec, _, _ = optimised
    two = tmp_path / "two.toml"
    two.write_text(SHORT + '[[cases]]\nname = "short1_rigid"\ntest = "1"\nseats = "rigid"\n'
                           'set = ["scenario.t_end_s=0.15"]\n')
    x = np.array([0.03, 40000.0])
    (tmp_path / "local").mkdir(), (tmp_path / "dask").mkdir()
    local = Evaluator(load_spec(two), tmp_path / "local", workers=2)(x)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster.scheduler_address) as client:
        remote = Evaluator(load_spec(two), tmp_path / "dask", client=client)(x)
    for case in ("short1", "short1_rigid"):
        for name, m in local["cases"][case]["measures"].items():
            assert remote["cases"][case]["measures"][name]["value"] == m["value"]   # same digits
            assert remote["cases"][case]["measures"][name]["grad"] == m["grad"]


@pytest.mark.parametrize("option, reason", [(["--starts", "0"], "error: --starts: must be >= 1 (got 0)"),
                                            (["--front", "1"], "error: --front: 0 (none) or at least 2 points (got 1)"),
                                            (["--workers", "0"], "error: --workers: must be >= 1 (got 0)")])
def test_bad_options_are_refused_in_one_line_before_any_file(tmp_path, option, reason):
    run = crashdae("optimize", str(ROOT / "models" / "optimisation" / "test1_vent.toml"),
                   "--out", str(tmp_path / "out"), *option)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [reason]
    assert not (tmp_path / "out").exists()


def test_the_front_has_its_two_ends_and_the_paper_designs(tmp_path):
    """--front 2 on a volume objective over the bag height (2 iterations: the pipeline,
    not the optimum): its ends (lowest worst DRI, smallest bag with no DRI limit),
    front.csv, front.png and the paper's designs evaluated on the same case."""
    spec = tmp_path / "front.toml"
    spec.write_text(SHORT.replace('[variables."airbag.bag.vent.burst_gauge_Pa"]\nlower = 5000.0\n'
                                  'upper = 80000.0\nscale = 10000.0\nstart = 40000.0\n',
                                  '[variables."airbag.bag.semi_axis_y_m"]\nlower = 0.45\nupper = 0.6\n'
                                  'scale = 0.1\nstart = 0.5\n')
                    .replace('kind = "worst_dri"', 'kind = "volume"')
                    .replace("max_iterations = 3", "max_iterations = 2"))
    doc = optimize(spec, tmp_path / "out", workers=1, front=2)
    front = doc["front"]
    assert front["size"] == "volume" and len(front["points"]) == 2
    assert all(p["epsilon_dri"] is None and p["size"] > 0 and p["worst_dri"] > 0
               for p in front["points"])                           # the two ends: no DRI bound
    assert [d["design"] for d in front["paper_designs"]] == ["design1", "design2", "design3"]
    assert all(d["worst_dri"] > 0 and d["size"] > 0 for d in front["paper_designs"])
    assert (tmp_path / "out" / "front.png").stat().st_size > 0
    assert len((tmp_path / "out" / "front.csv").read_text().splitlines()) == 3


def test_the_optimum_file_holds_the_tied_keys_and_lists_the_others(tmp_path):
    """optimum.toml: airbag.bag.* values go into the design file; a position group's keys
    and keys outside the bag are listed as the --set lines they need."""
    import tomllib
    from crashdae.workflows.optimize.workflow import optimum_toml
    path = tmp_path / "spec.toml"
    path.write_text(SHORT.replace('airbags = "design1"', 'airbags = "positions"'))
    spec = load_spec(path)
    text = optimum_toml(spec, {"airbag.bag.vent.area_m2": 0.031, "airbag[aft].bag.semi_axis_y_m": 0.8,
                               "seats.pilot.limit_load_N": 9000.0})
    design = tomllib.loads(text)
    assert design["bag"]["semi_axis_y_m"] == 0.75        # the aircraft's default design, design 2
    assert design["bag"]["vent"] == {**design["bag"]["vent"], "model": "orifice", "area_m2": 0.031}
    assert "# also: --set airbag[aft].bag.semi_axis_y_m=0.8\n" in text
    assert "# also: --set seats.pilot.limit_load_N=9000.0\n" in text

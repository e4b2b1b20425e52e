"""Command line: outputs, and one-line errors with exit code 2 for bad input."""
import csv
import json
import os
import subprocess
import sys
import shutil
from pathlib import Path

import numpy as np

import pytest

from crashdae.codegen import first_use
from conftest import crashdae

ROOT = Path(__file__).resolve().parents[1]
DESIGN1 = str(ROOT / "models" / "airbags" / "design1.toml")


def test_every_subcommand_has_help():
    for sub in ([], ["bag"], ["springs"], ["crash"], ["study"]):
        out = crashdae(*sub, "--help")
        assert out.returncode == 0 and "usage:" in out.stdout


def test_bag_out_and_json(tmp_path):
    out = crashdae("bag", DESIGN1, "--out", str(tmp_path / "run"), "--json")
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["end_reason"] == "max_compression"
    for key in ("peak_force_N", "max_displacement_m", "peak_deceleration_g", "end_time_s"):
        assert summary[key] > 0
    for key in ("steps", "residual_evals", "jacobian_evals", "newton_iters", "wall_s"):
        assert summary["solver"][key] > 0
    with open(tmp_path / "run" / "history.csv") as fh:
        rows = list(csv.DictReader(fh))
    for col in ("t_s", "displacement_m", "velocity_mps", "force_N", "pressure_gauge_Pa",
                "volume_m3", "accel_g"):
        assert col in rows[0]
    assert float(rows[-1]["t_s"]) == pytest.approx(summary["end_time_s"], rel=1e-9)
    assert max(float(r["force_N"]) for r in rows) == pytest.approx(summary["peak_force_N"])
    on_disk = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert on_disk["peak_force_N"] == summary["peak_force_N"]


def test_set_overrides_are_typed_and_applied():
    base = json.loads(crashdae("bag", DESIGN1, "--json").stdout)
    rigid = json.loads(crashdae("bag", DESIGN1, "--json", "--set", "bag.stretch_m2_per_N=0").stdout)
    assert rigid["max_displacement_m"] < base["max_displacement_m"]   # no stretch: stiffer
    orifice = crashdae("bag", DESIGN1, "--json", "--set", "bag.vent.model=orifice",
                       "--set", "bag.vent.rate_Pa_per_s=0", "--set", "bag.vent.area_m2=0.02")
    assert orifice.returncode == 0, orifice.stderr


def test_springs_prints_table_with_paper_values():
    out = crashdae("springs", DESIGN1, "--springs-per-bag", "2")
    assert out.returncode == 0, out.stderr
    assert "Table 2" in out.stdout and "72.83" in out.stdout       # paper F2, 2 springs


BAD = [
    (["bag", "missing.toml"], "missing.toml: no such file"),
    (["bag", DESIGN1, "--set", "bag.gamma=1.0"], "--set: bag.gamma: must be > 1"),
    (["bag", DESIGN1, "--set", "bag.colour=3"], "--set: bag.colour: unknown key"),
    (["bag", DESIGN1, "--set", "impactor.mass_kg=heavy"], "impactor.mass_kg: expected a number"),
    (["bag", DESIGN1, "--set", "impactor.mass_kg=-1"], "impactor.mass_kg: must be > 0"),
    (["bag", DESIGN1, "--set", "bag.semi_axis_y_m=0"], "bag.semi_axis_y_m: must be > 0"),
    (["bag", DESIGN1, "--set", "bag.vent.model=jet"], "bag.vent.model: must be one of"),
    (["bag", DESIGN1, "--set", "bag.p0_gauge_Pa=-2e5"], "bag.p0_gauge_Pa: absolute pressure below vacuum"),
    (["bag", DESIGN1, "--set", "novalue"], "--set: novalue: expected KEY=VALUE"),
    (["bag", DESIGN1, "--rtol", "1e-20"], "--rtol: must be in"),
    (["springs", DESIGN1, "--springs-per-bag", "0"], "--springs-per-bag: must be >= 1"),
    (["bag", DESIGN1, "--set", "bag.p0_gauge_Pa=nan"], "bag.p0_gauge_Pa: must be a finite number"),
    (["bag", DESIGN1, "--set", "impactor.mass_kg=inf"], "impactor.mass_kg: must be a finite number"),
    (["bag", DESIGN1, "--set", "bag.p0_gauge_Pa=4000", "--set", "bag.p0_gauge_Pa=5000"],
     "--set: bag.p0_gauge_Pa: set twice"),
    (["crash", "models/eh101.toml", "--set", "nodes.u1.mass_kg=-inf"],
     "nodes.u1.mass_kg: must be a finite number"),
    (["crash", "models/eh101.toml", "--set", "belly.cabin.force_N=[1e5, nan, 3e5, 4e5]"],
     "belly.cabin.force_N: every entry must be a finite number"),
]


@pytest.mark.parametrize("args,message", BAD)
def test_bad_input_one_line_exit_2(args, message):
    out = crashdae(*args)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0]
    assert "Traceback" not in out.stderr


@pytest.mark.parametrize("content,message", [
    ("[impactor\nmass_kg = 1", "TOML syntax"),
    ("[impactor]\nmass_kg = 1\nvelocity_mps = 10\n[bag]\nsemi_axis_x_m = 0.6\n", "bag.semi_axis_y_m: missing"),
    ("[impactor]\nmass_kg = 1\nvelocity_mps = 10\nweight = 3\n", "impactor.weight: unknown key"),
])
def test_bad_file_names_file_and_key(tmp_path, content, message):
    path = tmp_path / "case.toml"
    path.write_text(content)
    out = crashdae("bag", str(path))
    assert out.returncode == 2
    assert out.stderr.strip().startswith(f"error: {path}") and message in out.stderr


def test_solver_failure_reports_time_state_and_reason():
    # a fabric 500x as stretchy as Nieboer's: the fixed step's equations turn NaN near the
    # bottom (the adaptive backends locate the bottoming there instead)
    out = crashdae("bag", DESIGN1, "--solver", "fixed", "--set", "bag.stretch_m2_per_N=1e-3")
    assert out.returncode == 3
    lines = out.stderr.strip().splitlines()
    errors = [ln for ln in lines if not ln.startswith("warning: ")]
    assert len(errors) == 1 and "Traceback" not in out.stderr
    assert "fixed failed at t = 0.095 s" in errors[0] and "not-a-number" in errors[0]
    assert "displacement_m=0.97" in errors[0]


def test_a_failed_run_writes_its_history_and_a_summary_that_names_the_failure(tmp_path):
    """The files up to the failure (the fixed step's last good chunk of 500 steps), a
    summary with end_reason solver_failed and the failure's time and cause, exit 3."""
    out = crashdae("bag", DESIGN1, "--solver", "fixed", "--set", "bag.stretch_m2_per_N=1e-3",
                   "--out", str(tmp_path))
    assert out.returncode == 3 and "up to the failure at t = 0.095" in out.stdout
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["end_reason"] == "solver_failed"
    assert summary["failure"]["backend"] == "fixed" and "not-a-number" in summary["failure"]["cause"]
    history = np.loadtxt(tmp_path / "history.csv", delimiter=",", skiprows=1)
    assert 0.09 < history[-1, 0] <= summary["failure"]["t_s"]
    assert summary["max_displacement_m"] == pytest.approx(history[:, 1].max())


EH101 = str(ROOT / "models" / "eh101.toml")


def test_crash_json_and_out(tmp_path):
    out = crashdae("crash", EH101, "--test", "1", "--airbags", "design2", "--airbag-model",
                   "spring", "--json", "--out", str(tmp_path / "c"))
    assert out.returncode == 0, out.stderr
    s = json.loads(out.stdout)
    for key in ("peaks_g", "t_peak_s", "t_rebound_s", "solver", "filtered_peaks_g", "energy"):
        assert key in s
    assert set(s["peaks_g"]) == {"pilot", "passenger", "engine"}
    for key in ("name", "steps", "residual_evals", "jacobian_evals", "wall_s"):
        assert key in s["solver"]
    with open(tmp_path / "c" / "history.csv") as fh:
        header = fh.readline().strip().split(",")
    for col in ("t_s", "pilot_accel_g", "passenger_accel_g", "engine_accel_g",
                "cabin_airbag_force_N", "kinetic_energy_J"):
        assert col in header


@pytest.mark.parametrize("args,message", [
    (["--airbags", "design9"], "--airbags: design9: not none, a shipped design"),
    (["--test", "7"], "--test: 7: not a paper test (1, 2 or 3) nor a scenario file"),
    (["--test", "12"], "--test: 12: not a paper test"),
    (["--airbags", "missing.toml"], "missing.toml: no such file"),
    (["--set", "nodes.u9.mass_kg=-3"], "--set: nodes.u9.mass_kg: must be > 0"),
    (["--set", "nodes.u99.mass_kg=3"], "--set: nodes.u99.mass_kg: unknown key"),
    (["--set", "scenario.gear=sideways"], "--set: scenario.gear: must be one of"),
    (["--airbags", "design1", "--set", "airbag.bag.gamma=0.5"], "--set: airbag.bag.gamma: must be > 1"),
    (["--set", "airbag.bag.gamma=1.3"], "no airbags in this case"),
    (["--set", "gear.nose.gas_volume_m3=1e-4"], "must exceed piston area x stroke"),
])
def test_crash_bad_input(args, message):
    out = crashdae("crash", EH101, *args)
    assert out.returncode == 2, out.stderr
    line = out.stderr.strip()
    assert len(line.splitlines()) == 1 and line.startswith("error: ") and message in line


def test_crash_bad_aircraft_file(tmp_path):
    text = (ROOT / "models" / "eh101.toml").read_text().replace('["u1", "u2", "floor_long"]',
                                                                '["u1", "u2", "steel"]')
    path = tmp_path / "plane.toml"
    path.write_text(text)
    out = crashdae("crash", str(path))
    assert out.returncode == 2
    assert f"error: {path}: structure.beams[0]: expected [node, other node, section]" in out.stderr


def test_outputs_are_replaced_atomically_and_runs_are_deterministic(tmp_path, monkeypatch):
    """Two runs of the same command write byte-identical files; a writer interrupted
    mid-file leaves the earlier result intact and no temporary file behind."""
    from crashdae import bag
    case = bag.load_case(DESIGN1)
    run = bag.simulate(case)
    run.write(tmp_path)
    first = (tmp_path / "history.csv").read_bytes(), (tmp_path / "summary.json").read_text()
    bag.simulate(case).write(tmp_path)
    assert (tmp_path / "history.csv").read_bytes() == first[0]
    strip = lambda text: {k: v for k, v in json.loads(text).items() if k != "solver"}
    assert strip((tmp_path / "summary.json").read_text()) == strip(first[1])

    real_savetxt = np.savetxt

    class Interrupted(Exception):
        pass

    def dying_savetxt(fh, data, **kw):
        real_savetxt(fh, data[:50], **kw)          # 50 rows written, then the writer dies
        raise Interrupted

    monkeypatch.setattr(np, "savetxt", dying_savetxt)
    with pytest.raises(Interrupted):
        run.write(tmp_path)
    assert (tmp_path / "history.csv").read_bytes() == first[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["history.csv", "summary.json"]


#: CLI misuse (issue 11): each is one `error:` line with exit 2, before any run.
#: {file} is an existing plain file, {dir} an existing folder.
MISUSE = [
    ([], "crashdae: the following arguments are required: command"),
    (["bag"], "crashdae bag: the following arguments are required: case"),
    (["bag", DESIGN1, "--solver", "rk4"], "argument --solver: invalid choice"),
    (["bag", DESIGN1, "--dt", "1e-4"], "--dt: is for --solver fixed"),
    (["bag", DESIGN1, "--solver", "fixed", "--rtol", "1e-6"], "--rtol: is for the adaptive"),
    (["bag", DESIGN1, "--solver", "fixed", "--dt", "inf"], "--dt: must be within (0, 0.001] s"),
    (["bag", DESIGN1, "--solver", "fixed", "--dt", "nan"], "--dt: must be within"),
    (["bag", DESIGN1, "--atol", "inf"], "simulation.atol: must be a finite number"),
    (["bag", DESIGN1, "--out", "{file}"], "--out: {file}: exists and is not a folder"),
    (["bag", DESIGN1, "--out", "{file}/sub"], "--out: {file}/sub: cannot make the folder"),
    (["bag", "{dir}"], "{dir}: is a folder, not a model file"),
    (["bag", "/dev/null"], "/dev/null: is not a regular file"),
    (["crash", "models/eh101.toml", "--out", "{file}"], "--out: {file}: exists and is not"),
    (["study", "paper", "--out", "{dir}", "--jobs", "0"], "--jobs: must be >= 1"),
    (["study", "paper", "--out", "{file}"], "--out: {file}: exists and is not a folder"),
    (["study", "bag", "--out", "{dir}", "--write"], "--write: only the calibration study"),
    (["study", "bag", "--out", "{dir}", "--solver", "idas"], "--solver: idas: only the paper"),
    (["sweep", DESIGN1, "--param", "foo=1:2:2", "--out", "{dir}/s"], "--param: foo: unknown key"),
    (["sweep", DESIGN1, "--param", "bag.p0_gauge_Pa=1:2:2", "--param", "bag.p0_gauge_Pa=3:4:2",
      "--out", "{dir}/s"], "--param: bag.p0_gauge_Pa: swept twice"),
    (["sweep", DESIGN1, "--param", "bag.p0_gauge_Pa=1:2:2", "--set", "bag.p0_gauge_Pa=3",
      "--out", "{dir}/s"], "--set: bag.p0_gauge_Pa: also swept by --param; give it once"),
    (["sweep", "models/eh101.toml", "--param", "airbag.bag.p0_gauge_Pa=1:2:2", "--out",
      "{dir}/s"], "--param: airbag.bag.p0_gauge_Pa: no airbags in this case"),
    (["sweep", DESIGN1, "--param", "bag.p0_gauge_Pa=1:2:2", "--samples", "{file}",
      "--out", "{dir}/s"], "give --param ranges or --samples"),
    (["sweep", DESIGN1, "--samples", "{file}", "--out", "{dir}/s"], "no header row of keys"),
    (["sweep", DESIGN1, "--param", "bag.p0_gauge_Pa=1:2:2", "--out", "{file}"],
     "--out: {file}: exists and is not a folder"),
    (["sens", DESIGN1, "--test", "1"], "--test: is for an aircraft"),
    (["export", "models/eh101.toml", "--airbag-model", "gas", "--out", "{dir}/x"],
     "--airbag-model: needs --airbags"),
    (["crash", "models/eh101.toml", "--airbag-model", "spring"], "--airbag-model: needs --airbags"),
    (["crash", "models/eh101.toml", "--seats", "soft"], "argument --seats: invalid choice"),
    (["crash", "models/eh101.toml", "--seats", "stroking", "--set",
      "seats.pilot.stroking_mass_kg=200"], "seats.pilot.stroking_mass_kg: must be below nodes.pilot"),
    (["crash", "models/eh101.toml", "--set", "seats.pilot.force_N=[9950.0]"],
     "seats.pilot.force_N: needs one force per stroke point"),
    (["crash", "models/eh101.toml", "--set", "seats.passenger.force_N=[500.0, 9950.0]"],
     "seats.passenger.force_N[0]: must exceed the stroking mass's weight"),
    (["sens", DESIGN1, "--seats", "stroking"], "--seats: is for an aircraft"),
]


@pytest.mark.parametrize("args,message", MISUSE)
def test_cli_misuse_is_one_line_exit_2_before_any_run(tmp_path, capfd, monkeypatch, args,
                                                      message):
    from crashdae.app.cli import main
    monkeypatch.chdir(ROOT)
    (tmp_path / "plain").write_text("")
    fill = lambda s: s.format(file=tmp_path / "plain", dir=tmp_path)
    try:
        rc = main([fill(a) for a in args])
    except SystemExit as exc:              # argparse's own errors
        rc = exc.code
    err = capfd.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("error: "), err
    assert fill(message) in err[0]
    assert not (tmp_path / "s").exists()   # a refused sweep leaves no folder behind


def test_stroking_seats_need_their_tables_and_only_occupants_have_seats(tmp_path, capfd):
    from crashdae.app.cli import main
    text = (ROOT / "models" / "eh101.toml").read_text()
    without = tmp_path / "no_seats.toml"
    without.write_text(text[:text.index("[seats.pilot]")] + text[text.index("[regularisation]"):])
    other = tmp_path / "copilot.toml"
    other.write_text(text.replace("[seats.passenger]", "[seats.copilot]"))
    for path, message in ((without, "seats.pilot: needed by --seats stroking"),
                          (other, "seats.copilot.stroking_mass_kg: unknown key")):
        rc = main(["crash", str(path), "--seats", "stroking"])
        err = capfd.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and message in err[0], err


def test_outside_a_checked_range_runs_with_one_warning_line_per_key(capfd):
    from crashdae.app.cli import main
    rc = main(["bag", DESIGN1, "--set", "bag.p0_gauge_Pa=2e5", "--set", "bag.semi_axis_y_m=3"])
    err = capfd.readouterr().err.strip().splitlines()
    assert rc in (0, 3)
    warned = sorted(ln.split(", the range")[0] for ln in err if ln.startswith("warning: "))
    assert warned == ["warning: --set: bag.p0_gauge_Pa: outside [0, 100000] Pa",
                      "warning: --set: bag.semi_axis_y_m: outside [0.1, 2] m"]


@pytest.mark.parametrize("mode", ["full", "tiered"])
def test_first_compile_says_what_it_waits_for(tmp_path, mode, with_driver):
    """A first native run of a structure compiles it: one line before, the time after
    (shown on a terminal, or with CRASHDAE_PROGRESS=1; off in scripts by default); by tcc
    first where it is installed (codegen/first_use.py)."""
    env = {**__import__("os").environ, "CRASHDAE_CACHE": str(with_driver(tmp_path / "cache")),
           "CRASHDAE_PROGRESS": "1", "CRASHDAE_BUILD": mode}
    bag = [sys.executable, "-m", "crashdae", "bag", DESIGN1, "--solver", "native"]
    shown = subprocess.run(bag, capture_output=True, text=True, cwd=ROOT, env=env)
    assert shown.returncode == 0, shown.stderr
    lines = shown.stderr.splitlines()
    expected = (f"compiling the model for this structure (first use; cached in "
                f"{tmp_path / 'cache'}) ..." if mode == "full" or shutil.which("tcc") is None
                else "compiling the model by tcc (first use of this structure; the optimised "
                     "build follows if it runs again) ...")
    assert lines[0] == expected and lines[1].startswith("  done in ")
    first_use.wait_for_builds(tmp_path / "cache")
    quiet = subprocess.run(bag, capture_output=True, text=True, cwd=ROOT, env=env)
    assert quiet.returncode == 0 and quiet.stderr == ""             # warm: nothing to wait for


def test_a_study_refuses_a_folder_of_another_study(tmp_path):
    out = tmp_path / "s"
    out.mkdir()
    (out / "study.json").write_text('{"study": "paper"}\n')
    done = crashdae("study", "bag", "--out", str(out))
    assert done.returncode == 2 and done.stderr == (
        f"error: --out: {out}: holds the results of a different study (study.json differs): "
        "give another folder\n")


def test_history_output_step(tmp_path):
    """history.csv every --output-step (0: every grid point); by default the grid thinned
    to at most 250,000 numbers; the summary reads the whole grid either way."""
    short = ["crash", EH101, "--airbags", "design1", "--set", "scenario.t_end_s=0.02", "--solver", "native"]
    rows = {}
    for step in (None, "0", "5e-05"):
        out = tmp_path / str(step)
        done = crashdae(*short, "--out", str(out), *(["--output-step", step] if step else []))
        assert done.returncode == 0, done.stderr
        table = np.loadtxt(out / "history.csv", delimiter=",", skiprows=1)
        rows[step] = (len(table), table.size, table[-1, 0],
                      json.loads((out / "summary.json").read_text())["peaks_g"])
    assert rows["0"][0] == 2001 and rows["5e-05"][0] == 401      # every 1e-5 s, every 5e-5 s
    assert rows[None][1] <= 250_000 < rows["0"][1] and rows[None][0] == 1001   # every 2e-5 s
    assert rows[None][2] == rows["0"][2] == rows["5e-05"][2] == pytest.approx(0.02)
    assert rows[None][3] == rows["0"][3] == rows["5e-05"][3]
    bad = crashdae(*short, "--out", str(tmp_path / "bad"), "--output-step", "1.5e-5")
    assert bad.returncode == 2 and bad.stderr == (
        "error: --output-step: 1.5e-05 s is not a whole multiple of the output step 1e-05 s\n")


@pytest.mark.parametrize("chosen, seen", [(None, "eager"), ("full", "full")])
def test_a_study_starts_its_optimised_builds_after_the_first_run(tmp_path, monkeypatch,
                                                                  chosen, seen):
    """`crashdae study` runs in CRASHDAE_BUILD=eager unless the caller chose a mode
    (codegen/first_use.py), and leaves the environment as it found it."""
    import crashdae.app.study.bag_validation as study
    modes = []

    def run(out, **options):
        modes.append(os.environ.get("CRASHDAE_BUILD"))
        return out
    monkeypatch.setattr(study, "run", run)
    if chosen is None:
        monkeypatch.delenv("CRASHDAE_BUILD", raising=False)
    else:
        monkeypatch.setenv("CRASHDAE_BUILD", chosen)
    assert crashdae("study", "bag", "--out", str(tmp_path / "s")).returncode == 0
    assert modes == [seen]
    assert os.environ.get("CRASHDAE_BUILD") == chosen


def test_the_same_study_may_run_again_with_other_display_options(tmp_path):
    out = tmp_path / "s"
    assert crashdae("study", "bag", "--out", str(out)).returncode == 0
    again = crashdae("study", "bag", "--out", str(out), "--quiet", "--jobs", "1")
    assert again.returncode == 0, again.stderr

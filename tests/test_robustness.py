"""Bad model files are refused before solving (issue 11): property-based mutations of
the shipped bag files (Hypothesis).  Every invocation either succeeds or exits 2
with a single `error:` line, and nothing else reaches the terminal (fd-level)."""
import math

import numpy as np

import pytest
import tomllib
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from crashdae.app.cli import main

ROOT = Path(__file__).resolve().parents[1]
BAG_FILES = (sorted((ROOT / "models" / "airbags").glob("design*.toml"))
             + sorted((ROOT / "models" / "impactors").glob("*.toml")))
#: key deleted, text for a number, a factor on the value (a plausible edit: it should
#: mostly run), or the value set to one of the numbers
MUTATIONS = ("delete", "text", "x0.9", "x1.1", 0.0, -1.0, 1e-30, 1e30, math.nan, math.inf,
             -math.inf)


def _flat(tree, prefix=""):
    for key, value in tree.items():
        if isinstance(value, dict):
            yield from _flat(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def _toml_value(v):
    if isinstance(v, str):
        return '"' + v + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float) and not math.isfinite(v):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def _dump(tree) -> str:
    lines = [f"{k} = {_toml_value(v)}" for k, v in tree.items() if not isinstance(v, dict)]

    def section(name, table):
        lines.append(f"[{name}]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in table.items()
                     if not isinstance(v, dict))
        for k, v in table.items():
            if isinstance(v, dict):
                section(f"{name}.{k}", v)
    for k, v in tree.items():
        if isinstance(v, dict):
            section(k, v)
    return "\n".join(lines) + "\n"


def _mutated(path: Path, changes) -> str:
    tree = tomllib.loads(path.read_text())
    for key, how in changes:
        *parents, leaf = key.split(".")
        table = tree
        for p in parents:
            table = table[p]
        if leaf not in table:
            continue                      # deleted by an earlier change of the same key
        if how == "delete":
            del table[leaf]
        elif how == "text":
            table[leaf] = "abc"
        elif isinstance(how, str):               # "x<factor>"
            factor = float(how[1:])
            value = table[leaf]
            table[leaf] = ([v * factor for v in value] if isinstance(value, list)
                           else value * factor if isinstance(value, (int, float))
                           and not isinstance(value, bool) else value)
        elif isinstance(table[leaf], list):
            table[leaf] = [how] * len(table[leaf])
        else:
            table[leaf] = how
    return _dump(tree)


def assert_ran_or_refused_in_one_line(rc, err, what):
    """Exit 0 with nothing but one `warning:` line per key outside its checked range, or
    exit 2 with exactly one `error:` line; never a traceback or a library's text."""
    lines = err.strip().splitlines()
    assert rc in (0, 2), (rc, err, what)
    if rc == 0:
        assert all(ln.startswith("warning: ") and ": outside [" in ln for ln in lines), err
        assert len(lines) == len(set(lines)), err
    else:
        assert len(lines) == 1 and lines[0].startswith("error: "), err


KEYS = {p: [k for k, _ in _flat(tomllib.loads(p.read_text()))] for p in BAG_FILES}
#: what each property test tried: kind -> [(input text, accepted)]
TRIED: dict = {"bag files": [], "scenario files": [], "aircraft files": [], "airbag designs": []}
#: the same examples every run (CI), no deadline (crash runs), tmp_path and capfd per example
PROPERTY = dict(derandomize=True, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture])


def changes_of(keys, max_size):
    """One to ``max_size`` (key, mutation) pairs."""
    return st.lists(st.tuples(st.sampled_from(keys), st.sampled_from(MUTATIONS)),
                    min_size=1, max_size=max_size)


def run_mutated(kind, source, changes, path, capfd, argv):
    """Write ``source`` mutated by ``changes`` to ``path``, run ``argv`` on it, record
    the input and its outcome under ``kind`` and check the one-line property."""
    text = _mutated(source, changes)
    path.write_text(text)
    rc = main(argv)
    TRIED[kind].append((text, rc == 0))
    assert_ran_or_refused_in_one_line(rc, capfd.readouterr().err, changes)


@st.composite
def bag_file_changes(draw):
    path = draw(st.sampled_from(BAG_FILES))
    return path, draw(changes_of(KEYS[path], 3))


@settings(**PROPERTY, max_examples=80)
@given(bag_file_changes())
def test_mutated_bag_files_run_or_are_refused_in_one_line(tmp_path, capfd, case):
    source, changes = case
    path = tmp_path / source.name
    run_mutated("bag files", source, changes, path, capfd, ["bag", str(path)])


AIRCRAFT = ROOT / "models" / "eh101.toml"
TOPOLOGY = {
    "duplicated beam": (('  ["u1", "u2", "floor_long"],\n',
                         '  ["u1", "u2", "floor_long"],\n  ["u2", "u1", "floor_long"],\n'),
                        "structure.beams[1]: u2-u1 is already beam 0"),
    "node no beam reaches": (("pilot = { x_m = 1.0",
                              "lonely = { x_m = 9.0, y_m = 3.0, z_m = 0.0, mass_kg = 10.0 }\n"
                              "pilot = { x_m = 1.0"),
                             "nodes.lonely: no beam connects it to the rest"),
    "zero-length beam": (("u2 = { x_m = 0.6, y_m = 0.6", "u2 = { x_m = 0.2, y_m = 0.6"),
                         "structure.beams[0]: u1 and u2 are at the same place"),
    "panel out of range": (("panel_thickness_m = 0.20", "panel_thickness_m = 5.0"),
                           "aircraft.panel_thickness_m: must be within [0, 1] m"),
    "stroke out of range": (("stroke_m = 0.35", "stroke_m = 30.0"),
                            "gear.nose.stroke_m: must be within [0, 3] m"),
}


@pytest.mark.parametrize("what", sorted(TOPOLOGY))
def test_aircraft_checks_refuse_before_any_model_is_built(tmp_path, capfd, what):
    (old, new), message = TOPOLOGY[what]
    text = AIRCRAFT.read_text()
    assert old in text
    path = tmp_path / "aircraft.toml"
    path.write_text(text.replace(old, new, 1))
    assert main(["crash", str(path), "--test", "3"]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {path}: ") and message in err[0]


def test_a_zero_length_beam_would_not_have_solved(tmp_path, monkeypatch):
    """Bypassing the check: the beam's direction is 0/0, the model's equations NaN."""
    from crashdae import crash
    from crashdae.cases import eh101 as aircraft
    from crashdae.cases.eh101 import checks
    (old, new), _ = TOPOLOGY["zero-length beam"]
    path = tmp_path / "aircraft.toml"
    path.write_text(AIRCRAFT.read_text().replace(old, new, 1))
    monkeypatch.setattr(checks, "_check_beams_make_one_structure", lambda *a: None)
    case = crash.load(str(path), 1)
    model = aircraft.crash_model(case)
    x0, _ = model.initial_state(case.parameters(model))
    import numpy as np
    f = np.array(model.dae_fn(0.0, x0, np.zeros(model.nz), case.parameters(model))[0]).ravel()
    assert not np.all(np.isfinite(f))


SCENARIO = ROOT / "models" / "scenarios" / "test1.toml"
SCENARIO_KEYS = [k for k, _ in _flat(tomllib.loads(SCENARIO.read_text()))
                 if k != "description"]


@settings(**PROPERTY, max_examples=25)
@given(changes_of(SCENARIO_KEYS, 2))
def test_mutated_scenario_files_run_or_are_refused_in_one_line(tmp_path, capfd, changes):
    path = tmp_path / "scenario.toml"
    run_mutated("scenario files", SCENARIO, changes, path, capfd,
                ["crash", str(AIRCRAFT), "--test", str(path), "--solver", "native"])


def test_output_grids_too_fine_or_too_short_are_refused(capfd):
    for setting, message in (("scenario.output_step_s=1e-12", "output points up to"),
                             ("scenario.t_end_s=1e-6", "less than two output steps")):
        assert main(["crash", str(AIRCRAFT), "--test", "1", "--set", setting]) == 2
        err = capfd.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: --set: ") and message in err[0]


#: numeric leaves of the aircraft file; the string and structural keys (node names, beam
#: lists, springs per bag) would change the model's structure, a new compile per example
AIRCRAFT_KEYS = [k for k, v in _flat(tomllib.loads(AIRCRAFT.read_text()))
                 if not k.endswith("springs_per_bag") and not isinstance(v, (str, bool))
                 and not (isinstance(v, list) and v and isinstance(v[0], (str, list)))]


@settings(**PROPERTY, max_examples=40)
@given(changes_of(AIRCRAFT_KEYS, 3))
def test_mutated_aircraft_files_run_or_are_refused_in_one_line(tmp_path, capfd, changes):
    """A short test 3 run (gear down, 3 ms) of each mutated aircraft file, native."""
    path = tmp_path / "aircraft.toml"
    run_mutated("aircraft files", AIRCRAFT, changes, path, capfd,
                ["crash", str(path), "--test", "3", "--solver", "native",
                 "--set", "scenario.t_end_s=0.003"])


DESIGN1 = ROOT / "models" / "airbags" / "design1.toml"
#: numeric keys of an airbag design as the crash reads it (the vent and area models are
#: structure; the krash_spring table is for --airbag-model spring)
AIRBAG_KEYS = [k for k, v in _flat(tomllib.loads(DESIGN1.read_text()))
               if not isinstance(v, str) and not k.startswith("krash_spring.")]


@settings(**PROPERTY, max_examples=20)
@given(changes_of(AIRBAG_KEYS, 2))
def test_mutated_airbag_designs_in_a_crash_run_or_are_refused_in_one_line(tmp_path, capfd,
                                                                          changes):
    """A mutated design file under the aircraft (test 1, gas bags, 3 ms, native)."""
    path = tmp_path / "design.toml"
    run_mutated("airbag designs", DESIGN1, changes, path, capfd,
                ["crash", str(AIRCRAFT), "--test", "1", "--airbags", str(path), "--solver",
                 "native", "--set", "scenario.t_end_s=0.003"])


def test_the_mutations_reached_both_outcomes():
    """The properties above are not vacuous: each saw distinct inputs, accepted and
    refused (runs after them: pytest keeps the file's order)."""
    for kind, tried in TRIED.items():
        accepted = [a for _, a in tried]
        print(f"\nmutated {kind}: {len({t for t, _ in tried})} distinct, {sum(accepted)} of "
              f"{len(tried)} runs accepted", end="")
        assert len({t for t, _ in tried}) >= 10 and any(accepted) and not all(accepted), kind


#: the remaining checks, each once (in-process): arguments, the message's key and reason
D1 = str(DESIGN1)
CHECKS = {
    "vent key of the other vent model": (["bag", D1, "--set", "bag.vent.area_m2=0.1"],
                                         "bag.vent.area_m2: only used by vent model 'orifice'"),
    "spring breakpoints out of order": (["bag", D1, "--set", "krash_spring.S1_m=0.8"],
                                        "krash_spring.S3_m: need 0 < S1_m < S3_m"),
    "spring columns of unequal length": (["bag", D1, "--set", "krash_spring.F1_N=[1.0]"],
                                         "krash_spring: F1_N, F2_N and Kx_N_per_m need one value"),
    "a role on no node": (["crash", str(AIRCRAFT), "--set", "aircraft.pilot_node=zz"],
                          "aircraft.pilot_node: no node named 'zz'"),
    "a curve without one force per deflection": (
        ["crash", str(AIRCRAFT), "--set", "belly.cabin.force_N=[1e5, 2e5]"],
        "belly.cabin.force_N: needs one force per deflection"),
    "a curve's breakpoints not increasing": (
        ["crash", str(AIRCRAFT), "--set", "belly.cabin.deflection_m=[0.1, 0.05, 0.15, 0.18]"],
        "belly.cabin.deflection_m: must be positive and increasing"),
    "a run setting as a sensitivity parameter": (["sens", D1, "--params", "simulation.rtol"],
                                                 "simulation.rtol: a run setting"),
}


@pytest.mark.parametrize("what", sorted(CHECKS))
def test_each_remaining_check_is_one_line_exit_2(capfd, what):
    args, message = CHECKS[what]
    rc = main(args)
    err = capfd.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("error: ") and message in err[0], err


def test_a_model_file_that_is_not_text_is_refused(tmp_path, capfd):
    path = tmp_path / "case.toml"
    path.write_bytes(b"\xff\xfe\x00binary")
    assert main(["bag", str(path)]) == 2
    assert capfd.readouterr().err.strip() == f"error: {path}: not a UTF-8 text file"


def test_interrupt_and_disk_errors_are_one_line(tmp_path, capfd, monkeypatch):
    """Ctrl-C: exit 130 and one line; a write that fails (disk full): exit 2 and one line;
    neither leaves a result file."""
    from crashdae import bag
    from crashdae.app import cli

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(cli, "simulate", interrupted)
    assert main(["bag", D1, "--out", str(tmp_path / "a")]) == 130
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: interrupted"), err
    monkeypatch.undo()

    def disk_full(self, out_dir, history_step_s=None):
        raise OSError(28, "No space left on device", str(tmp_path / "b" / "history.csv"))
    monkeypatch.setattr(bag.BagRun, "write", disk_full)
    assert main(["bag", D1, "--out", str(tmp_path / "b")]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert err == [f"error: {tmp_path / 'b' / 'history.csv'}: No space left on device"], err
    assert not list(tmp_path.glob("*/history.csv"))


# -- refused inputs would not have solved: the checks bypassed (issue 11) ------------
def _bag_bypassing_checks(**values):
    """Design 1 with ``values`` put straight into the case, past every check."""
    from crashdae import bag
    base = bag.load_case(D1, ["bag.vent.model=orifice", "bag.vent.rate_Pa_per_s=0",
                              "bag.vent.area_m2=0.01"] if values.pop("orifice", False) else [])
    return bag.BagCase(base.source, {**base.values_by_key, **values})


BAG_BYPASSED = {  # refused value -> how the run fails without its check
    "below vacuum": {"bag.p0_gauge_Pa": -2e5},           # absolute pressure < 0
    "not finite": {"bag.p0_gauge_Pa": math.nan},
    "no bag height": {"bag.semi_axis_y_m": 0.0},        # volume 0: p ~ 1/V
    "gas at 0 K (orifice vent)": {"bag.gas_temperature_K": 0.0, "orifice": True},
}


@pytest.mark.parametrize("what", sorted(BAG_BYPASSED))
def test_refused_bag_values_fail_when_the_check_is_bypassed(what):
    from crashdae import bag
    from crashdae.core.result import SolverError
    with pytest.raises(SolverError):
        bag.simulate(_bag_bypassing_checks(**dict(BAG_BYPASSED[what])), solver="native")


def test_gamma_one_bypassed_runs_but_its_energy_account_is_infinite():
    """gamma = 1 (refused: must be > 1) integrates, as the isothermal limit, but the gas
    energy P V / (gamma - 1) and with it the energy audit are not finite."""
    from crashdae import bag
    from crashdae.analysis.energy import energy_audit
    run = bag.simulate(_bag_bypassing_checks(**{"bag.gamma": 1.0}), solver="native")
    audit = energy_audit(run.result, run.model.energy_names, "impactor.kinetic_energy_J")
    assert not np.all(np.isfinite(audit.total))


def _crash_bypassing_checks(part, key, value):
    import dataclasses
    from crashdae import crash
    case = crash.load(str(AIRCRAFT), 3)
    return dataclasses.replace(case, **{part: {**getattr(case, part), key: value}})


CRASH_BYPASSED = {  # refused value, and the backend that shows the failure soonest
    # native: 200000 steps at t = 0.014 s (17 s); the fixed step: NaN in its equations (7 s)
    "oleo gas compressed to zero volume": ("aircraft", "gear.nose.gas_volume_m3", 1e-6, "fixed"),
    "a negative mass": ("aircraft", "nodes.u9.mass_kg", -3.0, "native"),
}


@pytest.mark.parametrize("what", sorted(CRASH_BYPASSED))
def test_refused_aircraft_values_fail_when_the_check_is_bypassed(what):
    from crashdae import crash
    from crashdae.core.result import SolverError
    part, key, value, solver = CRASH_BYPASSED[what]
    with pytest.raises(SolverError):
        crash.simulate(_crash_bypassing_checks(part, key, value), solver=solver)


def test_a_velocity_below_its_range_bypassed_has_no_crash_to_report():
    """1e-30 m/s (refused below 0.1 m/s): the aircraft never reaches the ground within
    t_end, and the summary has no peak to read (it was a traceback before the check)."""
    from crashdae import crash
    run = crash.simulate(_crash_bypassing_checks("scenario", "scenario.velocity_mps", 1e-30),
                         solver="native")
    with pytest.raises(ValueError):
        run.summary()

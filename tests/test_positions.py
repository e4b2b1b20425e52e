"""Bags per position (issue 20, sec 5): the aircraft file's [airbag_positions] gives
groups of bags their own design (``--airbags positions``); ``--airbags`` with a design
still means that design for every bag."""
import re
import subprocess

import pytest

from crashdae import crash
from crashdae.app.cli import main
from crashdae.cases import load
from conftest import MODELS

EH101 = MODELS / "eh101.toml"
AFT = ["u25", "u26", "u27", "u28"]
SHORT = ["scenario.t_end_s=0.06"]


def _aircraft(tmp_path, positions: str):
    """models/eh101.toml with its [airbag_positions] replaced (designs by shipped name)."""
    text = EH101.read_text()
    text = re.sub(r"\[airbag_positions\].*?\n\n", positions + "\n\n", text, flags=re.S)
    path = tmp_path / "eh101.toml"
    path.write_text(text)
    return path


def _run(aircraft, airbags, overrides=()):
    case = load(str(aircraft), {"test": "2", "airbags": airbags}, [*SHORT, *overrides])
    return crash.simulate(case, solver="native")


def test_a_group_with_the_default_design_gives_the_one_design_run(tmp_path):
    """The aft group given design 2 like every other bag: the same crash as --airbags
    design2 (peaks within 1e-6: one model in other parameter names, same equations)."""
    same = _aircraft(tmp_path, '[airbag_positions]\ndefault = "design2"\n'
                               'aft = { design = "design2", nodes = ["u25", "u26", "u27", "u28"] }')
    by_group, one = _run(same, "positions").summary(), _run(EH101, "design2").summary()
    for occ in ("pilot", "passenger", "engine"):
        assert by_group["peaks_g"][occ] == pytest.approx(one["peaks_g"][occ], rel=1e-6)
    assert by_group["case"]["airbag_positions"]["aft"]["nodes"] == AFT


def test_the_aft_group_gets_its_own_design(tmp_path):
    """The shipped example: aft bags 1.95 m high (design2_tall) under design 2's 1.5 m
    elsewhere.  Their parameters are their own, they touch first (0.45 m higher), and
    --set airbag[aft]. reaches them alone."""
    run = _run(EH101, "positions", ["airbag[aft].bag.p0_gauge_Pa=5000"])
    values = dict(zip(run.model.param_names, run.result.parameters.values()))
    assert values["airbag[aft].bag.semi_axis_y_m"] == 0.975 and values["airbag.bag.semi_axis_y_m"] == 0.75
    assert values["airbag[aft].bag.p0_gauge_Pa"] == 5000 and values["airbag.bag.p0_gauge_Pa"] == 4000
    r = run.result
    first = lambda n: r.t[int((r[f"bag[{n}].compression_rate_mps"] > 0.1).argmax())]   # touches
    assert all(first(n) < first("u1") for n in AFT)
    assert run.summary()["case"]["airbags"] == "positions"


@pytest.mark.parametrize("positions, args, message", [
    ("", ["--airbags", "positions"], "has no [airbag_positions]"),
    ('[airbag_positions]\ndefault = "design2"\naft = { design = "design2", nodes = ["r1"] }',
     ["--airbags", "positions"], "expected a list of nodes that carry airbags"),
    ('[airbag_positions]\ndefault = "design2"\naft = { design = "design2", nodes = ["u25"] }\n'
     'back = { design = "design2", nodes = ["u25"] }', ["--airbags", "positions"], "also in group"),
    ('[airbag_positions]\ndefault = "design2"\naft = { design = "nine", nodes = ["u25"] }',
     ["--airbags", "positions"], "not none, a shipped design"),
    (None, ["--airbags", "positions", "--set", "airbag[fore].bag.p0_gauge_Pa=5000"], "no such group"),
    (None, ["--airbags", "design2", "--set", "airbag[aft].bag.p0_gauge_Pa=5000"],
     "groups need --airbags positions"),
])
def test_bad_positions_are_refused_in_one_line(tmp_path, capfd, positions, args, message):
    aircraft = EH101 if positions is None else _aircraft(tmp_path, positions)
    assert main(["crash", str(aircraft), "--test", "2", *args]) == 2
    err = capfd.readouterr().err.strip()
    assert err.startswith("error: ") and message in err and "\n" not in err, err


def test_the_exported_program_runs_the_positions_and_sets_a_group(tmp_path):
    """The C program of --airbags positions: the same peaks as Python (1e-9: the same
    generated code and grid), its own group key on the command line, an unknown group
    refused."""
    from test_export import build, simulate
    folder, _ = build(tmp_path, str(EH101), "--test", "2", "--airbags", "positions",
                      "--set", SHORT[0])
    summary, _, _ = simulate(folder, "airbag[aft].bag.p0_gauge_Pa=5000")
    ref = _run(EH101, "positions", ["airbag[aft].bag.p0_gauge_Pa=5000"]).summary()
    for occ in ("pilot", "passenger", "engine"):
        assert summary["peaks_g"][occ] == pytest.approx(ref["peaks_g"][occ], rel=1e-9)
    refused = subprocess.run([str(folder / "simulate"), "--out", str(tmp_path / "no"),
                              "airbag[fore].bag.p0_gauge_Pa=5000"], capture_output=True, text=True)
    assert refused.returncode == 2 and "unknown key" in refused.stderr


@pytest.mark.parametrize("prm", ["airbag[aft].bag.p0_gauge_Pa", "airbag.bag.p0_gauge_Pa"])
def test_a_group_parameter_has_its_own_sensitivities(prm):
    """Forward sensitivities by the aft group's and by the default design's pressure (two
    parameters of one crash) match central differences within 1% (tests/conftest.py; the
    crash's rtol 1e-9 of tests/test_sensitivity.py)."""
    from conftest import assert_forward_matches_central_differences

    def make(changed):
        return load(str(EH101), {"test": "2", "airbags": "positions"},
                    [*SHORT, *(f"{k}={v!r}" for k, v in changed.items())])
    assert_forward_matches_central_differences(make, prm, tolerances=(1e-9, 1e-11))

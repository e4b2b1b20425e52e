"""Key discovery: `crashdae keys` lists exactly the keys `--set` accepts; unknown keys get
the closest keys; switching the vent model on the command line drops the other law's keys."""
import json
import warnings
from pathlib import Path

import pytest

from crashdae import cases
from crashdae.core.schema import ConfigError, RangeWarning
from conftest import crashdae

ROOT = Path(__file__).resolve().parents[1]
DESIGN1 = str(ROOT / "models" / "airbags" / "design1.toml")
EH101 = str(ROOT / "models" / "eh101.toml")
CASES = [(DESIGN1, {}), (EH101, {"airbags": "design1", "seats": "stroking"}),
         (EH101, {"airbags": "none"})]


def _listed(source, options) -> list[dict]:
    flags = [f"--{k.replace('_', '-')}={v}" for k, v in options.items()]
    out = crashdae("keys", source, *flags, "--json")
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


@pytest.mark.parametrize("source, options", CASES)
def test_keys_are_exactly_what_set_accepts(source, options):
    rows = _listed(source, options)
    listed = [r["key"] for r in rows]
    assert len(listed) == len(set(listed)) > 50
    for row in rows:                 # each listed key, set to its listed value, loads
        cases.load(source, options, [f"{row['key']}={row['value']}"])
    for key in {k.rsplit(".", 1)[0] + ".no_such_key" for k in listed} | {"description"}:
        with pytest.raises(ConfigError, match="unknown key"):
            cases.load(source, options, [f"{key}=1"])


def test_keys_give_unit_range_and_meaning():
    rows = {r["key"]: r for r in _listed(EH101, {"airbags": "design1"})}
    p0 = rows["airbag.bag.p0_gauge_Pa"]
    assert (p0["value"], p0["unit"], p0["meaning"]) == ("4000.0", "Pa", "initial gauge pressure")
    assert rows["nodes.u9.mass_kg"]["range"] == "(0, 100000]"
    assert rows["scenario.gear"]["range"] == "one of up, down"
    assert all(r["meaning"] for r in rows.values()), [k for k, r in rows.items() if not r["meaning"]]


@pytest.mark.parametrize("source, options, key, hint", [
    (DESIGN1, {}, "bag.p0_guage_Pa", "did you mean bag.p0_gauge_Pa?"),
    (DESIGN1, {}, "airbag.bag.semi_axis_y_m", "did you mean bag.semi_axis_y_m?"),
    (EH101, {"airbags": "design1"}, "airbag.bag.p0_guage_Pa", "did you mean airbag.bag.p0_gauge_Pa?"),
    (EH101, {"airbags": "design1"}, "bag.semi_axis_y_m", "did you mean airbag.bag.semi_axis_y_m?"),
    (EH101, {}, "bag.semi_axis_y_m", "did you mean airbag.bag.semi_axis_y_m (with --airbags)?"),
    (EH101, {}, "velocity_mps", "did you mean scenario.velocity_mps"),
    (EH101, {}, "nodes.u9.mas_kg", "did you mean nodes.u9.mass_kg"),
])
def test_unknown_key_names_the_closest(source, options, key, hint):
    with pytest.raises(ConfigError) as err:
        cases.load(source, options, [f"{key}=1"])
    assert err.value.key == key and hint in err.value.reason


def test_cli_did_you_mean_is_one_line():
    out = crashdae("crash", EH101, "--airbags", "design1", "--set", "bag.semi_axis_y_m=0.75")
    assert out.returncode == 2
    assert out.stderr == ("error: --set: bag.semi_axis_y_m: unknown key; did you mean "
                          "airbag.bag.semi_axis_y_m?\n")


def test_vent_switch_drops_the_files_constant_rate():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        case = cases.load(DESIGN1, {}, ["bag.vent.model=orifice", "bag.vent.area_m2=0.05"])
    assert case.settings()["bag.vent.rate_Pa_per_s"] == 0
    assert [str(w.message) for w in caught if w.category is RangeWarning] == [
        f"{DESIGN1}: bag.vent.rate_Pa_per_s: dropped (the file's vent model 'constant_rate' "
        "is switched to 'orifice' by --set)"]


def test_other_vent_laws_key_on_the_command_line_says_what_to_do():
    with pytest.raises(ConfigError, match=r"--set bag.vent.model=orifice or leave this key out"):
        cases.load(DESIGN1, {}, ["bag.vent.area_m2=0.05"])
    with pytest.raises(ConfigError, match="only used by vent model 'constant_rate'"):
        cases.load(DESIGN1, {}, ["bag.vent.model=orifice", "bag.vent.rate_Pa_per_s=1e5"])


def test_a_crash_warning_names_the_key_as_given():
    """A range warning of a bag key set on a crash names it with its airbag. prefix."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cases.load(EH101, {"airbags": "design1"}, ["airbag.bag.stretch_m2_per_N=1e-4"])
    texts = [str(w.message) for w in caught if w.category is RangeWarning]
    assert len(texts) == 1 and texts[0].startswith("--set: airbag.bag.stretch_m2_per_N: outside")

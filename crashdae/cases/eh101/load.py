"""The EH101 crash case: aircraft, scenario and airbag-design files -> one DAE.

Three files make a case (each validated against its schema; errors name the
file or ``--set``, the key and the reason):

* the aircraft (``models/eh101.toml``): keys as in the file, e.g.
  ``nodes.u9.mass_kg``, ``sections.frame.EA_N``, ``gear.nose.stroke_m``;
* the scenario (``models/scenarios/testN.toml``): ``scenario.velocity_mps`` ...;
* the airbag design (``models/airbags/designN.toml``): its keys prefixed with
  ``airbag.``, e.g. ``airbag.bag.semi_axis_y_m``.

``--set`` addresses any of them by that dotted path.  Every number becomes a
CasADi parameter of the same name (list entries as ``key[i]``); the topology
(which nodes, beams, gears, airbags and how they are represented) is the
model's structure, and models are cached per structure.
"""
from __future__ import annotations

import warnings
from pathlib import Path

from crashdae.cases import bag as bagcase
from crashdae.cases.eh101.case import CrashCase
from crashdae.cases.eh101.checks import _check_topology
from crashdae.cases.eh101.schema import (AIRBAG_MODELS, OCCUPANTS, SCENARIO_SCHEMA, SEAT_MODELS,
                                         _aircraft_schema)
from crashdae.core import schema as cfg
from crashdae.core.files import MODELS_DIR
from crashdae.core.schema import ConfigError


def _split_overrides(overrides):
    """--set keys go to the file their namespace names: ``airbag.`` the (default) design,
    ``airbag[<group>].`` a group's design of --airbags positions."""
    air, scen, bag, groups = [], [], [], {}
    for text in overrides or []:
        key = text.split("=", 1)[0].strip()
        if key.startswith("scenario."):
            scen.append(text)
        elif key.startswith("airbag."):
            bag.append(text[len("airbag."):].lstrip())
        elif key.startswith("airbag[") and "]." in key:
            group = key[len("airbag["):key.index("].")]
            groups.setdefault(group, []).append(text[len(f"airbag[{group}]."):].lstrip())
        else:
            air.append(text)
    return air, scen, bag, groups


def load_aircraft(path, overrides=None) -> dict:
    origin = str(path)
    raw = cfg.read_toml(path)
    flat = cfg.flatten(raw)
    # inline tables of nodes are flattened too; lists stay lists
    schema = _aircraft_schema(raw, origin)
    origins = {k: origin for k in flat}
    origins[""] = origin
    cfg.check_repeated(overrides)
    for text in overrides or []:
        key, value = cfg.parse_override(text)
        if key not in schema:
            raise ConfigError("--set", key, "unknown key")
        flat[key] = value
        origins[key] = "--set"
    values = cfg.validate(schema, flat, origins, ("description",))
    _check_topology(values, origins)
    return values


PAPER_TESTS = ("1", "2", "3")


def scenario_path(test, models_dir: Path = MODELS_DIR) -> Path:
    """Paper Table 5 test 1, 2 or 3 (the shipped scenario files), or a scenario file."""
    if str(test) in PAPER_TESTS:
        return Path(models_dir) / "scenarios" / f"test{test}.toml"
    if not str(test).endswith(".toml") and not Path(str(test)).exists():
        raise ConfigError("--test", str(test), "not a paper test (1, 2 or 3) nor a scenario file")
    return Path(test)


def airbag_design_path(airbags: str, models_dir: Path = MODELS_DIR) -> Path:
    """A shipped design by name (design1-3) or an airbag design file."""
    if str(airbags).endswith(".toml"):
        return Path(airbags)
    shipped = Path(models_dir) / "airbags" / f"{airbags}.toml"
    if not shipped.is_file():
        names = ", ".join(sorted(p.stem for p in (Path(models_dir) / "airbags").glob("*.toml")))
        raise ConfigError("--airbags", str(airbags), f"not none, a shipped design ({names}) "
                                                     "nor an airbag design file (.toml)")
    return shipped


def load_case(aircraft_path, test, airbags: str = "none", airbag_model: str = "gas",
              overrides=None, models_dir: Path = MODELS_DIR, seats: str = "rigid") -> CrashCase:
    """``test``: 1, 2, 3 or a scenario file; ``airbags``: none, designN or a file;
    ``seats``: rigid (the paper's) or stroking (the aircraft file's [seats.<occupant>]).
    An unknown ``--set`` key is refused with the closest keys of the whole case."""
    try:
        return _load_case(aircraft_path, test, airbags, airbag_model, overrides, models_dir, seats)
    except ConfigError as exc:
        if exc.origin != "--set" or not exc.reason.startswith("unknown key"):
            raise
        known = case_keys(aircraft_path, airbags != "none")
        needs = "" if airbags != "none" else " (with --airbags)"
        hints = {k: f"airbag.{k}{needs}" for k in bagcase.SCHEMA}
        raise ConfigError("--set", exc.key, cfg.unknown_key(exc.key, known, hints)) from None


def case_keys(aircraft_path, with_airbags: bool) -> list[str]:
    """Every key of a crash case: the aircraft file's, the scenario's and, with airbags,
    the design's (``airbag.`` prefixed)."""
    keys = list(_aircraft_schema(cfg.read_toml(aircraft_path), str(aircraft_path)))
    keys += list(SCENARIO_SCHEMA)
    return keys + ([f"airbag.{k}" for k in bagcase.SCHEMA] if with_airbags else [])


def _load_case(aircraft_path, test, airbags, airbag_model, overrides, models_dir, seats) -> CrashCase:
    cfg.check_repeated(overrides)
    if seats not in SEAT_MODELS:
        raise ConfigError("--seats", str(seats), f"must be one of {', '.join(SEAT_MODELS)}")
    air_o, scen_o, bag_o, group_o = _split_overrides(overrides)
    aircraft = load_aircraft(aircraft_path, air_o)
    missing = [r for r in OCCUPANTS if f"seats.{r}.stroking_mass_kg" not in aircraft]
    if seats == "stroking" and missing:
        raise ConfigError(str(aircraft_path), f"seats.{missing[0]}",
                          "needed by --seats stroking (no such table in the aircraft file)")
    scen_path = scenario_path(test, models_dir)
    scenario = cfg.load(scen_path, SCENARIO_SCHEMA, scen_o)
    cfg.check_output_grid(scenario, "scenario.t_end_s", "scenario.output_step_s",
                          cfg.origin_of(scen_o, scen_path))
    if airbags == "none":
        if bag_o or group_o:
            key = ("airbag." + bag_o[0] if bag_o else f"airbag[{next(iter(group_o))}].").split("=")[0]
            raise ConfigError("--set", key.strip(), "no airbags in this case")
        return CrashCase(str(aircraft_path), aircraft, scenario, None, "none", "none", seats,
                         str(test), "none", overrides=tuple(overrides or ()))
    if airbag_model not in AIRBAG_MODELS:
        raise ConfigError("--airbag-model", "", f"must be one of {', '.join(AIRBAG_MODELS)}")
    positions = airbags == "positions"
    if positions and "airbag_positions.default" not in aircraft:
        raise ConfigError("--airbags", "positions", f"{aircraft_path} has no [airbag_positions]")
    groups = sorted({k.split(".")[1] for k in aircraft if k.startswith("airbag_positions.")} - {"default"})
    unknown = sorted(set(group_o) - set(groups if positions else ()))
    if unknown:
        raise ConfigError("--set", f"airbag[{unknown[0]}]", "no such group in --airbags positions"
                          if positions else "groups need --airbags positions")
    name = aircraft["airbag_positions.default"] if positions else airbags
    design = _load_design(name, "airbag", bag_o, airbag_model, models_dir)
    designs = tuple((g, _load_design(aircraft[f"airbag_positions.{g}.design"], f"airbag[{g}]",
                                     group_o.get(g, []), airbag_model, models_dir),
                     tuple(aircraft[f"airbag_positions.{g}.nodes"])) for g in groups) if positions else ()
    return CrashCase(str(aircraft_path), aircraft, scenario, design, airbag_model,
                     "positions" if positions else Path(airbag_design_path(airbags, models_dir)).stem,
                     seats, str(test), str(airbags), designs, tuple(overrides or ()))


def _load_design(name, prefix, overrides, airbag_model, models_dir) -> "bagcase.BagCase":
    """One airbag design (a shipped name or a file) for the parameters ``prefix``."""
    bag_path = airbag_design_path(name, models_dir)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            design = bagcase.load_case(bag_path, overrides)
    except ConfigError as exc:
        if exc.origin == "--set":
            raise ConfigError("--set", f"{prefix}.{exc.key}", exc.reason) from None
        raise
    for w in caught:                # a --set key's warning names it as the user gave it
        text = str(w.message)
        if issubclass(w.category, cfg.RangeWarning) and text.startswith("--set: "):
            text = f"--set: {prefix}.{text[len('--set: '):]}"
        warnings.warn(w.category(text), stacklevel=2)
    if design.structure.inflating:
        raise ConfigError("--set" if any(o.startswith("bag.inflator.") for o in overrides) else str(bag_path),
                          f"{prefix}.bag.inflator.kind", "the crash starts at first contact: an inflator "
                          "is modelled for the single bag (crashdae bag) only")
    if airbag_model == "spring" and not design.reference():
        raise ConfigError(str(bag_path), "krash_spring", "no KRASH spring stored for --airbag-model spring")
    return design


def load(source, options: dict, overrides: list[str]) -> CrashCase:
    """The CaseKind loader (cases/base.py): options test (1), airbags (none),
    airbag_model (gas), seats (rigid)."""
    if options.get("airbag_model") is not None and options.get("airbags", "none") == "none":
        raise ConfigError("--airbag-model", "", "needs --airbags")
    return load_case(source, options.get("test", "1"), options.get("airbags", "none"),
                     options.get("airbag_model", "gas"), overrides,
                     seats=options.get("seats", "rigid"))

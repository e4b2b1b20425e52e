"""The optimisation specification file (``crashdae optimize SPEC.toml``, docs/optimisation.md).

A specification names the aircraft and the base airbag design, the design
variables (``--set`` keys with bounds and a scale), the load cases (crash runs),
the objective and the constraints.  Every mistake is refused before any run, as a
ConfigError naming the file and the key.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from crashdae.analysis.criteria import LUMBAR_LIMIT_N
from crashdae.analysis.smooth_max import DEFAULT_SHARPNESS
from crashdae.core.schema import ConfigError, read_toml

#: DRI limits: 18 is the project's criterion (analysis/criteria.py); 17.7 the one the test
#: procedures of STANAG 4569 (AEP-55 Vol. 2) use.  The default is the stricter.
STANAG_DRI_LIMIT = 17.7
OBJECTIVES = ("worst_dri", "volume", "gas_mass", "weighted")
#: the constraint keys of [constraints] and their defaults (None: not imposed)
CONSTRAINT_DEFAULTS = {
    "dri_max": STANAG_DRI_LIMIT,
    "lumbar_max_N": LUMBAR_LIMIT_N,
    "seat_stroke_margin_min_m": 0.0,
    "bag_clearance_min": 0.0,
    "rebound_energy_fraction_max": None,
    "engine_peak_max_g": None,
    "volume_max_m3": None,
    "gas_mass_max_kg": None,
}
OPTIMIZER_DEFAULTS = {"method": "SLSQP", "starts": 1, "tolerance": 1e-4, "max_iterations": 40,
                      "sharpness": DEFAULT_SHARPNESS, "seed": 1, "sensitivity_error_control": True}
METHODS = ("SLSQP", "trust-constr")
CASE_KEYS = {"name", "test", "seats", "weight", "set"}
TOP_KEYS = {"description", "aircraft", "airbags", "set", "variables", "cases", "objective",
            "constraints", "optimizer"}


@dataclass(frozen=True)
class Variable:
    """A design variable: a --set key of the crash, its bounds, scale and start."""

    key: str
    lower: float
    upper: float
    scale: float
    start: float | None = None        # None: the base design's value


@dataclass(frozen=True)
class LoadCase:
    """One crash run of the specification (test 1-3 or a scenario file)."""

    name: str
    test: str
    seats: str = "stroking"
    weight: float = 1.0
    overrides: tuple[str, ...] = ()


@dataclass
class OptimisationSpec:
    source: str                              # the specification file
    aircraft: str
    airbags: str
    overrides: tuple[str, ...]
    variables: list[Variable]
    cases: list[LoadCase]
    objective: str
    weights: dict = field(default_factory=dict)     # weighted objective: term -> weight
    constraints: dict = field(default_factory=dict)
    optimizer: dict = field(default_factory=dict)
    description: str = ""

    def case_options(self, case: LoadCase) -> dict:
        return {"test": case.test, "airbags": self.airbags, "airbag_model": "gas",
                "seats": case.seats}

    def case_overrides(self, case: LoadCase, values: dict[str, float]) -> list[str]:
        """The spec's and the case's --set lines with the variables' values last."""
        return [*self.overrides, *case.overrides, *(f"{k}={float(v)!r}" for k, v in values.items())]


def load_spec(path) -> OptimisationSpec:
    """Read and check a specification file; paths in it are relative to the file."""
    path = Path(path)
    raw, origin = read_toml(path), str(path)
    _no_unknown(raw, TOP_KEYS, origin, "")
    for key in ("aircraft", "variables", "cases"):
        if key not in raw:
            raise ConfigError(origin, key, "missing")
    here = path.parent
    objective = raw.get("objective", {"kind": "worst_dri"})
    spec = OptimisationSpec(
        source=origin, aircraft=_relative(raw["aircraft"], here, origin, "aircraft"),
        airbags=_airbags(raw.get("airbags", "design1"), here),
        overrides=_string_list(raw.get("set", []), origin, "set"),
        variables=[_variable(k, v, origin) for k, v in _table(raw, "variables", origin).items()],
        cases=_cases(raw["cases"], here, origin),
        objective=_objective(objective, origin), weights=_weights(objective, origin),
        constraints=_constraints(raw.get("constraints", {}), origin),
        optimizer=_settings(raw.get("optimizer", {}), OPTIMIZER_DEFAULTS, origin, "optimizer"),
        description=str(raw.get("description", "")))
    _check(spec, origin)
    return spec


def _check(spec: OptimisationSpec, origin: str) -> None:
    if not spec.variables:
        raise ConfigError(origin, "variables", "no design variable")
    if spec.optimizer["method"] not in METHODS:
        raise ConfigError(origin, "optimizer.method", f"one of {', '.join(METHODS)}")
    for key in ("starts", "max_iterations"):
        if int(spec.optimizer[key]) < 1 or spec.optimizer[key] != int(spec.optimizer[key]):
            raise ConfigError(origin, f"optimizer.{key}", "a whole number >= 1")
    if not isinstance(spec.optimizer["sensitivity_error_control"], bool):
        raise ConfigError(origin, "optimizer.sensitivity_error_control", "true or false")
    for key in ("tolerance", "sharpness"):
        if not spec.optimizer[key] > 0:
            raise ConfigError(origin, f"optimizer.{key}", "must be > 0")
    for key, value in spec.constraints.items():
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
            raise ConfigError(origin, f"constraints.{key}", "a number")
    names = [c.name for c in spec.cases]
    if len(set(names)) != len(names):
        raise ConfigError(origin, "cases", "two cases have the same name")


def _no_unknown(table: dict, allowed: set, origin: str, where: str) -> None:
    for key in table:
        if key not in allowed:
            raise ConfigError(origin, f"{where}{key}", f"unknown key (known: {', '.join(sorted(allowed))})")


def _table(raw: dict, key: str, origin: str) -> dict:
    if not isinstance(raw[key], dict):
        raise ConfigError(origin, key, "must be a table")
    return raw[key]


def _relative(value, here: Path, origin: str, key: str) -> str:
    if not isinstance(value, str):
        raise ConfigError(origin, key, "a file path (text)")
    path = Path(value)
    return str(path if path.is_absolute() or not (here / path).exists() else here / path)


def _airbags(value, here: Path) -> str:
    text = str(value)
    return text if text in ("design1", "design2", "design3", "positions") else \
        str(here / text if (here / text).exists() else text)


def _string_list(value, origin: str, key: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ConfigError(origin, key, "a list of KEY=VALUE texts")
    return tuple(value)


def _number(value, origin: str, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(origin, key, f"a number (got {value!r})")
    return float(value)


def _variable(key: str, entry, origin: str) -> Variable:
    where = f"variables.{key}"
    if not isinstance(entry, dict):
        raise ConfigError(origin, where, "a table with lower, upper (and scale, start)")
    _no_unknown(entry, {"lower", "upper", "scale", "start"}, origin, where + ".")
    for k in ("lower", "upper"):
        if k not in entry:
            raise ConfigError(origin, f"{where}.{k}", "missing")
    lower, upper = _number(entry["lower"], origin, where + ".lower"), _number(entry["upper"], origin, where + ".upper")
    if not lower < upper:
        raise ConfigError(origin, where, f"lower ({lower:g}) must be below upper ({upper:g})")
    scale = _number(entry.get("scale", upper - lower), origin, where + ".scale")
    if not scale > 0:
        raise ConfigError(origin, where + ".scale", "must be > 0")
    start = entry.get("start")
    if start is not None:
        start = _number(start, origin, where + ".start")
        if not lower <= start <= upper:
            raise ConfigError(origin, where + ".start", f"{start:g} is outside [{lower:g}, {upper:g}]")
    return Variable(key, lower, upper, scale, start)


def _cases(entries, here: Path, origin: str) -> list[LoadCase]:
    if not isinstance(entries, list) or not entries:
        raise ConfigError(origin, "cases", "a list of [[cases]] tables, at least one")
    out = []
    for i, entry in enumerate(entries):
        where = f"cases[{i}]"
        if not isinstance(entry, dict):
            raise ConfigError(origin, where, "a table")
        _no_unknown(entry, CASE_KEYS, origin, where + ".")
        test = str(entry.get("test", "1"))
        if test not in ("1", "2", "3"):
            test = _relative(test, here, origin, where + ".test")
        seats = entry.get("seats", "stroking")
        if seats not in ("rigid", "stroking"):
            raise ConfigError(origin, where + ".seats", "rigid or stroking")
        weight = _number(entry.get("weight", 1.0), origin, where + ".weight")
        if not weight > 0:
            raise ConfigError(origin, where + ".weight", "must be > 0")
        name = str(entry.get("name", f"test{test}" if len(test) == 1 else Path(test).stem))
        out.append(LoadCase(name, test, seats, weight,
                            _string_list(entry.get("set", []), origin, where + ".set")))
    return out


def _objective(entry, origin: str) -> str:
    if not isinstance(entry, dict) or entry.get("kind") not in OBJECTIVES:
        raise ConfigError(origin, "objective.kind", f"one of {', '.join(OBJECTIVES)}")
    _no_unknown(entry, {"kind", "weights"}, origin, "objective.")
    return entry["kind"]


def _weights(entry, origin: str) -> dict:
    if entry.get("kind") != "weighted":
        if "weights" in entry:
            raise ConfigError(origin, "objective.weights", "only for kind = \"weighted\"")
        return {}
    weights = entry.get("weights")
    if not isinstance(weights, dict) or not weights:
        raise ConfigError(origin, "objective.weights", "a table of term = weight "
                                                        "(worst_dri, volume, gas_mass)")
    for term, w in weights.items():
        if term not in OBJECTIVES[:3]:
            raise ConfigError(origin, f"objective.weights.{term}", "not a term (worst_dri, volume, gas_mass)")
        _number(w, origin, f"objective.weights.{term}")
    return {k: float(v) for k, v in weights.items()}


def _constraints(table, origin: str) -> dict:
    """[constraints]: a number imposes the limit, false leaves it out."""
    out = _settings(table, CONSTRAINT_DEFAULTS, origin, "constraints")
    return {k: None if v is False else v for k, v in out.items()}


def _settings(table, defaults: dict, origin: str, where: str) -> dict:
    if not isinstance(table, dict):
        raise ConfigError(origin, where, "must be a table")
    _no_unknown(table, set(defaults), origin, where + ".")
    return {**defaults, **table}

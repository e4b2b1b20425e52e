"""The checks on a case's numbers, as data, so that the Python loaders and the exported C
program refuse the same values for the same reasons.

* Each key's own range is its schema Field (``config.Bounds``: refused, or a warning).
* Conditions between keys are :class:`Relation` s, ``margin(get) > 0``.  ``get(name)``
  returns a number when the loaders check a case's values, and a CasADi symbol of the
  parameter vector when the exporter writes them as the C Function ``cd_margins(p)``.

``export_checks`` gathers both for an exported case (docs/validation.md, input checks).
"""
from __future__ import annotations

import re

from dataclasses import dataclass
from typing import Callable

import casadi as ca

from crashdae.core import schema as cfg
from crashdae.core.schema import ConfigError

#: a beam shorter than this (m) has no direction: its residual is 0/0
MIN_BEAM_LENGTH_M = 1e-6


@dataclass(frozen=True)
class Relation:
    """A condition between keys: ``margin(get) > 0`` must hold; ``key`` is named when not."""

    key: str
    margin: Callable
    reason: str


def bag_relations(prefix: str = "", p_atm_key: str = "environment.p_atm_Pa") -> list[Relation]:
    """The bag's gas must have a positive absolute pressure (paper eq 13's p_B0)."""
    p0 = f"{prefix}bag.p0_gauge_Pa"
    return [Relation(p0, lambda get: get(p0) + get(p_atm_key),
                     "absolute pressure below vacuum (p0 gauge + p_atm <= 0)")]


def anti_bottoming_relations(prefix: str = "") -> list[Relation]:
    """The anti-bottoming bag fits inside the main bag and starts taut in its gas
    (components/airbag.py: its stretch law holds for P_i >= P)."""
    b, i = f"{prefix}bag.", f"{prefix}bag.anti_bottoming."
    return [Relation(i + "semi_axis_x_m", lambda get: get(b + "semi_axis_x_m") - get(i + "semi_axis_x_m"),
                     "must be below bag.semi_axis_x_m (the inner bag lies inside the main bag)"),
            Relation(i + "semi_axis_y_m", lambda get: get(b + "semi_axis_y_m") - get(i + "semi_axis_y_m"),
                     "must be below bag.semi_axis_y_m (the inner bag lies inside the main bag)"),
            Relation(i + "p0_gauge_Pa", lambda get: get(i + "p0_gauge_Pa") - get(b + "p0_gauge_Pa"),
                     "must be above bag.p0_gauge_Pa (the inner bag starts taut in the main chamber)")]


def bottle_relations(prefix: str = "", p_atm_key: str = "environment.p_atm_Pa") -> list[Relation]:
    """A stored-gas bottle holds gas above ambient pressure (it blows down into the bag)."""
    b = f"{prefix}bag.inflator.bottle_pressure_Pa"
    return [Relation(b, lambda get: get(b) - get(p_atm_key), "must be above the ambient pressure")]


def krash_spring_relations(prefix: str = "") -> list[Relation]:
    """The three-region spring needs S1 < S3 (paper Fig 9)."""
    s1, s3 = f"{prefix}krash_spring.S1_m", f"{prefix}krash_spring.S3_m"
    return [Relation(s3, lambda get: get(s3) - get(s1), "need 0 < S1_m < S3_m")]


def gear_relations(gear: str) -> list[Relation]:
    """The oleo's gas must keep a volume at full stroke (its pressure ~ 1/V)."""
    g = f"gear.{gear}."
    return [Relation(g + "gas_volume_m3",
                     lambda get: get(g + "gas_volume_m3") - get(g + "piston_area_m2") * get(g + "stroke_m"),
                     "must exceed piston area x stroke (the gas would be compressed to zero "
                     "volume)")]


def seat_relations(role: str, node: str) -> list[Relation]:
    """A stroking seat on ``node``: the bucket and occupant part of the node's mass, and
    an absorber that carries their weight on its first segment (it starts there)."""
    p = f"seats.{role}."
    return [Relation(p + "stroking_mass_kg",
                     lambda get: get(f"nodes.{node}.mass_kg") - get(p + "stroking_mass_kg"),
                     f"must be below nodes.{node}.mass_kg (the seat frame keeps the rest)"),
            Relation(p + "force_N[0]",
                     lambda get: get(p + "force_N[0]")
                     - get(p + "stroking_mass_kg") * get("aircraft.gravity_mps2"),
                     "must exceed the stroking mass's weight (the absorber carries it at rest)")]


def beam_relations(index: int, a: str, b: str) -> list[Relation]:
    """A beam's two nodes apart: its direction is the difference of their positions."""
    def length_margin(get):
        d2 = sum((get(f"nodes.{a}.{c}_m") - get(f"nodes.{b}.{c}_m")) ** 2 for c in "xyz")
        return d2 - MIN_BEAM_LENGTH_M ** 2
    return [Relation(f"structure.beams[{index}]", length_margin,
                     f"{a} and {b} are at the same place: a beam of zero length")]


def order_relations(key: str, n: int) -> list[Relation]:
    """Breakpoints of a curve strictly increasing (entry 0 > 0 is its Field's bound)."""
    return [Relation(f"{key}[{i}]", lambda get, i=i: get(f"{key}[{i}]") - get(f"{key}[{i - 1}]"),
                     f"must be above entry {i - 1} (the curve's breakpoints increase)")
            for i in range(1, n)]


def check(relations: list[Relation], values: dict, where: Callable[[str], str]) -> None:
    """Refuse the first relation ``values`` break; ``where(key)`` is its origin."""
    get = lambda name: _value(values, name)
    for r in relations:
        if not r.margin(get) > 0:
            raise ConfigError(where(r.key), r.key, r.reason)


def _value(values: dict, name: str) -> float:
    if name in values:
        return values[name]
    key, _, index = name.rpartition("[")
    return values[key][int(index[:-1])]


# -- for the exported program -------------------------------------------------------
@dataclass(frozen=True)
class ParameterBound:
    index: int                  # into the parameter vector
    bounds: cfg.Bounds
    warn: bool                  # outside: a warning line, the run goes on


@dataclass(frozen=True)
class ExportChecks:
    schema: dict
    values: dict            # the case's values (constants of relations)
    bounds: list            # ParameterBound
    relations: list         # the Relations that read a parameter
    margins: ca.Function    # cd_margins(p) -> one margin per relation (> 0 holds)


def export_checks(model, schema: dict, values: dict, relations: list[Relation]) -> ExportChecks:
    """The per-parameter bounds, and the relations as CasADi Function of p, of ``model``.

    Every parameter's key (list entries ``key[i]``) must have a Field of ``schema`` made
    of Bounds; a relation's key that is not a parameter enters as its value in
    ``values`` (a constant of the exported case)."""
    bounds = []
    for i, name in enumerate(model.param_names):
        field = schema[re.sub(r"\[\d+\]$", "", name)]     # a list entry: its list's Field
        refusing, warning = cfg.bounds_of(field)
        bounds += [ParameterBound(i, b, False) for b in refusing]
        bounds += [ParameterBound(i, b, True) for b in warning]
    index = {n: i for i, n in enumerate(model.param_names)}
    p = model.p_sym
    get = lambda name: p[index[name]] if name in index else _value(values, name)
    used = [r for r in relations if any(k in index for k in keys_of(r, values))]
    margins = ca.vertcat(*[r.margin(get) for r in used]) if used else ca.SX(0, 1)
    return ExportChecks(schema, values, bounds, used, ca.Function("cd_margins", [p], [ca.densify(margins)],
                                                          ["p"], ["margins"]))


def keys_of(relation: Relation, values: dict) -> list[str]:
    """The keys a relation reads (found by evaluating it with a recording getter)."""
    seen = []

    def get(name):
        seen.append(name)
        return _value(values, name)
    relation.margin(get)
    return seen

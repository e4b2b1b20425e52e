"""The EH101 crash case (cases/base.py's Case): the validated aircraft, scenario and
airbag design, its structure key and its values."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crashdae.cases import bag as bagcase
from crashdae.cases.eh101 import run as crash_run
from crashdae.cases.eh101.assemble import crash_model
from crashdae.cases.eh101.checks import beam_relations, gear_relations, seat_relations
from crashdae.cases.eh101.schema import OCCUPANTS, SCENARIO_SCHEMA, _aircraft_schema
from crashdae.core import relations as validity
from crashdae.core import schema as cfg
from crashdae.core.dae import Model
from crashdae.core.schema import Field


@dataclass
class CrashCase:
    aircraft_file: str
    aircraft: dict          # flat, validated
    scenario: dict
    airbag: bagcase.BagCase | None
    airbag_model: str       # "none", "spring" or "gas"
    design: str             # "none" or the design file's stem
    seats: str = "rigid"    # "rigid" (the paper's) or "stroking"
    test: str = "1"         # as given: a paper test or a scenario file
    airbags: str = "none"   # as given: none, a shipped design, a design file or positions
    #: --airbags positions: the aircraft file's other designs, (group, design, its nodes)
    airbag_groups: tuple = ()
    #: the --set overrides it was loaded with (recorded in its summary)
    overrides: tuple = ()
    kind = "eh101"

    # -- bag designs by position -------------------------------------------------------
    def bag_designs(self) -> list[tuple[str, "bagcase.BagCase"]]:
        """(parameter prefix, design): ``airbag`` for the design of every bag not in a
        group, ``airbag[<group>]`` for each group of ``[airbag_positions]``."""
        if not self.airbag:
            return []
        return [("airbag", self.airbag)] + [(f"airbag[{g}]", d) for g, d, _ in self.airbag_groups]

    def positions(self) -> dict:
        """--airbags positions: the design file of every bag and of each group."""
        return {"default": self.airbag.source,
                **{g: {"design": d.source, "nodes": list(nodes)} for g, d, nodes in self.airbag_groups}}

    def bag_design_of(self, node: str) -> str:
        """The parameter prefix of the bag design at ``node``."""
        return next((f"airbag[{g}]" for g, _, nodes in self.airbag_groups if node in nodes),
                    "airbag")

    # -- the Case protocol (cases/base.py) -------------------------------------------
    @property
    def source(self) -> str:
        return self.aircraft_file

    def options(self) -> dict:
        return {"test": self.test, "airbags": self.airbags, "airbag_model": self.airbag_model
                if self.airbag_model != "none" else None, "seats": self.seats}

    def model(self) -> Model:
        return crash_model(self)

    def plan(self, model: Model | None = None, rtol: float | None = None,
             atol: float | None = None):
        return crash_run.plan(self, model or self.model(), rtol, atol)

    def sensitivity_parameters(self, model: Model) -> list[str]:
        """The airbag design's (gas bags), or the bag height and the KRASH spring values
        the model uses (springs); none without airbags (then name them)."""
        if self.airbag_model == "gas":
            return bagcase.sensitivity_keys("airbag.bag.", self.airbag.vent_model)
        if self.airbag_model == "spring":
            return ["airbag.bag.semi_axis_y_m"] + [
                n for n in model.param_names
                if n.startswith("airbag.krash_spring.") and n not in model.unused_parameters()]
        return []

    def command(self, verb: str) -> str:
        return (f"crashdae {verb} {self.source} --test {self.test} --airbags {self.airbags}"
                + (f" --airbag-model {self.airbag_model}" if self.airbags != "none" else "")
                + (f" --seats {self.seats}" if self.seats != "rigid" else ""))

    def sweep_columns(self) -> dict[str, str]:
        return dict(crash_run.SWEEP_COLUMNS)

    def run(self, model: Model, result) -> "crash_run.CrashRun":
        return crash_run.CrashRun(self, model, result)

    # -- structure ----------------------------------------------------------------
    @property
    def gear_down(self) -> bool:
        return self.scenario["scenario.gear"] == "down"

    def node_names(self) -> list[str]:
        return [k[len("nodes."):-len(".mass_kg")] for k in self.aircraft
                if k.startswith("nodes.") and k.endswith(".mass_kg")]

    def gear_names(self) -> list[str]:
        return sorted({k.split(".")[1] for k in self.aircraft if k.startswith("gear.")})

    def structure_key(self) -> tuple:
        a = self.aircraft
        nodes = tuple((n, a[f"nodes.{n}.belly"], int(a[f"nodes.{n}.springs_per_bag"]))
                      for n in self.node_names())
        beams = tuple(tuple(b) for b in a["structure.beams"])
        limited = tuple(sorted(k for k, v in a.items() if k.endswith(".load_limit_N") and v > 0))
        belly = tuple(sorted((k, len(v)) for k, v in a.items()
                             if k.startswith("belly.") and isinstance(v, list)))
        gears = tuple((g, tuple(a[f"gear.{g}.nodes"]), len(a[f"gear.{g}.tyre_force_N"]))
                      for g in self.gear_names())
        roles = tuple(a[f"aircraft.{r}"] for r in ("lift_node", "pilot_node", "passenger_node",
                                                  "engine_node"))
        bag = (self.airbag_model, tuple(
            (prefix, d.structure, len(d.values_by_key["krash_spring.F1_N"]),
             tuple(n for n in self.node_names() if self.bag_design_of(n) == prefix))
            for prefix, d in self.bag_designs()))
        seats = (self.seats, tuple(len(a[f"seats.{r}.stroke_m"]) for r in OCCUPANTS)
                 if self.seats == "stroking" else ())
        return (nodes, beams, limited, belly, gears, roles, tuple(a["aircraft.cabin_centre_bag"]),
                self.gear_down, bag, seats)

    # -- values -------------------------------------------------------------------
    def values(self) -> dict[str, float]:
        """All numeric keys (lists expanded to key[i]) -> value."""
        items = list(self.aircraft.items()) + list(self.scenario.items())
        for prefix, design in self.bag_designs():
            items += [(f"{prefix}.{k}", v) for k, v in design.values_by_key.items()]
        return cfg.numeric_values(items)

    def settings(self) -> dict:
        out = {**self.aircraft, **self.scenario}
        for prefix, design in self.bag_designs():
            out.update({f"{prefix}.{k}": v for k, v in design.settings().items()})
        return out

    def parameters(self, model: Model) -> np.ndarray:
        vals = self.values()
        return model.parameter_vector({k: vals[k] for k in model.param_names})

    # -- checks (for the exported program: crashdae/core/relations.py) ---------------------
    def schema(self) -> dict[str, Field]:
        """Every key's Field: the aircraft's (by the names its file declares), the
        scenario's and the airbag design's (prefixed ``airbag.``)."""
        out = _aircraft_schema(cfg.read_toml(self.aircraft_file), self.aircraft_file)
        out.update(SCENARIO_SCHEMA)
        for prefix, _ in self.bag_designs():
            out.update({f"{prefix}.{k}": f for k, f in bagcase.SCHEMA.items()})
        return out

    def relations(self) -> list:
        """Every condition between keys the loaders check, and the breakpoint order of
        each curve (its Field checks that in Python)."""
        schema, flat = self.schema(), {**self.aircraft, **self.scenario}
        out = (beam_relations(self.aircraft["structure.beams"]) + gear_relations(self.aircraft)
               + seat_relations(self.aircraft))
        for prefix, design in self.bag_designs():
            out += bagcase.relations(design.values_by_key, f"{prefix}.")
            flat.update({f"{prefix}.{k}": v for k, v in design.values_by_key.items()})
        return out + [r for key, value in flat.items() if key in schema
                      and schema[key].kind == "list" and cfg.is_increasing(schema[key])
                      for r in validity.order_relations(key, len(value))]

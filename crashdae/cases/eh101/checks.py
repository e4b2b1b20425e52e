"""Checks of an aircraft file on its data, before a model is built: node roles, beams
that make one structure, curve lengths, and the relations between keys."""
from __future__ import annotations

from crashdae.core import relations as validity
from crashdae.core.schema import ConfigError


def _check_beams_make_one_structure(v, beams, nodes, where):
    """Conditions that make the frame's stiffness singular, checked on the data: a beam
    given twice, a beam of zero length, a node no beam connects to the rest."""
    seen = {}
    for i, (a, b, _) in enumerate(beams):
        pair = frozenset((a, b))
        if pair in seen:
            raise ConfigError(where("structure.beams"), f"structure.beams[{i}]",
                              f"{a}-{b} is already beam {seen[pair]}")
        seen[pair] = i
    validity.check(beam_relations(beams), v, lambda key: where("structure.beams"))
    links = {n: set() for n in nodes}
    for a, b, _ in beams:
        links[a].add(b)
        links[b].add(a)
    start = sorted(nodes)[0]
    reached, todo = {start}, [start]
    while todo:
        for m in links[todo.pop()] - reached:
            reached.add(m)
            todo.append(m)
    lost = sorted(nodes - reached)
    if lost:
        raise ConfigError(where(f"nodes.{lost[0]}.mass_kg"), f"nodes.{lost[0]}",
                          f"no beam connects it to the rest of the structure "
                          f"({len(lost)} node(s) apart: {', '.join(lost[:5])})")


def _check_topology(v, origins):
    nodes = {k[len("nodes."):-len(".mass_kg")] for k in v if k.startswith("nodes.") and k.endswith(".mass_kg")}
    sections = {k.split(".")[1] for k in v if k.startswith("sections.")}
    where = lambda key: origins.get(key, origins[""])
    for key in ("aircraft.lift_node", "aircraft.pilot_node", "aircraft.passenger_node",
                "aircraft.engine_node"):
        if v[key] not in nodes:
            raise ConfigError(where(key), key, f"no node named {v[key]!r}")
    bag_nodes = v["aircraft.cabin_centre_bag"]
    if not (isinstance(bag_nodes, list) and bag_nodes and all(n in nodes for n in bag_nodes)):
        raise ConfigError(where("aircraft.cabin_centre_bag"), "aircraft.cabin_centre_bag",
                          "expected a list of node names")
    beams = v["structure.beams"]
    if not isinstance(beams, list):
        raise ConfigError(where("structure.beams"), "structure.beams", "expected a list")
    for i, beam in enumerate(beams):
        ok = (isinstance(beam, list) and len(beam) == 3 and beam[0] in nodes and beam[1] in nodes
              and beam[0] != beam[1] and beam[2] in sections)
        if not ok:
            raise ConfigError(where("structure.beams"), f"structure.beams[{i}]",
                              f"expected [node, other node, section], got {beam!r}")
    _check_beams_make_one_structure(v, beams, nodes, where)
    for key, val in v.items():
        if key.startswith("gear.") and key.endswith(".nodes"):
            if not (isinstance(val, list) and val and all(n in nodes for n in val)):
                raise ConfigError(where(key), key, "expected a list of node names")
        if key.startswith("belly.") and key.endswith(".force_N"):
            if len(val) != len(v[key[:-len("force_N")] + "deflection_m"]):
                raise ConfigError(where(key), key, "needs one force per deflection")
        if key.startswith("gear.") and key.endswith(".tyre_force_N"):
            if len(val) != len(v[key[:-len("force_N")] + "deflection_m"]):
                raise ConfigError(where(key), key, "needs one force per deflection")
        if key.startswith("seats.") and key.endswith(".force_N"):
            if len(val) != len(v[key[:-len("force_N")] + "stroke_m"]):
                raise ConfigError(where(key), key, "needs one force per stroke point")
    _check_airbag_positions(v, where)
    validity.check(gear_relations(v) + seat_relations(v), v, where)


def _check_airbag_positions(v, where):
    """Each group of [airbag_positions] names bag nodes (springs_per_bag > 0), each node
    in one group at most; group names are words (they become ``airbag[<group>]``)."""
    seen = {}
    for key in (k for k in v if k.startswith("airbag_positions.") and k.endswith(".nodes")):
        group = key[len("airbag_positions."):-len(".nodes")]
        if not group.isidentifier():
            raise ConfigError(where(key), key, "a group name must be a word (letters, digits, _)")
        nodes = v[key]
        bags = lambda n: v.get(f"nodes.{n}.springs_per_bag", 0) > 0
        if not (isinstance(nodes, list) and nodes and all(isinstance(n, str) and bags(n) for n in nodes)):
            raise ConfigError(where(key), key, "expected a list of nodes that carry airbags "
                                               "(springs_per_bag > 0)")
        for n in nodes:
            if n in seen:
                raise ConfigError(where(key), key, f"node {n!r} is also in group {seen[n]!r}")
            seen[n] = group


def seat_relations(v) -> list:
    roles = sorted({k.split(".")[1] for k in v if k.startswith("seats.")})
    return [r for role in roles if f"aircraft.{role}_node" in v
            for r in validity.seat_relations(role, v[f"aircraft.{role}_node"])]


def beam_relations(beams) -> list:
    return [r for i, (a, b, _) in enumerate(beams) for r in validity.beam_relations(i, a, b)]


def gear_relations(v) -> list:
    gears = sorted({k.split(".")[1] for k in v if k.startswith("gear.")})
    return [r for g in gears for r in validity.gear_relations(g)]

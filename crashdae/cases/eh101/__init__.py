"""The EH101 crash case kind (paper Section 3): the KRASH-style aircraft with its
scenario (tests 1-3, requirement crashes) and airbag design.

Files: ``schema`` (every key), ``checks`` (the data checked before a model is
built), ``load`` (files and ``--set`` into a CrashCase), ``case`` (the Case
protocol), ``assemble`` (the DAE, in the paper's order), ``run`` (plan, summary
rules, the reading of a run), ``calibration_ranges`` (the calibrated numbers).
"""
from crashdae.cases.base import CaseKind, register
from crashdae.cases.eh101.assemble import crash_model
from crashdae.cases.eh101.case import CrashCase
from crashdae.cases.eh101.checks import beam_relations, gear_relations, seat_relations
from crashdae.cases.eh101.load import (PAPER_TESTS, airbag_design_path, load, load_aircraft,
                                       load_case, scenario_path)
from crashdae.cases.eh101.readings import CUT_SHIFT_S, FILTER_CLASSES, ROLES, TO_REBOUND
from crashdae.cases.eh101.run import (CrashRun, format_occupants, occupant_rules,
                                      occupant_signals, plan, recorded_outputs, summary_rules)
from crashdae.cases.eh101.schema import (AIRBAG_MODELS, AIRCRAFT_FIXED, OCCUPANTS,
                                         SCENARIO_SCHEMA, SEAT_MODELS)

KIND = register(CaseKind("eh101", "an aircraft", lambda raw: "nodes" in raw, load,
                         ("test", "airbags", "airbag_model", "seats")))

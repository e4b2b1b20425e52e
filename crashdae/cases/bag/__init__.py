"""The single-bag case kind (AIRBAGSIM, paper Figs 1-3): an impactor on one airbag."""
from crashdae.cases.bag.case import (BagCase, BagRun, FIG3_EVENTS, HISTORY_COLUMNS, SCHEMA,
                                     SUMMARY_RULES, bag_model, load, load_case, plan,
                                     relations, sensitivity_keys)
from crashdae.cases.base import CaseKind, register

KIND = register(CaseKind("bag", "a bag case", lambda raw: "impactor" in raw and "nodes" not in raw,
                         load))

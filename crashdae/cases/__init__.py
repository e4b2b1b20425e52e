"""Case kinds, one folder each, behind one protocol (base.py): the single bag and the
EH101 crash.  ``load(source, options, overrides)`` picks the kind by the file."""
from crashdae.cases import bag, eh101  # noqa: F401  (the shipped kinds register themselves)
from crashdae.cases.base import KINDS, Case, CaseKind, Run, kind_of, load, register

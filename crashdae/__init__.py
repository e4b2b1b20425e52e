"""crashdae: rotorcraft crash and external-airbag simulation as one symbolic CasADi DAE.

Entry points: ``crashdae.bag`` (the single bag) and ``crashdae.crash`` (the EH101
crash); any case by its file: ``crashdae.cases.load``; runs, sensitivities,
sweeps and the C export in ``crashdae.workflows``.  The layers are described in
docs/design.md.
"""

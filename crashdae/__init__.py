"""crashdae: rotorcraft crash and external-airbag simulation as one symbolic CasADi DAE.

``crashdae.sensitivities(case, params=None)``: local sensitivities of a run's
results (``crashdae/sensitivity.py``); cases from ``crashdae.bag.load_case`` or
``crashdae.crash.load``.
"""


def sensitivities(case, params=None, **kwargs):
    """See ``crashdae.sensitivity.sensitivities``."""
    from .sensitivity import sensitivities as run
    return run(case, params, **kwargs)

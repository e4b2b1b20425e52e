"""Design optimisation (``crashdae optimize``, docs/optimisation.md): the bag system that
best meets a specification's objective and limits over its load cases, by SLSQP with
gradients from the forward sensitivities.

spec.py (the file), measures.py (a load case's measures), problem.py (evaluations and
the NLP), search.py (SLSQP, multi-start, KKT), verify.py, front.py, gradcheck.py,
workflow.py (the command: files), report.py (report.md and figures).
"""

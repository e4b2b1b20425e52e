"""Calibration of the baseline aircraft on the paper's no-airbag evidence (issue 10)."""

"""The limits each occupant criterion is judged against (docs/models/occupants.md)."""

DRI_LIMIT = 18.0                # Dynamic Response Index, ~5% risk of spinal injury
LUMBAR_LIMIT_N = 6672.0         # 1500 lbf, 14 CFR 27.562 / 29.562 (170 lb ATD)
PEAK_LIMIT_G = 25.0             # the paper's vertical tolerance (Def Stan 00-970)
#: levels whose time-beyond the summary gives (for duration-based tolerance curves)
DURATION_LEVELS_G = (10.0, 15.0, 20.0, 25.0)

"""The baseline aircraft against its calibration targets (the paper's results without
airbags; crashdae/workflows/calibration/targets.py): the six Tables 6-7 peaks and the Test 3
gear timeline, each with its tolerance, on the current models/eh101.toml.

    python studies/calibration_targets.py
"""
from crashdae import crash
from crashdae.workflows.calibration.targets import PEAK_TOL, TEST3, peak_values, gear_timeline_values

if __name__ == "__main__":
    runs = {t: crash.simulate(crash.load("models/eh101.toml", t, "none"), solver="native")
            for t in (1, 2, 3)}
    print(f"{'peak':22s} {'ours':>9s} {'paper':>7s} {'dev':>7s}  within {PEAK_TOL:.0%}  on cut")
    for (test, role), v in peak_values(runs).items():
        print(f"test {test} {role:15s} {v['value']:9.1f} {v['paper']:7.0f} {v['deviation']:+7.0%}  "
              f"{'yes' if abs(v['deviation']) <= PEAK_TOL else 'no':>9s}  {v['on_cut']}")
    values = gear_timeline_values(runs[3], runs[2])
    print(f"\n{'Test 3 target':28s} {'ours':>9s} {'target':>9s} {'tol':>7s}  met")
    for tgt in TEST3:
        v = values[tgt.key]
        shown = "-" if v is None else f"{v:9.4f}"
        print(f"{tgt.key:28s} {shown:>9s} {tgt.target:9.4f} {tgt.tolerance:7.3f}  "
              f"{'yes' if tgt.met(v) else 'no'}")

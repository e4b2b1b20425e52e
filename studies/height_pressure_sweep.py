"""Sensitivity sweep from a script: peak deceleration vs bag height and pressure
(design 1's vent rate k = 400 kPa/s; low pressures end early by the Fig 3
criterion "pressure below atmospheric", shown in the last column).

    python studies/height_pressure_sweep.py

One symbolic model is built once; every point only changes parameter values.
"""
import itertools

from crashdae import bag

if __name__ == "__main__":
    print(f"{'Y (m)':>6} {'p0 (kPa)':>9} {'peak decel (g)':>15} {'max disp (m)':>13}  end")
    for Y, p0 in itertools.product((0.4, 0.5, 0.6, 0.75), (0.01, 2.0, 4.0, 8.0)):
        case = bag.load_case("models/airbags/design1.toml",
                             [f"bag.semi_axis_y_m={Y}", f"bag.p0_gauge_Pa={p0 * 1e3}"])
        s = bag.simulate(case).summary()
        print(f"{Y:6.2f} {p0:9.2f} {s['peak_deceleration_g']:15.2f} {s['max_displacement_m']:13.3f}  {s['end_reason']}")

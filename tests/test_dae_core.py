"""The DAE container: symbolic parameters, one build, consistent ICs, residual form."""
import numpy as np
import pytest

from crashdae import bag
from crashdae.core.dae import DAE
from crashdae.solve.idas import idas_solver


def test_parameters_are_symbols_and_solving_again_rebuilds_nothing(models):
    m1 = bag.bag_model()
    assert bag.bag_model() is m1      # cached structure
    # every physical number of the case file is a parameter of the model
    case = bag.load_case(models / "airbags" / "design1.toml")
    physical = {k for k in case.values_by_key if k.split(".")[0] in ("impactor", "bag", "environment")
                and isinstance(case.values_by_key[k], float)}
    orifice_only = {"bag.vent.area_m2", "bag.vent.discharge_coefficient",
                    "bag.vent.porosity_m3_per_s_Pa", "bag.vent.regularisation_Pa",
                    "bag.vent.burst_gauge_Pa", "bag.vent.open_after_contact_s",
                    "bag.vent.opening_time_s",
                    "bag.gas_temperature_K", "bag.gas_constant_J_per_kgK"}
    # the anti-bottoming bag's and the inflator's keys are parameters of the models that
    # have one
    inner = {k for k in physical if k.startswith(("bag.anti_bottoming.", "bag.inflator."))}
    assert physical - orifice_only - inner <= set(m1.param_names)
    with_inner = bag.load_case(models / "airbags" / "design1_anti_bottoming.toml").model()
    assert {k for k in inner if "anti_bottoming" in k} - {
        "bag.anti_bottoming.passage_area_m2",
        "bag.anti_bottoming.passage_discharge_coefficient"} <= set(with_inner.param_names)
    inflating = bag.load_case(models / "airbags" / "design1_generator.toml").model()
    assert {"bag.inflator.fire_before_contact_s", "bag.inflator.gas_temperature_K",
            "bag.inflator.packed_volume_fraction"} <= set(inflating.param_names)
    run_a = bag.simulate(case)
    solver = idas_solver(m1, 1e-8, 1e-10, None, 5e-3, 50)
    run_b = bag.simulate(bag.load_case(models / "airbags" / "design1.toml",
                                       ["bag.semi_axis_y_m=0.75"]))
    assert idas_solver(m1, 1e-8, 1e-10, None, 5e-3, 50) is solver
    assert run_b.model is run_a.model
    assert run_b.summary()["max_displacement_m"] > run_a.summary()["max_displacement_m"]


def test_residual_form_matches_semi_explicit(models):
    m = bag.bag_model()
    p = bag.load_case(models / "airbags" / "design1.toml").parameters(m)
    x, z = m.initial_state(p)
    f, g = (np.array(v).ravel() for v in m.dae_fn(0.0, x, z, p))
    y, yp = np.concatenate([x, z]), np.concatenate([f, np.zeros(m.nz)])
    res = np.array(m.residual_fn(0.0, y, yp, p)).ravel()
    assert np.max(np.abs(res)) < 1e-10          # consistent: F(t0, y0, y0', p) = 0
    # iteration matrix = dF/dy + cj dF/dy', checked by finite differences
    cj, eps = 7.0, 1e-7
    J = np.array(m.residual_jac_fn(0.0, y, yp, p, cj))
    for j in range(len(y)):
        dy = np.zeros(len(y))
        dy[j] = eps * max(1.0, abs(y[j]))
        fd = (np.array(m.residual_fn(0.0, y + dy, yp + cj * dy, p)).ravel() - res) / dy[j]
        np.testing.assert_allclose(J[:, j], fd, rtol=1e-4, atol=1e-6)


def test_build_checks_structure():
    dae = DAE("broken")
    x = dae.state("x", 1.0)
    with pytest.raises(ValueError, match="without a derivative"):
        dae.build()
    dae.derivative(x, -x)
    dae.algebraic("z", 0.0)
    with pytest.raises(ValueError, match="constraints"):
        dae.build()
    with pytest.raises(ValueError, match="twice"):
        dae.parameter("x", 1.0)


def test_scikits_odes_ida_importable():
    from scikits.odes import dae as odes_dae
    # a tiny index-1 DAE through IDA proves the SUNDIALS build links
    def res(t, y, yp, out):
        out[0] = yp[0] + y[0]
        out[1] = y[1] - y[0] ** 2
    sol = odes_dae("ida", res, old_api=False, algebraic_vars_idx=[1],
                   rtol=1e-8, atol=1e-10).solve([0.0, 1.0], [1.0, 1.0], [-1.0, 0.0])
    assert sol.values.y[-1][0] == pytest.approx(np.exp(-1), rel=1e-6)


def test_event_crossing_is_timed_by_the_cubic_through_the_grid():
    """A curved crossing on a 1e-5 s grid: the cubic's root is within 1e-10 s,
    where the linear crossing is off by ~h^2 a / 8 = 1.25e-8 s."""
    from crashdae.solve.events import crossing_time
    h, a, t_root = 1e-5, 1e3, 3.37e-5
    ts = h * np.arange(1, 9)
    values = 1.0 - np.exp(a * (ts - t_root))        # > 0 before, <= 0 after
    k = int(np.argmax(values <= 0))
    t_cubic = crossing_time(ts, values, k, 0.0, 1.0 - np.exp(-a * t_root))
    assert abs(t_cubic - t_root) < 1e-10
    t_lin = ts[k - 1] + h * values[k - 1] / (values[k - 1] - values[k])
    assert abs(t_lin - t_root) > 1e-9                # the test can tell them apart


def test_the_energy_total_output_is_the_sum_of_the_terms_in_order():
    """DAE.build's energy_total_J (core/dae.py), read by the energy audit, is the terms'
    sum in declaration order: bitwise what adding the recorded terms gives."""
    from crashdae import bag
    from crashdae.core.dae import ENERGY_TOTAL
    run = bag.simulate(bag.load_case("models/airbags/design1.toml"), solver="idas")
    names = run.model.energy_names
    total = np.zeros(len(run.result.t))
    for name in names:
        total += run.result[name]
    assert len(names) > 3 and ENERGY_TOTAL in run.model.output_names
    np.testing.assert_array_equal(run.result[ENERGY_TOTAL], total)

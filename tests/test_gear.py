"""The oleo failure law of a landing-gear leg (crashdae/components/gear.py): an intact
leg stays intact whatever rounding error its failure fraction carries, a leg whose
failure has begun fails by itself, and an overload starts the failure."""
import tomllib

import pytest

from crashdae.components.gear import FAILURE_ONSET, GEAR_KEYS, add_gear
from crashdae.core.dae import DAE
from crashdae.core.files import MODELS_DIR
from crashdae.solve.idas import IdasSolver

TAU_F = 1e-5            # s, the shipped regularisation.failure_time_s
T_END = 2e-3            # s: 200 tau_f, in which an error of 1e-12 would grow by e^200


def leg_on_the_ground(initial_damage, failure_load_N=None):
    """The shipped left main leg under a fixed attachment, its tyre just touching the
    ground: it carries its axle's weight (about 600 N)."""
    with open(MODELS_DIR / "eh101.toml", "rb") as f:
        leg = tomllib.load(f)["gear"]["main_left"]
    prm = {k: leg[k] for k in GEAR_KEYS}
    if failure_load_N is not None:
        prm["failure_load_N"] = failure_load_N
    dae = DAE("leg")
    add_gear(dae, "leg", prm, attach_z0=1.0, attach_w=0.0, attach_dw=0.0, gear_height=1.0,
             gravity=9.81, p_atm=101325.0, velocity_z0=0.0, contact_eps=1e-3,
             failure_time_s=TAU_F)
    dae.start_at(dae.symbol("leg.failure_fraction"), initial_damage)
    model = dae.build()
    return IdasSolver(model, rtol=1e-8, atol=1e-14).solve(model.parameter_vector(), T_END)


def test_an_intact_leg_with_a_rounding_error_of_damage_stays_intact():
    """Without the onset, d = 0 is unstable: 2.8e-18 left by IDA's Newton update failed
    an intact main leg of test 3 within 0.3 ms (docs/validation.md, Backends)."""
    for error in (2.8e-18, 1e-12, -1e-12, FAILURE_ONSET / 2):
        d = leg_on_the_ground(error)["leg.failure_fraction"]
        # d' is exactly 0 below the onset without overload; 1e-6 of the error leaves
        # room for the solver's rounding (the unstable law gives d = 1 here)
        assert abs(d[-1] - error) <= 1e-6 * abs(error), (error, d[-1])


def test_a_failure_once_begun_completes_without_overload():
    """From d = 10 x onset, d' >= (d - d_on)/tau_f until d nears 1: e-fold every tau_f,
    so the leg has failed (d > 0.99) well within 200 tau_f."""
    result = leg_on_the_ground(10 * FAILURE_ONSET)
    assert result["leg.failure_fraction"][-1] > 0.99
    assert abs(result["leg.oleo_force_N"][-1]) < 0.01 * 600


def test_an_overload_starts_the_failure():
    """A failure load below the axle's weight: the overload alone takes d past the
    onset, and the leg fails."""
    result = leg_on_the_ground(0.0, failure_load_N=100.0)
    assert result["leg.failure_fraction"][-1] > 0.99

"""One airbag as an index-1 DAE component (paper eqs 6-16, Fig 3).

Unknowns per bag: volume V and absolute pressure P (algebraic), and one gas
state: the cumulative vent decrement q (Pa) for the paper's constant-rate vent,
or the gas mass fraction mu = m / m0 for the orifice vent.  Constraints:

    0 = V - V_r(s) (1 + S (P - P_a))          stretch, eq 14
    0 = P - P0 (V0 / V)^gamma + q             isentropic gas with vent, eqs 13, 16
    0 = P - P0 (mu V0 / V)^gamma              isentropic gas of mass mu m0 (orifice)

V0 = V_r(0) (1 + S p0): the bag is pre-stretched by its initial gauge pressure.
The bag never pulls: F = max(P - P_a, 0) A(s).  An anti-bottoming bag inside
(``[bag.anti_bottoming]``, _InnerGeometry) takes the part A_i of the footprint and
V_i of the envelope: F = max(g, 0) (A - A_i) + max(g_i, 0) A_i, 0 = V + V_i - V_r (1 + S g).

Energy bookkeeping (all in J, exact identities of the equations above):
  gas internal energy   U = P V / (gamma - 1)
  atmosphere work       P_a (V - V0)
  stretch work          int (P - P_a) d(V - V_r)
                        = S/2 (V_r g^2 - V_r0 g0^2) + int S/2 g^2 dV_r,  g = P - P_a
  vented energy         constant rate: gamma q V / (gamma - 1) - int k V dt
                        orifice:       int mdot h dt,  h = gamma/(gamma-1) P / rho
  slack work            int -min(P - P_a, 0) A ds  (the no-pull clamp's share)
so that the impactor's work on the bag equals their sum (docs/theory.md).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from crashdae.components import chamber, ellipsoid, inflator as inflation, vent as venting
from crashdae.core.dae import DAE


#: a bag compressed by this fraction of its height 2Y has bottomed (Fig 3's s > 2Y): the
#: last percent holds the folded fabric, and there the gas volume and the contact
#: area's change vanish together, which no integrator can follow to the end
BOTTOMED_AT = 0.99
#: beyond BOTTOMED_AT the compression a bag in an aircraft sees levels off, within this
#: fraction of its height, at (BOTTOMED_AT + FLAT_BLEND / 2) 2Y: the bag lies flat
FLAT_BLEND = 0.005


def flattened(s, Y):
    """(s_bag, ds_bag/ds): the compression s as the bag sees it, equal to s up to
    BOTTOMED_AT of the height 2Y, then levelling off (C1: s - (s - a)^2 / (2 d) over
    [a, a + d], d = FLAT_BLEND 2Y) so that the gas volume stays positive.  The force
    the bag exerts, F ds_bag/ds, fades to zero as it flattens: the airframe's belly,
    which reaches the ground at s = 2Y, takes over (docs/theory.md)."""
    a, d = 2 * Y * BOTTOMED_AT, 2 * Y * FLAT_BLEND
    u = ca.fmin(ca.fmax(s - a, 0), d)
    return s - ca.fmax(s - a - d, 0) - u**2 / (2 * d), 1 - u / d


@dataclass
class AirbagTerms:
    """What a bag hands back to the structure it is attached to."""

    force: ca.SX          # N, on the impactor / airframe, >= 0
    pressure: ca.SX       # Pa absolute
    volume: ca.SX         # m^3
    area: ca.SX           # m^2 contact area


@dataclass(frozen=True)
class BagStructure:
    """What a bag design's model is made of (the symbols it declares); its numbers are
    parameters.  ``valve_points``: length of the orifice's area-versus-gauge table (0:
    fixed area); ``anti_bottoming``: a sealed inner bag; ``passage``: an orifice between
    it and the main chamber (needs the orifice vent)."""

    vent_model: str = "constant_rate"
    area_model: str = "exact"
    valve_points: int = 0
    anti_bottoming: bool = False
    passage: bool = False
    inflator: str = "none"
    inflator_points: int = 0

    @property
    def inflating(self) -> bool:
        return self.inflator != "none"

    def label(self) -> str:
        """The model's name suffix: empty parts are left out (stable for old structures)."""
        return ",".join([self.vent_model, self.area_model]
                        + ([f"valve{self.valve_points}"] if self.valve_points else [])
                        + (["anti_bottoming"] if self.anti_bottoming else [])
                        + (["passage"] if self.passage else [])
                        + ([f"{self.inflator}{self.inflator_points or ''}"] if self.inflating else []))


@dataclass
class BagParameters:
    """The parameter symbols of one bag design, shared by all bags built from it."""

    structure: BagStructure
    X: ca.SX
    Y: ca.SX
    p0_gauge: ca.SX
    stretch: ca.SX
    gamma: ca.SX
    p_atm: ca.SX
    vent: dict
    inner: dict | None = None
    inflator: dict | None = None

    @property
    def vent_model(self) -> str:
        return self.structure.vent_model


def declare_bag_parameters(dae: DAE, prefix: str, structure: BagStructure, p_atm) -> BagParameters:
    """Declare ``{prefix}.<key>`` parameters with the model-file key names."""
    vent_model, valve_points = structure.vent_model, structure.valve_points
    if vent_model not in venting.VENT_MODELS:
        raise ValueError(f"unknown vent model {vent_model!r}")
    if structure.passage and (vent_model != "orifice" or not structure.anti_bottoming):
        raise ValueError("a passage joins an anti-bottoming bag to an orifice-vented main chamber")
    if structure.inflating and (vent_model != "orifice" or structure.anti_bottoming):
        raise ValueError("an inflator fills an orifice-vented bag without an inner bag")
    prm = lambda key, default, unit, doc: dae.parameter(f"{prefix}.{key}", default, unit, doc)
    vent = {}
    if vent_model == "constant_rate":
        vent["k"] = prm("vent.rate_Pa_per_s", 400e3, "Pa/s", "pressure decrement rate k, eq 15")
    else:
        vent["T0"] = prm("gas_temperature_K", 293.15, "K", "initial gas temperature")
        vent["R"] = prm("gas_constant_J_per_kgK", 287.05, "J/(kg K)", "gas constant")
        vent["area"] = prm("vent.area_m2", 0.0, "m^2", "vent area")
        vent["cd"] = prm("vent.discharge_coefficient", 0.6, "-", "vent discharge coefficient")
        vent["leak"] = prm("vent.porosity_m3_per_s_Pa", 0.0, "m^3/(s Pa)", "fabric leak coefficient")
        vent["dp_reg"] = prm("vent.regularisation_Pa", 1.0, "Pa",
                             "orifice law linear below this gauge pressure")
        vent["burst"] = prm("vent.burst_gauge_Pa", 0.0, "Pa",
                            "orifice closed until this gauge pressure, 0 = open from the start")
        vent["t_open"] = prm("vent.open_after_contact_s", venting.NEVER_S, "s",
                             "orifice opens this long after contact (default: never)")
        vent["tau"] = prm("vent.opening_time_s", 1e-3, "s", "time constant of the opening")
        table = "vent.area_vs_gauge"
        vent["valve"] = ([prm(f"{table}.gauge_Pa[{i}]", 1e4 * (i + 1), "Pa", "valve table: gauge pressure")
                          for i in range(valve_points)],
                         [prm(f"{table}.area_m2[{i}]", 0.0, "m^2", "valve table: vent area")
                          for i in range(valve_points)]) if valve_points else None
    out = BagParameters(
        structure=structure,
        X=prm("semi_axis_x_m", 0.6, "m", "horizontal semi-axis X (Fig 2)"),
        Y=prm("semi_axis_y_m", 0.5, "m", "vertical semi-axis Y, bag height 2Y (Fig 2)"),
        p0_gauge=prm("p0_gauge_Pa", 4000.0, "Pa", "initial gauge pressure"),
        stretch=prm("stretch_m2_per_N", 2e-6, "m^2/N", "fabric stretch factor S, eq 14"),
        gamma=prm("gamma", 1.4, "-", "isentropic exponent, eq 13"),
        p_atm=p_atm, vent=vent)
    if structure.anti_bottoming:
        out.inner = _declare_inner(prm, structure.passage)
    if structure.inflating:
        out.inflator = inflation.declare_inflator_parameters(prm, structure.inflator,
                                                             structure.inflator_points)
    return out


def _declare_inner(prm, passage: bool) -> dict:
    """The anti-bottoming bag's parameters (``{prefix}.anti_bottoming.<key>``)."""
    key = lambda k: f"anti_bottoming.{k}"
    inner = {"X": prm(key("semi_axis_x_m"), 0.4, "m", "anti-bottoming bag: horizontal semi-axis"),
             "Y": prm(key("semi_axis_y_m"), 0.2, "m", "anti-bottoming bag: vertical semi-axis"),
             "p0_gauge": prm(key("p0_gauge_Pa"), 2e4, "Pa", "anti-bottoming bag: initial gauge pressure"),
             "stretch": prm(key("stretch_m2_per_N"), 2e-6, "m^2/N",
                            "anti-bottoming bag: stretch factor under its pressure difference")}
    if passage:
        inner["area"] = prm(key("passage_area_m2"), 0.0, "m^2", "orifice between the two chambers")
        inner["cd"] = prm(key("passage_discharge_coefficient"), 0.6, "-", "its discharge coefficient")
    return inner


def add_airbag(dae: DAE, prm: BagParameters, compression, compression_rate, *,
               name: str = "bag", area_fraction=1.0, vent_cutoff_Pa=None,
               contact=None) -> AirbagTerms:
    """Add one bag compressed by ``compression`` (m) at rate ``compression_rate``.

    Variables, outputs and events are named ``{name}.*``.  ``area_fraction``
    multiplies X^2 (the paper's sub-bags: n springs per bag each carry area and
    volume / n at equal pressure).  ``vent_cutoff_Pa`` (crash model): venting
    stops smoothly once the bag is at ambient pressure, q' = k (1 + tanh(g /
    cutoff)) / 2, instead of the paper's run ending there (Fig 3).  ``contact``:
    positive while the bag touches the ground (default: the compression), the clock
    of a timed vent.
    """
    X, Y, p0, S, gamma, p_atm = (prm.X * ca.sqrt(area_fraction), prm.Y, prm.p0_gauge,
                                 prm.stretch, prm.gamma, prm.p_atm)
    prefix, area_model = name, prm.structure.area_model
    s, ds = compression, compression_rate
    V_r = ellipsoid.rigid_volume(X, Y, s)
    V_r0 = ellipsoid.rigid_volume(X, Y, 0)
    A = ellipsoid.contact_area(X, Y, s, area_model)
    A_exact = ellipsoid.contact_area(X, Y, s, "exact")   # = -dV_r/ds
    P0 = p_atm + p0
    inner = None if prm.inner is None else _InnerGeometry(prm, area_fraction, s)
    V0 = V_r0 * (1 + S * p0) if inner is None else V_r0 * (1 + S * p0) - inner.V0

    # unknowns made dimensionless by the initial state so that one absolute
    # tolerance means the same for a 60 l passenger bag and a 750 l helicopter bag
    E0 = P0 * V0                                       # J, energy scale of the bag
    V, P = _add_envelope(dae, prefix, prm, inner, V_r, V_r0, S, V0, P0, E0)
    g = P - p_atm

    vent_energy = _add_gas(dae, prefix, prm, V, P, V0, P0, area_fraction, E0,
                           g, vent_cutoff_Pa, s if contact is None else contact, inner, V_r0)

    stretch_work = _stretch_work(dae, prefix, S, g, p0, V_r, V_r0, A_exact, ds, E0)
    force, slack_power = _force(g, A, A_exact, ds, inner)
    if inner is not None:
        inner.add_energy(dae, f"{prefix}.anti_bottoming", ds, E0)
    w_slack = E0 * dae.integral(f"{prefix}.slack_work_ratio", slack_power / E0, unit="J/(P0 V0)")
    dae.output(f"{prefix}.force_N", force)
    dae.output(f"{prefix}.pressure_gauge_Pa", g)
    dae.output(f"{prefix}.volume_m3", V)
    dae.output(f"{prefix}.contact_area_m2", A)
    dae.output(f"{prefix}.compression_rate_mps", ds)
    dae.energy(f"{prefix}.gas_internal_energy_J", P * V / (gamma - 1))
    dae.energy(f"{prefix}.atmosphere_work_J", p_atm * (V - V0))
    dae.energy(f"{prefix}.stretch_work_J", stretch_work)
    dae.energy(f"{prefix}.vented_energy_J", vent_energy)
    dae.energy(f"{prefix}.slack_work_J", w_slack)

    _add_fig3_events(dae, prefix, V / V0, None if prm.inflator is not None else g,
                     (2 * Y * BOTTOMED_AT - s) / Y)
    return AirbagTerms(force=force, pressure=P, volume=V, area=A)


def _add_envelope(dae, prefix, prm: BagParameters, inner, V_r, V_r0, S, V0, P0, E0):
    """The gas volume V and pressure P (unknowns over V0, P0) and the fabric's law: taut
    (eq 14), holding an inner bag too, or for an inflating bag taut or slack at ambient
    pressure (components/inflator.py)."""
    p_atm, inflating = prm.p_atm, prm.inflator is not None     # inflating: folded at first
    V = V0 * dae.algebraic(f"{prefix}.volume_ratio",
                           prm.inflator["packed"] * V_r0 / V0 if inflating else 1.0, unit="V/V0")
    P = P0 * dae.algebraic(f"{prefix}.pressure_ratio", p_atm / P0 if inflating else 1.0, unit="P/P0")
    g = P - p_atm
    if inflating:
        dae.constraint(f"{prefix}.stretch", inflation.unfolding_residual(V_r * (1 + S * g), V, g, V0, P0))
        dae.output(f"{prefix}.fill_fraction", V / (V_r * (1 + S * g)))
    elif inner is None:
        dae.constraint(f"{prefix}.stretch", (V - V_r * (1 + S * g)) / V0)        # eq 14
    else:   # the envelope holds both chambers: V + V_i
        inner.add(dae, f"{prefix}.anti_bottoming", P, E0)
        dae.constraint(f"{prefix}.stretch", (V + inner.V - V_r * (1 + S * g)) / V0)
    return V, P


def _stretch_work(dae, prefix, S, g, g0, V_r, V_r0, A_exact, ds, E0):
    """The fabric's stretch work int g d(V - V_r) under the pressure difference g (g0 at
    t = 0) for V = V_r (1 + S g): S/2 (V_r g^2 - V_r0 g0^2) + int S/2 g^2 dV_r, with
    dV_r = -A ds (the integral a state ``{prefix}.stretch_path_work_ratio``)."""
    w_path = E0 * dae.integral(f"{prefix}.stretch_path_work_ratio",
                               -S / 2 * g**2 * A_exact * ds / E0, unit="J/(P0 V0)")
    return S / 2 * (V_r * g**2 - V_r0 * g0**2) + w_path


def _force(g, A, A_exact, ds, inner):
    """(force on the plate, the no-pull clamp's power).  The bag never pulls: below
    ambient pressure the clamp discards the work g A ds the gas still exchanges (zero
    whenever the bag is pressurised).  An inner bag's footprint A_i carries its own
    pressure (docs/theory.md)."""
    if inner is None:
        return ca.fmax(g, 0) * A, -ca.fmin(g, 0) * A_exact * ds
    return (ca.fmax(g, 0) * (A - inner.A) + ca.fmax(inner.g, 0) * inner.A,
            -(ca.fmin(g, 0) * (A_exact - inner.A_exact) + ca.fmin(inner.g, 0) * inner.A_exact) * ds)


class _InnerGeometry:
    """The anti-bottoming bag: an ellipsoid (X_i <= X, Y_i < Y) centred in the main bag.
    The plate reaches it once the main bag's half-height y = Y - s/2 is down to Y_i, and
    then flattens it to the same half-height: s_i = max(s - 2 (Y - Y_i), 0).  Its fabric
    stretches under P_i - P (the main chamber's gas surrounds it), eq 14:
        0 = V_i - V_ri(s_i) (1 + S_i (P_i - P))
    and its gas is sealed (isentropic, eq 13) or exchanges gas with the main chamber
    through a passage orifice (components/chamber.py)."""

    def __init__(self, prm: BagParameters, area_fraction, s):
        p = prm.inner
        self.X, self.Y, self.S = p["X"] * ca.sqrt(area_fraction), p["Y"], p["stretch"]
        self.gamma, self.p_atm, self.prm = prm.gamma, prm.p_atm, prm
        self.s = ca.fmax(s - 2 * (prm.Y - self.Y), 0)
        self.P0 = prm.p_atm + p["p0_gauge"]
        self.d0 = p["p0_gauge"] - prm.p0_gauge            # initial pressure difference
        self.V_r0 = ellipsoid.rigid_volume(self.X, self.Y, 0)
        self.V_r = ellipsoid.rigid_volume(self.X, self.Y, self.s)
        self.V0 = self.V_r0 * (1 + self.S * self.d0)
        self.A = ellipsoid.contact_area(self.X, self.Y, self.s, prm.structure.area_model)
        self.A_exact = ellipsoid.contact_area(self.X, self.Y, self.s, "exact")
        self.chamber = None

    def add(self, dae: DAE, prefix: str, P_main, E0):
        """Its unknowns, stretch law and (sealed) gas law."""
        self.V = self.V0 * dae.algebraic(f"{prefix}.volume_ratio", 1.0, unit="V_i/V_i0")
        self.P = self.P0 * dae.algebraic(f"{prefix}.pressure_ratio", 1.0, unit="P_i/P_i0")
        self.g, self.d = self.P - self.p_atm, self.P - P_main
        dae.constraint(f"{prefix}.stretch", (self.V - self.V_r * (1 + self.S * self.d)) / self.V0)
        if self.prm.structure.passage:
            v = self.prm.vent
            m0 = self.P0 * self.V0 / (v["R"] * v["T0"])
            self.chamber = chamber.add_chamber(dae, prefix, self.P, self.V, self.P0, self.V0, m0,
                                               self.gamma, inflow=True)
        else:
            dae.constraint(f"{prefix}.gas", chamber.gas_law_residual(self.P, self.V, self.P0, self.V0,
                                                                     self.gamma))
        dae.output(f"{prefix}.pressure_gauge_Pa", self.g)
        dae.output(f"{prefix}.volume_m3", self.V)
        dae.output(f"{prefix}.contact_area_m2", self.A)
        dae.output(f"{prefix}.force_N", ca.fmax(self.g, 0) * self.A)

    def add_energy(self, dae: DAE, prefix: str, ds, E0):
        """Its gas energy, the atmosphere's share of its volume and its fabric's stretch
        work int (P_i - P) d(V_i - V_ri) (as the main bag's, with d for g)."""
        work = _stretch_work(dae, prefix, self.S, self.d, self.d0, self.V_r, self.V_r0, self.A_exact, ds, E0)
        dae.energy(f"{prefix}.gas_internal_energy_J", self.P * self.V / (self.gamma - 1))
        dae.energy(f"{prefix}.atmosphere_work_J", self.p_atm * (self.V - self.V0))
        dae.energy(f"{prefix}.stretch_work_J", work)


def _add_fig3_events(dae, prefix, volume_ratio, gauge, clearance):
    """Fig 3's termination criteria, each positive while the bag model is valid.  An
    inflating bag (``gauge`` None) has no below-ambient criterion: its fabric goes slack
    at ambient pressure instead (components/inflator.py), a gauge of 1e-3 Pa or less
    whose sign is the integration's noise."""
    dae.event(f"{prefix}.volume_exhausted", volume_ratio, "bag volume <= 0 (Fig 3)")
    if gauge is not None:
        dae.event(f"{prefix}.pressure_below_ambient", gauge / 1e3,
                  "bag pressure below atmospheric (Fig 3)")
    dae.event(f"{prefix}.bottomed_out", clearance,
              f"bag crushed to {1 - BOTTOMED_AT:.0%} of its height 2Y (Fig 3: s > 2Y)")


def _add_gas(dae, prefix, prm: BagParameters, V, P, V0, P0, area_fraction, E0, g,
             vent_cutoff_Pa, contact, inner=None, V_r0=None):
    """Gas law with venting; returns the vented-energy expression (J)."""
    gamma, p_atm = prm.gamma, prm.p_atm
    if prm.vent_model == "constant_rate":
        k = prm.vent["k"]
        if vent_cutoff_Pa is not None:
            k = k * (1 + ca.tanh(g / vent_cutoff_Pa)) / 2
        q_ratio = dae.state(f"{prefix}.vent_decrement_ratio", 0.0, unit="q/P0")
        q = P0 * q_ratio
        dae.derivative(q_ratio, k / P0)                                       # eq 15
        dae.constraint(f"{prefix}.gas", (P - P0 * (V0 / V) ** gamma + q) / P0)  # eq 16
        dae.output(f"{prefix}.vent_decrement_Pa", q)
        int_kV = E0 * dae.integral(f"{prefix}.vent_kV_integral_ratio", k * V / E0,
                                   unit="J/(P0 V0)")
        return gamma * q * V / (gamma - 1) - int_kV

    # orifice + porosity: mass fraction mu = m / m0
    v = prm.vent
    m0 = P0 * V0 / (v["R"] * v["T0"])
    passage = inner is not None and inner.chamber is not None
    inflating = prm.inflator is not None
    start = (inflation.packed_state(p_atm, prm.inflator["packed"] * V_r0, P0, V0, gamma)
             if inflating else (1.0, 1.0))
    gas = chamber.add_chamber(dae, prefix, P, V, P0, V0, m0, gamma, inflow=passage or inflating,
                              start=start)
    rho = gas.density
    open_fraction = _add_vent_opening(dae, prefix, v, g, contact)
    area = v["area"] if v["valve"] is None else venting.monotone_table(g, *v["valve"])
    dae.output(f"{prefix}.vent_area_m2", area * open_fraction)
    mdot = (venting.orifice_mass_flow(P, rho, p_atm, area * area_fraction * open_fraction,
                                      v["cd"], gamma, v["dp_reg"])
            + venting.porosity_mass_flow(P, rho, p_atm, v["leak"] * area_fraction))
    if passage:
        _add_passage(dae, f"{prefix}.anti_bottoming", prm, gas, inner.chamber, mdot, area_fraction)
    elif inflating:
        inflows, back = inflation.add_inflator(dae, f"{prefix}.inflator", prm.structure.inflator,
                                               prm.inflator, gas, v["R"], v["dp_reg"], E0)
        chamber.set_flows(dae, gas, mdot + back, inflows)
        dae.output(f"{prefix}.gas_mass_kg", gas.mass_fraction * m0)
        dae.output(f"{prefix}.gas_temperature_K", P / (gas.density * v["R"]))
    else:
        chamber.set_flows(dae, gas, mdot)
    dae.output(f"{prefix}.vent_mass_flow_kg_per_s", mdot)
    return E0 * dae.integral(f"{prefix}.vented_enthalpy_ratio", mdot * gas.enthalpy / E0,
                             unit="J/(P0 V0)")


def _add_passage(dae, prefix, prm: BagParameters, main, inner, vented, area_fraction):
    """Gas both ways through the orifice between the main chamber and the inner bag
    (OpenRadioss' communicating volumes); each chamber receives the other's enthalpy."""
    out_of_inner, into_inner = venting.passage_mass_flows(
        inner.pressure, inner.density, main.pressure, main.density,
        prm.inner["area"] * area_fraction, prm.inner["cd"], prm.gamma, prm.vent["dp_reg"])
    chamber.set_flows(dae, main, vented + into_inner, [(out_of_inner, inner.enthalpy)])
    chamber.set_flows(dae, inner, out_of_inner, [(into_inner, main.enthalpy)])
    dae.output(f"{prefix}.passage_mass_flow_kg_per_s", out_of_inner - into_inner)


def _add_vent_opening(dae, prefix, v, g, contact):
    """The orifice's open fraction phi (components/vent.py: a latch state) and the
    recorded event ``{prefix}.vent_opening``; phi = 1 throughout for a vent with
    neither a burst membrane nor a timer."""
    clock = dae.integral(f"{prefix}.contact_time_s", ca.if_else(contact > 0, 1, 0), unit="s")
    phi = dae.state(f"{prefix}.vent_open_fraction",
                    ca.if_else(venting.starts_open(v["burst"], v["t_open"]), 1, 0), unit="-")
    dae.derivative(phi, venting.opening_rate(phi, g, v["burst"], clock, v["t_open"], v["tau"]))
    dae.output(f"{prefix}.vent_open_fraction", phi)
    dae.event(f"{prefix}.vent_opening", venting.opening_margin(g, v["burst"], clock, v["t_open"]),
              "the vent starts to open (burst pressure reached or timer run out)", terminal=False)
    return phi

"""The EH101 crash case as one DAE (docs/theory.md, crash model): structure, belly,
airbags, undercarriage, seats, occupants and the energy audit, in that order."""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from crashdae.cases.eh101.schema import GEAR_LISTS, GEAR_SCALES, OCCUPANTS
from crashdae.components.airbag import add_airbag, declare_bag_parameters
from crashdae.components.crush import crush_force, smooth_ramp, smooth_ramp_slope
from crashdae.components.frame import Frame
from crashdae.components.gear import GEAR_KEYS, add_gear
from crashdae.components.seat import add_stroking_seat
from crashdae.components.spine import add_spine
from crashdae.core.dae import DAE, Model

G0 = 9.80665
#: built models by structure: parameter values never enter the key
_MODELS: dict[tuple, Model] = {}


def crash_model(case: CrashCase) -> Model:
    """The case's DAE, built once per structure (the case's values are defaults)."""
    key = case.structure_key()
    if key not in _MODELS:
        _MODELS[key] = _assemble(case)
    return _MODELS[key]


def _assemble(case: CrashCase) -> Model:
    """The whole aircraft as one DAE (see docs/theory.md, crash model)."""
    a = case.aircraft
    vals = case.values()
    dae = DAE(f"eh101[gear {case.scenario['scenario.gear']}, airbags {case.design}/{case.airbag_model}, "
              f"seats {case.seats}]")
    declared: dict[str, ca.SX] = {}

    def P(key, unit="", doc=""):
        """The parameter named like its file key, declared on first use."""
        if key not in declared:
            declared[key] = dae.parameter(key, vals[key], unit, doc)
        return declared[key]

    Plist = lambda key: [P(f"{key}[{i}]") for i in range(len(a[key]))]

    g = P("aircraft.gravity_mps2", "m/s^2")
    p_atm = P("aircraft.p_atm_Pa", "Pa")
    u0 = P("scenario.velocity_mps", "m/s", "vertical impact velocity (downward)")
    # the belly's crushable depth: the panel and its crush curves' deflections
    depth_scale = P("calibration.belly_crush_depth_scale")
    panel = depth_scale * P("aircraft.panel_thickness_m", "m")
    clearance = P("aircraft.ground_clearance_m", "m")
    eps = P("regularisation.contact_m", "m")
    tau_p = P("regularisation.plastic_time_s", "s")
    tau_f = P("regularisation.failure_time_s", "s")
    zeta = P("calibration.structural_damping_ratio", "-")
    r_gyr = P("aircraft.pitch_inertia_radius_m", "m")

    bags = case.airbag_model != "none"
    bag_prm = None
    if bags:
        bag_prm = declare_bag_parameters(dae, "airbag.bag", case.airbag.vent_model, p_atm)
        bag_height = 2 * bag_prm.Y
    # first contact at t = 0: gear, bags or belly, whichever reaches lowest
    reach = panel
    if case.gear_down:
        reach = ca.fmax(reach, panel + clearance)
    if bags:
        reach = ca.fmax(reach, panel + bag_height)
    H0 = reach                          # height of the underside mass-point plane at t = 0

    frame = Frame(dae)
    names = case.node_names()
    gear_names = case.gear_names()
    # retracted legs stay aboard: their axle mass is carried by the attachment nodes
    carried = {n: 0 for n in names}
    if not case.gear_down:
        for gname in gear_names:
            attach = a[f"gear.{gname}.nodes"]
            for n in attach:
                carried[n] = carried[n] + P(f"gear.{gname}.axle_mass_kg") / len(attach)
    # a stroking seat takes its bucket and occupant off the node (the seat frame stays)
    stroking = {a[f"aircraft.{r}_node"]: P(f"seats.{r}.stroking_mass_kg", "kg")
                for r in OCCUPANTS} if case.seats == "stroking" else {}
    z0 = {}
    for n in names:
        pos = [P(f"nodes.{n}.{c}_m", "m") for c in "xyz"]
        m = P(f"nodes.{n}.mass_kg", "kg") + carried[n] - stroking.get(n, 0)
        frame.add_node(n, pos, m, m * r_gyr**2, -u0)
        z0[n] = H0 + pos[2]

    # beams
    seat_scale = P("calibration.pilot_seat_stiffness_scale")
    mount_scale = P("calibration.engine_mount_stiffness_scale")
    section_scale = {"seat_pilot": seat_scale, "engine_mount": mount_scale,
                     "seat_passenger": P("calibration.passenger_seat_stiffness_scale")}
    sec_prm = {}
    for a_node, b_node, sec in a["structure.beams"]:
        if sec not in sec_prm:
            s = section_scale.get(sec, 1)
            limit = P(f"sections.{sec}.load_limit_N", "N") if a[f"sections.{sec}.load_limit_N"] > 0 else None
            sec_prm[sec] = (s * P(f"sections.{sec}.EA_N", "N"), s * P(f"sections.{sec}.EI_Nm2", "N m^2"),
                            s * P(f"sections.{sec}.GJ_Nm2", "N m^2"), limit)
        EA, EI, GJ, limit = sec_prm[sec]
        frame.add_beam(a_node, b_node, EA, EI, GJ, zeta, load_limit=limit,
                       plastic_time_s=tau_p if limit is not None else None,
                       name=f"beam[{a_node}-{b_node}]")

    # belly-panel crush springs under the underside points
    belly_scale = P("calibration.belly_force_scale")
    bottoming_scale = P("calibration.belly_bottoming_force_scale")
    belly_prm = {}
    belly_power = 0
    for n in names:
        curve = a[f"nodes.{n}.belly"]
        if not curve:
            continue
        if curve not in belly_prm:
            scale = belly_scale * P(f"calibration.belly_force_scale_{curve}")
            forces = [scale * f for f in Plist(f"belly.{curve}.force_N")]
            forces[-1] = bottoming_scale * forces[-1]
            belly_prm[curve] = ([depth_scale * d for d in Plist(f"belly.{curve}.deflection_m")],
                                forces, scale * P(f"belly.{curve}.unloading_N_per_m", "N/m"))
        xs, fs, k_u = belly_prm[curve]
        node = frame.nodes[n]
        force, power = crush_force(dae, f"belly[{n}]", panel - (z0[n] + node.w), node.dw * -1,
                                   xs, fs, contact_eps=eps, unloading_slope=k_u,
                                   plastic_time_s=tau_p)
        frame.apply(n, fz=force)
        dae.output(f"belly[{n}].force_N", force)
        belly_power = belly_power + power

    # airbags at the spring points (paper Table 1, Fig 8)
    bag_power, bag_forces, bag_gauge = 0, {}, {}
    if bags:
        S1, S3 = None, None
        for n in names:
            n_springs = int(a[f"nodes.{n}.springs_per_bag"])
            if n_springs == 0:
                continue
            node = frame.nodes[n]
            compression = panel + bag_height - (z0[n] + node.w)
            if case.airbag_model == "gas":
                s_c = smooth_ramp(compression, eps)
                slope = smooth_ramp_slope(compression, eps)
                terms = add_airbag(dae, bag_prm, s_c, -node.dw * slope, name=f"bag[{n}]",
                                   area_model=case.airbag.area_model,
                                   area_fraction=1.0 / n_springs,
                                   vent_cutoff_Pa=P("regularisation.vent_cutoff_Pa", "Pa"))
                force = terms.force * slope
                bag_gauge[n] = terms.pressure - p_atm
            else:
                if S1 is None:
                    S1, S3 = P("airbag.krash_spring.S1_m", "m"), P("airbag.krash_spring.S3_m", "m")
                j = n_springs - 1
                F1 = P(f"airbag.krash_spring.F1_N[{j}]", "N")
                F2 = P(f"airbag.krash_spring.F2_N[{j}]", "N")
                Kx = P(f"airbag.krash_spring.Kx_N_per_m[{j}]", "N/m")
                force, _ = crush_force(dae, f"bag[{n}]", compression, -node.dw, [S1, S3], [F1, F2],
                                       contact_eps=eps, end_slope=Kx)
            frame.apply(n, fz=force)
            bag_forces[n] = force
            dae.output(f"airbag_load[{n}]_N", force)
            bag_power = bag_power + force * (-node.dw)
    dae.output("cabin_airbag_force_N", sum(bag_forces.get(n, 0) for n in a["aircraft.cabin_centre_bag"]))
    cabin = [bag_gauge[n] for n in a["aircraft.cabin_centre_bag"] if n in bag_gauge]
    if cabin:     # gas bags: the mean gauge pressure of the cabin bag's parts
        dae.output("cabin_airbag_pressure_gauge_Pa", sum(cabin) / len(cabin))

    # undercarriage
    gear_power, gear_ke, gear_pe, oleo_total = 0, 0, 0, 0
    if case.gear_down:
        gear_scale = {key: P(f"calibration.{name}") for key, name in GEAR_SCALES.items()}
        for gname in gear_names:
            attach = a[f"gear.{gname}.nodes"]
            prm = {k: (Plist(f"gear.{gname}.{k}") if k in GEAR_LISTS
                       else gear_scale.get(k, 1) * P(f"gear.{gname}.{k}"))
                   for k in GEAR_KEYS}
            w_att = sum(frame.nodes[n].w for n in attach) / len(attach)
            dw_att = sum(frame.nodes[n].dw for n in attach) / len(attach)
            z_att0 = sum(z0[n] for n in attach) / len(attach)
            leg = add_gear(dae, f"gear.{gname}", prm, z_att0, w_att, dw_att, panel + clearance,
                           g, p_atm, -u0, eps, tau_f)
            for n in attach:
                frame.apply(n, fz=leg.oleo_force / len(attach))
            gear_power = gear_power + leg.absorbed_power
            gear_ke, gear_pe = gear_ke + leg.kinetic_energy, gear_pe + leg.potential_energy
            oleo_total = oleo_total + leg.oleo_force
    dae.output("oleo_force_total_N", oleo_total)

    seats = {r: _stroking_seat(dae, frame, r, a[f"aircraft.{r}_node"], P, Plist, g, tau_p)
             for r in OCCUPANTS} if case.seats == "stroking" else {}

    # rotor lift: lift_fraction x weight at the lift node (paper: 1 g)
    total_mass = sum(frame.nodes[n].mass for n in names) + sum(stroking.values())
    if case.gear_down:
        total_mass = total_mass + sum(P(f"gear.{gn}.axle_mass_kg") for gn in gear_names)
    lift = P("aircraft.lift_fraction") * total_mass * g
    lift_node = frame.nodes[a["aircraft.lift_node"]]
    frame.apply(lift_node.name, fz=lift)
    accel_z = frame.close(g)

    # occupants and engine: vertical acceleration, paper's sign (impact pulse negative)
    for role, key in (("pilot", "pilot_node"), ("passenger", "passenger_node"), ("engine", "engine_node")):
        dae.output(f"{role}_accel_g", -accel_z[a[f"aircraft.{key}"]] / G0)
    upper_body = P("occupants.mass_kg", "kg") * P("occupants.upper_body_fraction")
    for role in OCCUPANTS:
        node = a[f"aircraft.{role}_node"]
        if role in seats:
            seat_accel = seats[role].close(accel_z[node])
        else:           # a rigid seat: its pan moves with the node (the paper's seats)
            seat_accel = accel_z[node]
        dae.output(f"{role}_seat_accel_g", -seat_accel / G0)
        add_spine(dae, role, seat_accel, upper_body)

    # energy audit terms
    ke = sum(nd.mass * (nd.du**2 + nd.dw**2) / 2 + nd.inertia * nd.dtheta**2 / 2
             for nd in frame.nodes.values()) + gear_ke
    momentum = sum(nd.mass * nd.dw for nd in frame.nodes.values())
    if case.gear_down:
        momentum = momentum + sum(P(f"gear.{gn}.axle_mass_kg") * dae.symbol(f"gear.{gn}.axle_velocity_mps")
                                  for gn in gear_names)
    ke = ke + sum(seat.kinetic_energy for seat in seats.values())
    momentum = momentum + sum(seat.momentum for seat in seats.values())
    dae.energy("kinetic_energy_J", ke)
    dae.energy("gravity_potential_J", sum(nd.mass * g * nd.w for nd in frame.nodes.values()) + gear_pe
               + sum(seat.potential_energy for seat in seats.values()))
    dae.energy("lift_potential_J", -lift * lift_node.w)
    dae.energy("beam_elastic_J", sum(frame.strain_energy))
    dae.energy("beam_damping_dissipated_J",
               dae.integral("beam_damping_work", sum(frame.damping_power), scale=1e3, unit="J"))
    if frame.plastic_power:
        dae.energy("beam_plastic_dissipated_J",
                   dae.integral("beam_plastic_work", sum(frame.plastic_power), scale=1e3, unit="J"))
    dae.energy("belly_absorbed_J", dae.integral("belly_work", belly_power, scale=1e3, unit="J"))
    if case.gear_down:
        dae.energy("gear_absorbed_J", dae.integral("gear_work", gear_power, scale=1e3, unit="J"))
    if case.airbag_model == "spring":
        dae.energy("airbag_spring_absorbed_J", dae.integral("airbag_spring_work", bag_power,
                                                            scale=1e3, unit="J"))
    if seats:
        dae.energy("seat_absorbed_J", dae.integral("seat_work", sum(
            seat.absorber.absorbed_power for seat in seats.values()), scale=1e3, unit="J"))
    dae.output("vertical_momentum_Ns", momentum)
    # rebound: the aircraft's vertical momentum reverses (it starts moving up)
    dae.event("rebound", -momentum / (total_mass * u0),
              "vertical momentum reverses: the aircraft rebounds (paper: later results ignored)",
              terminal=False)
    return dae.build()



@dataclass
class _BucketOnSeat:
    """A stroking seat's bucket with its occupant, riding on the seat frame's node."""

    mass: ca.SX
    stroke: ca.SX            # the absorber's deflection (m, bucket down the frame)
    rate: ca.SX
    absorber: object         # model/seat.Seat
    node: object             # the frame's Node
    gravity: ca.SX
    dae: DAE

    @property
    def velocity(self):      # the bucket's vertical velocity (up)
        return self.node.dw - self.rate

    @property
    def kinetic_energy(self):
        return self.mass * self.velocity ** 2 / 2

    @property
    def potential_energy(self):
        return self.mass * self.gravity * (self.node.w - self.stroke)

    @property
    def momentum(self):
        return self.mass * self.velocity

    def close(self, node_accel):
        """The stroke's equation once the node's acceleration is known; returns the
        bucket's acceleration relative to its 1 g rest (up, the DRI's input):
        m (a_node - stroke'') = F - m g."""
        relative = self.absorber.force / self.mass - self.gravity
        self.dae.derivative(self.stroke, self.rate)
        self.dae.derivative(self.rate, node_accel - relative)
        return relative


def _stroking_seat(dae, frame, role, node_name, P, Plist, g, tau_p) -> _BucketOnSeat:
    """The seat of ``role`` (docs/models/occupants.md): the absorber between the seat
    frame (``node_name``) and the bucket; at t = 0 it carries the bucket's weight on
    its first, elastic segment, so the aircraft starts at rest in its 1 g state.
    The bucket moves vertically on its rails: its horizontal inertia and pitch are
    not modelled."""
    pre = f"seats.{role}."
    mass = P(pre + "stroking_mass_kg", "kg")
    xs, fs = Plist(pre + "stroke_m"), Plist(pre + "force_N")
    stroke = dae.state(f"{role}_seat.stroke_m", mass * g * xs[0] / fs[0], scale=0.01, unit="m")
    rate = dae.state(f"{role}_seat.stroke_rate_mps", 0.0, scale=1.0, unit="m/s")
    absorber = add_stroking_seat(dae, f"{role}_seat", stroke, rate, stroke_points=xs,
                                 force_points=fs,
                                 bottoming_stiffness=P(pre + "bottoming_N_per_m", "N/m"),
                                 plastic_time_s=tau_p)
    frame.apply(node_name, fz=-absorber.force)

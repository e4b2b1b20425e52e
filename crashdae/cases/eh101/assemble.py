"""The EH101 crash case as one DAE (docs/theory.md, crash model): structure, belly,
airbags, undercarriage, seats, occupants and the energy audit, in that order."""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from crashdae.cases.eh101.schema import GEAR_LISTS, GEAR_SCALES, OCCUPANTS
from crashdae.components.airbag import add_airbag, declare_bag_parameters, flattened
from crashdae.components.crush import crush_force, smooth_ramp, smooth_ramp_slope
from crashdae.components.frame import Frame
from crashdae.components.gear import GEAR_KEYS, add_gear
from crashdae.components.seat import add_stroking_seat
from crashdae.components.spine import add_spine
from crashdae.core.cache import cached_model
from crashdae.core.dae import DAE, Model

G0 = 9.80665
#: built models by structure: parameter values never enter the key
_MODELS: dict[tuple, Model] = {}


def crash_model(case: CrashCase) -> Model:
    """The case's DAE, built once per structure (the case's values are defaults) and
    kept in the on-disk cache for the next process (``core/cache.py``)."""
    key = case.structure_key()
    if key not in _MODELS:
        _MODELS[key] = cached_model("eh101", key, lambda: _assemble(case))
    return _MODELS[key]


def _assemble(case: CrashCase) -> Model:
    """The whole aircraft as one DAE (see docs/theory.md, crash model). The steps
    run in this order because the order of declaration is the order of the
    model's parameters, states and outputs."""
    ac = _Aircraft(case)
    ac.place_nodes()
    ac.add_beams()
    ac.add_belly()
    ac.add_airbags()
    ac.add_gear()
    ac.add_seats()
    accel_z = ac.close_with_lift()
    ac.add_occupants(accel_z)
    ac.add_energy_audit()
    return ac.dae.build()


@dataclass
class _Power:
    """The power each absorber takes from the structure, integrated for the audit."""
    belly: object = 0
    bags: object = 0
    gear: object = 0
    gear_kinetic: object = 0
    gear_potential: object = 0


class _Aircraft:
    """One pass over the case's keys: each step adds a part of the aircraft to the DAE,
    declaring a parameter (named like its file key) on first use."""

    def __init__(self, case: CrashCase):
        self.case, self.a, self._vals = case, case.aircraft, case.values()
        # named by its structure alone: one model (and compiled library) serves every
        # design, test and value of that structure
        self.dae = DAE(f"eh101[gear {case.scenario['scenario.gear']}, airbags "
                       f"{case.airbag_model}, seats {case.seats}]")
        self._declared: dict[str, ca.SX] = {}
        self.power = _Power()
        self.seats: dict = {}
        self._declare_environment()
        self._declare_first_contact()

    def P(self, key, unit="", doc=""):
        """The parameter named like its file key, declared on first use."""
        if key not in self._declared:
            self._declared[key] = self.dae.parameter(key, self._vals[key], unit, doc)
        return self._declared[key]

    def Plist(self, key):
        return [self.P(f"{key}[{i}]") for i in range(len(self.a[key]))]

    def _declare_environment(self):
        P = self.P
        self.g = P("aircraft.gravity_mps2", "m/s^2")
        self.p_atm = P("aircraft.p_atm_Pa", "Pa")
        self.u0 = P("scenario.velocity_mps", "m/s", "vertical impact velocity (downward)")
        # the belly's crushable depth: the panel and its crush curves' deflections
        self.depth_scale = P("calibration.belly_crush_depth_scale")
        self.panel = self.depth_scale * P("aircraft.panel_thickness_m", "m")
        self.clearance = P("aircraft.ground_clearance_m", "m")
        self.eps = P("regularisation.contact_m", "m")
        self.tau_p = P("regularisation.plastic_time_s", "s")
        self.tau_f = P("regularisation.failure_time_s", "s")
        self.zeta = P("calibration.structural_damping_ratio", "-")
        self.r_gyr = P("aircraft.pitch_inertia_radius_m", "m")

    def _declare_first_contact(self):
        """The bag's parameters, and H0: the underside plane's height at t = 0, where
        the gear, the bags or the belly (whichever reaches lowest) touch."""
        case = self.case
        self.bags = case.airbag_model != "none"
        self.bag_prm, reach = None, self.panel
        if case.gear_down:
            reach = ca.fmax(reach, self.panel + self.clearance)
        if self.bags:     # one parameter set per design ("airbag", "airbag[<group>]")
            self.bag_prm = {prefix: declare_bag_parameters(self.dae, f"{prefix}.bag", design.structure,
                                                           self.p_atm)
                            for prefix, design in case.bag_designs()}
            for prm in self.bag_prm.values():
                reach = ca.fmax(reach, self.panel + 2 * prm.Y)
        self.H0 = reach

    def place_nodes(self):
        """The mass points at rest on the impact velocity; retracted legs and
        non-stroking buckets are carried by their nodes."""
        P, a, case = self.P, self.a, self.case
        self.frame = Frame(self.dae)
        self.names, self.gear_names = case.node_names(), case.gear_names()
        carried = {n: 0 for n in self.names}
        if not case.gear_down:
            for gname in self.gear_names:
                attach = a[f"gear.{gname}.nodes"]
                for n in attach:
                    carried[n] = carried[n] + P(f"gear.{gname}.axle_mass_kg") / len(attach)
        # a stroking seat takes its bucket and occupant off the node (the seat frame stays)
        self.stroking = {a[f"aircraft.{r}_node"]: P(f"seats.{r}.stroking_mass_kg", "kg")
                         for r in OCCUPANTS} if case.seats == "stroking" else {}
        self.z0 = {}
        for n in self.names:
            pos = [P(f"nodes.{n}.{c}_m", "m") for c in "xyz"]
            m = P(f"nodes.{n}.mass_kg", "kg") + carried[n] - self.stroking.get(n, 0)
            self.frame.add_node(n, pos, m, m * self.r_gyr**2, -self.u0)
            self.z0[n] = self.H0 + pos[2]

    def add_beams(self):
        """The structure's beams, the calibrated seat and mount sections scaled."""
        P, a = self.P, self.a
        seat_scale = P("calibration.pilot_seat_stiffness_scale")
        mount_scale = P("calibration.engine_mount_stiffness_scale")
        section_scale = {"seat_pilot": seat_scale, "engine_mount": mount_scale,
                         "seat_passenger": P("calibration.passenger_seat_stiffness_scale")}
        sections = {}
        for a_node, b_node, sec in a["structure.beams"]:
            if sec not in sections:
                s = section_scale.get(sec, 1)
                limit = (P(f"sections.{sec}.load_limit_N", "N")
                         if a[f"sections.{sec}.load_limit_N"] > 0 else None)
                sections[sec] = (s * P(f"sections.{sec}.EA_N", "N"),
                                 s * P(f"sections.{sec}.EI_Nm2", "N m^2"),
                                 s * P(f"sections.{sec}.GJ_Nm2", "N m^2"), limit)
            EA, EI, GJ, limit = sections[sec]
            self.frame.add_beam(a_node, b_node, EA, EI, GJ, self.zeta, load_limit=limit,
                                plastic_time_s=self.tau_p if limit is not None else None,
                                name=f"beam[{a_node}-{b_node}]")

    def add_belly(self):
        """Belly-panel crush springs under the underside points."""
        P, Plist = self.P, self.Plist
        belly_scale = P("calibration.belly_force_scale")
        bottoming_scale = P("calibration.belly_bottoming_force_scale")
        curves = {}
        for n in self.names:
            curve = self.a[f"nodes.{n}.belly"]
            if not curve:
                continue
            if curve not in curves:
                scale = belly_scale * P(f"calibration.belly_force_scale_{curve}")
                forces = [scale * f for f in Plist(f"belly.{curve}.force_N")]
                forces[-1] = bottoming_scale * forces[-1]
                curves[curve] = ([self.depth_scale * d for d in Plist(f"belly.{curve}.deflection_m")],
                                 forces, scale * P(f"belly.{curve}.unloading_N_per_m", "N/m"))
            xs, fs, k_u = curves[curve]
            node = self.frame.nodes[n]
            force, power = crush_force(self.dae, f"belly[{n}]", self.panel - (self.z0[n] + node.w),
                                       node.dw * -1, xs, fs, contact_eps=self.eps,
                                       unloading_slope=k_u, plastic_time_s=self.tau_p)
            self.frame.apply(n, fz=force)
            self.dae.output(f"belly[{n}].force_N", force)
            self.power.belly = self.power.belly + power

    def add_airbags(self):
        """Airbags at the spring points (paper Table 1, Fig 8): gas bags or KRASH springs."""
        a, dae = self.a, self.dae
        bag_forces, bag_gauge = {}, {}
        if self.bags:
            for n in self.names:
                n_springs = int(a[f"nodes.{n}.springs_per_bag"])
                if n_springs == 0:
                    continue
                node, prefix = self.frame.nodes[n], self.case.bag_design_of(n)
                compression = self.panel + 2 * self.bag_prm[prefix].Y - (self.z0[n] + node.w)
                if self.case.airbag_model == "gas":
                    force, bag_gauge[n] = self._gas_bag(n, n_springs, node, compression, prefix)
                else:
                    force = self._spring_bag(n, n_springs, node, compression, prefix)
                self.frame.apply(n, fz=force)
                bag_forces[n] = force
                dae.output(f"airbag_load[{n}]_N", force)
                self.power.bags = self.power.bags + force * (-node.dw)
        cabin_parts = a["aircraft.cabin_centre_bag"]
        dae.output("cabin_airbag_force_N", sum(bag_forces.get(n, 0) for n in cabin_parts))
        cabin = [bag_gauge[n] for n in cabin_parts if n in bag_gauge]
        if cabin:     # gas bags: the mean gauge pressure of the cabin bag's parts
            dae.output("cabin_airbag_pressure_gauge_Pa", sum(cabin) / len(cabin))

    def _gas_bag(self, n, n_springs, node, compression, prefix):
        """One AIRBAGSIM bag part (docs/theory.md) of design ``prefix``: its force and
        gauge pressure."""
        prm = self.bag_prm[prefix]
        # how far the airframe has closed on the bag, as a fraction of its height (not
        # levelled off): the optimiser's bottoming clearance (workflows/optimize)
        self.dae.output(f"bag[{n}].crush_fraction", compression / (2 * prm.Y))
        s_c, flat_slope = flattened(smooth_ramp(compression, self.eps), prm.Y)
        slope = smooth_ramp_slope(compression, self.eps) * flat_slope
        terms = add_airbag(self.dae, prm, s_c, -node.dw * slope, name=f"bag[{n}]",
                           area_fraction=1.0 / n_springs,
                           vent_cutoff_Pa=self.P("regularisation.vent_cutoff_Pa", "Pa"),
                           contact=compression)
        return terms.force * slope, terms.pressure - self.p_atm

    def _spring_bag(self, n, n_springs, node, compression, prefix):
        """The KRASH spring that stands for a bag of design ``prefix`` (paper Fig 16):
        its force."""
        P, k = self.P, f"{prefix}.krash_spring"
        S1, S3 = P(f"{k}.S1_m", "m"), P(f"{k}.S3_m", "m")
        j = n_springs - 1
        F1 = P(f"{k}.F1_N[{j}]", "N")
        F2 = P(f"{k}.F2_N[{j}]", "N")
        Kx = P(f"{k}.Kx_N_per_m[{j}]", "N/m")
        force, _ = crush_force(self.dae, f"bag[{n}]", compression, -node.dw, [S1, S3], [F1, F2],
                               contact_eps=self.eps, end_slope=Kx)
        return force

    def add_gear(self):
        """The undercarriage's legs (docs/models/gear.md), when it is down."""
        P, a, frame = self.P, self.a, self.frame
        oleo_total = 0
        if self.case.gear_down:
            gear_scale = {key: P(f"calibration.{name}") for key, name in GEAR_SCALES.items()}
            for gname in self.gear_names:
                attach = a[f"gear.{gname}.nodes"]
                prm = {k: (self.Plist(f"gear.{gname}.{k}") if k in GEAR_LISTS
                           else gear_scale.get(k, 1) * P(f"gear.{gname}.{k}"))
                       for k in GEAR_KEYS}
                w_att = sum(frame.nodes[n].w for n in attach) / len(attach)
                dw_att = sum(frame.nodes[n].dw for n in attach) / len(attach)
                z_att0 = sum(self.z0[n] for n in attach) / len(attach)
                leg = add_gear(self.dae, f"gear.{gname}", prm, z_att0, w_att, dw_att,
                               self.panel + self.clearance, self.g, self.p_atm, -self.u0,
                               self.eps, self.tau_f)
                for n in attach:
                    frame.apply(n, fz=leg.oleo_force / len(attach))
                self.power.gear = self.power.gear + leg.absorbed_power
                self.power.gear_kinetic = self.power.gear_kinetic + leg.kinetic_energy
                self.power.gear_potential = self.power.gear_potential + leg.potential_energy
                oleo_total = oleo_total + leg.oleo_force
        self.dae.output("oleo_force_total_N", oleo_total)

    def add_seats(self):
        """Stroking seats (docs/models/occupants.md) when the case has them."""
        if self.case.seats == "stroking":
            self.seats = {r: _stroking_seat(self.dae, self.frame, r, self.a[f"aircraft.{r}_node"],
                                            self.P, self.Plist, self.g, self.tau_p)
                          for r in OCCUPANTS}

    def close_with_lift(self):
        """Rotor lift (lift_fraction x weight at the lift node; paper: 1 g), then
        Newton's law; returns the nodes' vertical accelerations."""
        P = self.P
        total_mass = sum(self.frame.nodes[n].mass for n in self.names) + sum(self.stroking.values())
        if self.case.gear_down:
            total_mass = total_mass + sum(P(f"gear.{gn}.axle_mass_kg") for gn in self.gear_names)
        self.total_mass = total_mass
        self.lift = P("aircraft.lift_fraction") * total_mass * self.g
        self.lift_node = self.frame.nodes[self.a["aircraft.lift_node"]]
        self.frame.apply(self.lift_node.name, fz=self.lift)
        return self.frame.close(self.g)

    def add_occupants(self, accel_z):
        """Occupant and engine accelerations in the paper's sign (impact pulse
        negative), and each occupant's spine driven by its seat pan."""
        a, dae = self.a, self.dae
        for role, key in (("pilot", "pilot_node"), ("passenger", "passenger_node"),
                          ("engine", "engine_node")):
            dae.output(f"{role}_accel_g", -accel_z[a[f"aircraft.{key}"]] / G0)
        upper_body = self.P("occupants.mass_kg", "kg") * self.P("occupants.upper_body_fraction")
        for role in OCCUPANTS:
            node = a[f"aircraft.{role}_node"]
            if role in self.seats:
                seat_accel = self.seats[role].close(accel_z[node])
            else:           # a rigid seat: its pan moves with the node (the paper's seats)
                seat_accel = accel_z[node]
            dae.output(f"{role}_seat_accel_g", -seat_accel / G0)
            add_spine(dae, role, seat_accel, upper_body)

    def _momentum(self):
        """The aircraft's vertical momentum (N s), buckets and axles included."""
        nodes = self.frame.nodes.values()
        momentum = sum(nd.mass * nd.dw for nd in nodes)
        if self.case.gear_down:
            momentum = momentum + sum(
                self.P(f"gear.{gn}.axle_mass_kg") * self.dae.symbol(f"gear.{gn}.axle_velocity_mps")
                for gn in self.gear_names)
        return momentum + sum(seat.momentum for seat in self.seats.values())

    def add_energy_audit(self):
        """The energy audit's terms (docs/theory.md) and the rebound event."""
        dae, frame, seats, power = self.dae, self.frame, self.seats, self.power
        nodes = frame.nodes.values()
        ke = sum(nd.mass * (nd.du**2 + nd.dw**2) / 2 + nd.inertia * nd.dtheta**2 / 2
                 for nd in nodes) + power.gear_kinetic
        momentum = self._momentum()
        ke = ke + sum(seat.kinetic_energy for seat in seats.values())
        dae.energy("kinetic_energy_J", ke)
        dae.energy("gravity_potential_J", sum(nd.mass * self.g * nd.w for nd in nodes)
                   + power.gear_potential + sum(seat.potential_energy for seat in seats.values()))
        dae.energy("lift_potential_J", -self.lift * self.lift_node.w)
        dae.energy("beam_elastic_J", sum(frame.strain_energy))
        self._absorbed("beam_damping_dissipated_J", "beam_damping_work", sum(frame.damping_power))
        if frame.plastic_power:
            self._absorbed("beam_plastic_dissipated_J", "beam_plastic_work",
                           sum(frame.plastic_power))
        self._absorbed("belly_absorbed_J", "belly_work", power.belly)
        if self.case.gear_down:
            self._absorbed("gear_absorbed_J", "gear_work", power.gear)
        if self.case.airbag_model == "spring":
            self._absorbed("airbag_spring_absorbed_J", "airbag_spring_work", power.bags)
        if seats:
            self._absorbed("seat_absorbed_J", "seat_work",
                           sum(seat.absorber.absorbed_power for seat in seats.values()))
        dae.output("vertical_momentum_Ns", momentum)
        # rebound: the aircraft's vertical momentum reverses (it starts moving up)
        dae.event("rebound", -momentum / (self.total_mass * self.u0),
                  "vertical momentum reverses: the aircraft rebounds (paper: later results ignored)",
                  terminal=False)

    def _absorbed(self, energy_name, work_name, power):
        self.dae.energy(energy_name, self.dae.integral(work_name, power, scale=1e3, unit="J"))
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
    return _BucketOnSeat(mass, stroke, rate, absorber, frame.nodes[node_name], g, dae)

"""KRASH-style lumped masses and beams (paper: 'Kinematic Model of Helicopter').

Each mass point has a 3-D position and three degrees of freedom: longitudinal
displacement u (x), vertical displacement w (z, up) and pitch rotation theta
(about y).  That is the symmetric vertical-impact subset of KRASH's six; roll,
yaw and lateral motion are held at zero, so pitched impacts can follow without
a rewrite (pitch and longitudinal motion are already free).

Beams are linear 3-D Euler-Bernoulli frame elements between two masses, with
axial (EA), bending (EI, same in both planes) and torsional (GJ) stiffness,
written through their strain energy

    U = EA/(2L) (e.du - d_p)^2 + GJ/(2L) (e.dr)^2
      + EI/(2L^3) [12 |dW|^2 + 12 L dW.(phi_a + phi_b) + 4 L^2 (|phi_a|^2 + phi_a.phi_b + |phi_b|^2)]

with e the unit axis, dW = P (u_a - u_b) the transverse part of the relative
displacement (P = I - e e^T), phi = r x e the nodal slopes (r the rotation
vector) and d_p the plastic elongation (load-limited beams only).  Nodal forces
are -dU/dq (CasADi gradient), so the frame is conservative by construction and
its elastic energy is U.  Structural damping is stiffness-proportional per
beam: F_d = -beta dU/dq evaluated at the velocities, beta = 2 zeta / omega_axial
with omega_axial = sqrt((EA/L) / m_eff), m_eff = m_a m_b / (m_a + m_b), i.e.
zeta of critical damping in the beam's axial mode (KRASH's per-cent-of-critical
convention).

Load limit (optional): the axial force N = EA/L (e.du - d_p) is held to
|N| <= N_max by a plastic elongation with d_p' = (N - clip(N)) / (EA/L tau_p)
(Perzyna regularisation, relaxation time tau_p; dissipated work tracked).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca

from crashdae.core.dae import DAE


@dataclass
class Node:
    name: str
    position: ca.SX      # 3-vector, initial position (m)
    mass: ca.SX
    inertia: ca.SX       # pitch inertia (kg m^2)
    u: ca.SX             # x displacement
    w: ca.SX             # z displacement (up)
    theta: ca.SX         # pitch rotation about y
    du: ca.SX
    dw: ca.SX
    dtheta: ca.SX

    @property
    def q(self):
        return ca.vertcat(self.u, self.w, self.theta)

    @property
    def dq(self):
        return ca.vertcat(self.du, self.dw, self.dtheta)


@dataclass
class Frame:
    """Collects nodes, beams and external forces; closes Newton's law."""

    dae: DAE
    nodes: dict[str, Node] = field(default_factory=dict)
    _forces: dict[str, list] = field(default_factory=dict)
    strain_energy: list = field(default_factory=list)
    damping_power: list = field(default_factory=list)
    plastic_power: list = field(default_factory=list)

    def add_node(self, name: str, position, mass, inertia, velocity_z) -> Node:
        d = self.dae
        u = d.state(f"{name}.u_m", 0.0, scale=0.01, unit="m")
        w = d.state(f"{name}.w_m", 0.0, scale=0.01, unit="m")
        th = d.state(f"{name}.theta_rad", 0.0, scale=0.001, unit="rad")
        du = d.state(f"{name}.du_mps", 0.0, scale=0.1, unit="m/s")
        dw = d.state(f"{name}.dw_mps", velocity_z, scale=0.1, unit="m/s")
        dth = d.state(f"{name}.dtheta_radps", 0.0, scale=0.01, unit="rad/s")
        node = Node(name, ca.vertcat(*position), mass, inertia, u, w, th, du, dw, dth)
        self.nodes[name] = node
        self._forces[name] = []
        return node

    def apply(self, node: str, fx=0, fz=0, my=0) -> None:
        """External generalised force (N, N, N m) on a node."""
        self._forces[node].append(ca.vertcat(fx, fz, my))

    def add_beam(self, a: str, b: str, EA, EI, GJ, damping_ratio, load_limit=None,
                 plastic_time_s=None, name: str | None = None):
        """A beam between two nodes; returns its axial force expression (N, tension +)."""
        na, nb = self.nodes[a], self.nodes[b]
        L = ca.norm_2(nb.position - na.position)
        e = (nb.position - na.position) / L
        P = ca.SX.eye(3) - ca.mtimes(e, e.T)

        def kinematics(nq_a, nq_b):
            ua = ca.vertcat(nq_a[0], 0, nq_a[1])
            ub = ca.vertcat(nq_b[0], 0, nq_b[1])
            ra = ca.vertcat(0, nq_a[2], 0)
            rb = ca.vertcat(0, nq_b[2], 0)
            return ua, ub, ra, rb

        def energy(nq_a, nq_b, d_p=0):
            ua, ub, ra, rb = kinematics(nq_a, nq_b)
            elong = ca.dot(e, ub - ua) - d_p
            dW = ca.mtimes(P, ua - ub)
            pa, pb = ca.cross(ra, e), ca.cross(rb, e)
            bend = EI / (2 * L**3) * (12 * ca.dot(dW, dW) + 12 * L * ca.dot(dW, pa + pb)
                                      + 4 * L**2 * (ca.dot(pa, pa) + ca.dot(pa, pb) + ca.dot(pb, pb)))
            torsion = GJ / (2 * L) * ca.dot(e, rb - ra) ** 2
            return EA / (2 * L) * elong**2 + bend + torsion, elong

        k_axial = EA / L
        tag = name or f"beam[{a}-{b}]"
        d_p = 0
        if load_limit is not None:
            d_p = self.dae.state(f"{tag}.plastic_elongation_m", 0.0, scale=1e-3, unit="m")
        U, elong = energy(na.q, nb.q, d_p)
        N = k_axial * elong
        if load_limit is not None:
            N_clipped = ca.fmin(ca.fmax(N, -load_limit), load_limit)
            self.dae.derivative(d_p, (N - N_clipped) / (k_axial * plastic_time_s))
            rate = (N - N_clipped) / (k_axial * plastic_time_s)
            self.plastic_power.append(N * rate)
        q_ab = ca.vertcat(na.q, nb.q)
        grad = ca.gradient(U, q_ab)
        m_eff = na.mass * nb.mass / (na.mass + nb.mass)
        beta = 2 * damping_ratio / ca.sqrt(k_axial / m_eff)
        # damping: the same (quadratic) energy evaluated at the velocities
        Ud, _ = energy(na.dq, nb.dq)
        grad_d = beta * ca.gradient(Ud, ca.vertcat(na.dq, nb.dq))
        self._forces[a].append(-(grad[0:3] + grad_d[0:3]))
        self._forces[b].append(-(grad[3:6] + grad_d[3:6]))
        self.strain_energy.append(U)
        self.damping_power.append(ca.dot(grad_d, ca.vertcat(na.dq, nb.dq)))
        return N

    def close(self, gravity) -> dict:
        """Newton's law for every node (gravity acts on every mass, -z).

        Returns each node's vertical acceleration expression (m/s^2, up)."""
        d = self.dae
        accel = {}
        for node in self.nodes.values():
            f = ca.vertcat(0, -node.mass * gravity, 0)
            for extra in self._forces[node.name]:
                f = f + extra
            d.derivative(node.u, node.du)
            d.derivative(node.w, node.dw)
            d.derivative(node.theta, node.dtheta)
            d.derivative(node.du, f[0] / node.mass)
            d.derivative(node.dw, f[1] / node.mass)
            d.derivative(node.dtheta, f[2] / node.inertia)
            d.output(f"{node.name}.accel_z_mps2", f[1] / node.mass)
            accel[node.name] = f[1] / node.mass
        return accel

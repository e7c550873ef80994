"""The 2-DOF antagonistic VSA arm as an ODE x' = f(t, x, u) (pure, no rclpy).

Physics of the design doc, section 2 (paper section II, eqs. 1-12, extended from the
paper's single shoulder to the whole planar arm):

* links: planar 2-link rigid-body dynamics in the vertical plane,
  M(q) q'' + C(q, q') q' + D q' + G(q) = tau_E + tau_ext + tau_stop + J_c^T F_contact
  (eq. 11 for two joints; q = 0 hangs straight down, the elbow angle is
  relative to the upper arm; G is model.gravity_torques);
* payload: point masses [kg] at the upper-arm tip (the elbow, upper_arm.length
  from the shoulder) and at the forearm tip (forearm.length from the elbow).
  They enter M(q), C(q, q') and G(q) through the lumped constants
  (lumped_constants), so inertia and gravity change together, as when the
  impact experiment (paper section IV.B) releases a real weight;
* motors: J theta_i'' + D_m theta_i' = sat(tau_M,i) - Rs F_i (eq. 11, with the
  paper's damping typo fixed), J = actuator.motor_inertia (output shaft);
* springs: eq. 1 with the slack extension of model.spring_force (a tendon
  pulls, never pushes), stretches eqs. 3-4, joint torque eq. 8;
* end stops (EndStopParams): per joint at model.limits.lower - margin and
  model.limits.upper + margin, a stiff spring-damper on the penetration p
  (rad past the stop) that only pushes: tau_stop = max(0, p (k + c p')),
  the damper scaled by p (Hunt-Crossley) so the torque starts from zero at
  contact. A runaway ends at a stop, as on the rig; the state is never
  clamped. The elbow stop acts between the links, so it enters the elbow's
  equation only;
* contact (optional): a frictionless horizontal surface at height y = h under
  the tip, a spring-damper that only pushes, with the damper scaled by the
  penetration (Hunt-Crossley, linear spring): F_y = max(0, d (k + c d')) for
  penetration d = h - y_tip > 0, F_x = 0. Scaling the damper by d keeps the
  force continuous at touch-down, so a fixed-step RK4 stays accurate through
  impacts (a plain k d + c d' jumps by c |y'| on touch-down). Restitution is
  about 1 - 2 c v / (3 k) at impact speed v.

Tip position (m, shoulder axis at the origin, y up):
x = l1 sin q1 + l2 sin(q1 + q2), y = -l1 cos q1 - l2 cos(q1 + q2).

State layout (12 floats, SI): see STATE_NAMES; input layout (6 floats): four
commanded motor torques [N m] in model.MOTORS order, then the external torque
per joint [N m]. Motor torques are saturated at actuator.motor_torque_limit
inside the plant.

The evaluation is plain Python floats and math (no numpy) so that a 1 kHz loop
can run far faster than real time; the numpy functions in model.py serve as
the independent reference in the tests.
"""

from collections import namedtuple
import functools
import math

from vsa_arm_control.model import ArmParams, JOINTS, MOTORS
from .plant_params import NO_PAYLOAD, ContactParams, EndStopParams, lumped_constants, \
    payload_tuple

STATE_NAMES = ('q_shoulder', 'q_elbow', 'dq_shoulder', 'dq_elbow',
               'theta_shoulder_m1', 'theta_shoulder_m2', 'theta_elbow_m1', 'theta_elbow_m2',
               'dtheta_shoulder_m1', 'dtheta_shoulder_m2', 'dtheta_elbow_m1', 'dtheta_elbow_m2')
STATE_SIZE = 12
INPUT_SIZE = 6
# Slices into the state: joint angles [rad], joint rates [rad/s], motor angles
# [rad] (gearbox output shaft), motor rates [rad/s].
Q = slice(0, 2)
DQ = slice(2, 4)
THETA = slice(4, 8)
DTHETA = slice(8, 12)
# Slices into the input: motor torques [N m], external joint torques [N m].
U_MOTOR = slice(0, 4)
U_EXTERNAL = slice(4, 6)

# Motor i pulls joint JOINT_OF_MOTOR[i]; m1 is the tendon a positive q unloads.
JOINT_OF_MOTOR = (0, 0, 1, 1)

PlantOutputs = namedtuple('PlantOutputs', [
    'joint_torque',    # (2,) tau_E per joint, eq. 8 [N m]
    'tension',         # (4,) spring tension F per motor, eq. 1 with slack [N]
    'stiffness',       # (2,) K = -d tau_E/dq per joint (eq. 12 when both taut) [N m/rad]
    'contact_force',   # (2,) (F_x, F_y) on the tip from the surface [N]
    'tip_position',    # (2,) (x, y) of the tip, shoulder at the origin [m]
    'stop_torque',     # (2,) torque of the end stops on each joint [N m]
])


def initial_state(joint_positions=(0.0, 0.0), motor_positions=(0.0, 0.0, 0.0, 0.0),
                  joint_velocities=(0.0, 0.0), motor_velocities=(0.0, 0.0, 0.0, 0.0)):
    """A state tuple from joint angles [rad], motor angles [rad] and their rates."""
    parts = (joint_positions, joint_velocities, motor_positions, motor_velocities)
    if [len(p) for p in parts] != [2, 2, 4, 4]:
        raise ValueError('need 2 joint positions/velocities and 4 motor positions/velocities')
    x = tuple(float(v) for p in parts for v in p)
    if not all(math.isfinite(v) for v in x):
        raise ValueError('state must be finite')
    return x


class ArmPlant:
    """The arm's right-hand side, outputs and energy for fixed parameters.

    Build once (constants are folded in), then call ``derivatives`` (the
    generic f(t, x, u)) or hand ``accelerations`` to the fused stepper in
    vsa_arm_sim.integrator. ``payload``: point masses [kg] at the upper-arm
    tip and the forearm tip; ``with_payload`` gives the same plant with other
    masses.
    """

    def __init__(self, params: ArmParams = None, contact: ContactParams = None,
                 end_stops: EndStopParams = None, payload=NO_PAYLOAD):
        self.params = params = params if params is not None else ArmParams()
        self.contact = contact = contact if contact is not None else ContactParams()
        self.end_stops = end_stops = end_stops if end_stops is not None else EndStopParams()
        self.payload = payload = payload_tuple(payload)
        params.validate()
        problems = contact.validation_errors() + end_stops.validation_errors()
        if problems:
            raise ValueError('; '.join(problems))
        # M22 = I2 + m2 c2^2 (+ tip payload l2^2) is the forearm inertia about the
        # elbow; a massless, inertialess forearm makes M(q) singular.
        if lumped_constants(params, payload)['delta'] <= 0.0:
            raise ValueError('forearm: inertia + mass * com^2 must be > 0 for the simulator')
        self.torque_limit = params.actuator.motor_torque_limit
        self.stop_positions = end_stops.positions(params)
        self.accelerations = _make_accelerations(self)
        self._outputs, self._joint_torques = _make_outputs(self)
        self._energy = _make_energy(self)

    def with_payload(self, payload) -> 'ArmPlant':
        """This plant with point masses ``payload`` [kg] (upper-arm tip, forearm tip)."""
        return ArmPlant(self.params, self.contact, self.end_stops, payload)

    def saturate(self, motor_torques):
        """Commanded motor torques clipped to +- actuator.motor_torque_limit [N m]."""
        lim = self.torque_limit
        return tuple([lim if t > lim else -lim if t < -lim else float(t) for t in motor_torques])

    def derivatives(self, t, x, u):
        """f(t, x, u): state derivative (12-tuple); t [s] is unused (autonomous)."""
        lim = self.torque_limit
        t1, t2, t3, t4, e1, e2 = u
        a = self.accelerations(
            *x, min(max(t1, -lim), lim), min(max(t2, -lim), lim),
            min(max(t3, -lim), lim), min(max(t4, -lim), lim), e1, e2)
        return (x[2], x[3], a[0], a[1], x[8], x[9], x[10], x[11], a[2], a[3], a[4], a[5])

    def outputs(self, x) -> PlantOutputs:
        """Spring torques, tensions, stiffness, contact force, tip position, stop torques."""
        return self._outputs(*x)

    def joint_torques(self, x) -> tuple:
        """``outputs(x).joint_torque`` alone (tau_E per joint [N m], eq. 8): the part of
        the outputs a loop needs every step."""
        return self._joint_torques(x)

    def energy(self, x) -> float:
        """Total mechanical energy [J]: kinetic + gravity + springs + stop and contact springs.

        Gravity potential is zero hanging straight down; a spring stores zero
        when fully slack.
        """
        return self._energy(*x)


@functools.lru_cache(maxsize=32)
def _plant(params, contact, end_stops, payload):
    return ArmPlant(params, contact, end_stops, payload)


def derivatives(t, x, u, params: ArmParams = None, contact: ContactParams = None,
                end_stops: EndStopParams = None, payload=NO_PAYLOAD):
    """f(t, x, u, params): the state derivative as a 12-tuple (functional form).

    Equivalent to ArmPlant(params, contact, end_stops, payload).derivatives(t,
    x, u); the compiled plant is cached per argument set.
    """
    return _plant(params or ArmParams(), contact or ContactParams(),
                  end_stops or EndStopParams(), tuple(payload)).derivatives(t, x, u)


# --- compiled closures (constants bound once; plain floats for speed) --------

def _make_accelerations(plant):
    k = lumped_constants(plant.params, plant.payload)
    a, b, c, rs, rj = k['a'], k['b'], k['c'], k['rs'], k['rj']
    alpha, beta, delta, g1, g2 = k['alpha'], k['beta'], k['delta'], k['g1'], k['g2']
    l1, l2, d1, d2, dm = k['l1'], k['l2'], k['d1'], k['d2'], k['dm']
    inv_jm = 1.0 / k['jm']
    sin, cos = math.sin, math.cos
    contact = plant.contact
    contact_on = bool(contact.enabled)
    h_c, k_c, c_c = contact.height, contact.stiffness, contact.damping
    lo1, hi1, lo2, hi2 = plant.stop_positions
    (ks1, ks2), (cs1, cs2) = plant.end_stops.stiffness, plant.end_stops.damping

    def accelerations(q1, q2, w1, w2, t1, t2, t3, t4, v1, v2, v3, v4,
                      u1, u2, u3, u4, e1, e2):
        """(q1'', q2'', theta1..4'') for state x and saturated motor torques u1..u4.

        Arguments are the 12 state entries, then u1..u4 [N m] (already
        saturated) and the external joint torques e1, e2 [N m].
        """
        # Springs: eq. 1 for dl >= 0, slack ramp c + b dl down to 0 below (eqs. 3-6).
        x1 = rj * q1
        x2 = rj * q2
        dl = rs * t1 - x1
        f1 = (a * dl + b) * dl + c if dl >= 0.0 else max(c + b * dl, 0.0)
        dl = rs * t2 + x1
        f2 = (a * dl + b) * dl + c if dl >= 0.0 else max(c + b * dl, 0.0)
        dl = rs * t3 - x2
        f3 = (a * dl + b) * dl + c if dl >= 0.0 else max(c + b * dl, 0.0)
        dl = rs * t4 + x2
        f4 = (a * dl + b) * dl + c if dl >= 0.0 else max(c + b * dl, 0.0)
        # Link: M(q) q'' = tau_E + tau_ext - D q' - C(q, q') q' - G(q)   (eq. 8, 11)
        s1 = sin(q1)
        s2 = sin(q2)
        c2 = cos(q2)
        s12 = sin(q1 + q2)
        hh = beta * s2
        r1 = rj * (f1 - f2) + e1 - d1 * w1 + hh * w2 * (w1 + w1 + w2) - g1 * s1 - g2 * s12
        r2 = rj * (f3 - f4) + e2 - d2 * w2 - hh * w1 * w1 - g2 * s12
        # End stops: p (k + c p') on the penetration p, pushing only.
        if q1 < lo1:
            r1 += max((lo1 - q1) * (ks1 - cs1 * w1), 0.0)
        elif q1 > hi1:
            r1 -= max((q1 - hi1) * (ks1 + cs1 * w1), 0.0)
        if q2 < lo2:
            r2 += max((lo2 - q2) * (ks2 - cs2 * w2), 0.0)
        elif q2 > hi2:
            r2 -= max((q2 - hi2) * (ks2 + cs2 * w2), 0.0)
        if contact_on:
            c1 = cos(q1)
            c12 = cos(q1 + q2)
            depth = h_c + l1 * c1 + l2 * c12          # h - y_tip
            if depth > 0.0:
                jy2 = l2 * s12                          # dy/dq2
                jy1 = l1 * s1 + jy2                     # dy/dq1
                fy = depth * (k_c - c_c * (jy1 * w1 + jy2 * w2))
                if fy > 0.0:
                    r1 += jy1 * fy                      # J_c^T F
                    r2 += jy2 * fy
        bc2 = beta * c2
        m11 = alpha + bc2 + bc2
        m12 = delta + bc2
        inv_det = 1.0 / (m11 * delta - m12 * m12)
        # Motors: J theta'' = tau_M - D_m theta' - Rs F   (eq. 9-11)
        return ((delta * r1 - m12 * r2) * inv_det,
                (m11 * r2 - m12 * r1) * inv_det,
                (u1 - dm * v1 - rs * f1) * inv_jm,
                (u2 - dm * v2 - rs * f2) * inv_jm,
                (u3 - dm * v3 - rs * f3) * inv_jm,
                (u4 - dm * v4 - rs * f4) * inv_jm)

    return accelerations


def _stop_torque(q, w, lower, upper, k, c):
    """Torque [N m] of one joint's end stops at angle q [rad], rate w [rad/s]."""
    if q < lower:
        return max((lower - q) * (k - c * w), 0.0)
    if q > upper:
        return -max((q - upper) * (k + c * w), 0.0)
    return 0.0


def _make_outputs(plant):
    k = lumped_constants(plant.params, plant.payload)
    a, b, c, rs, rj, l1, l2 = k['a'], k['b'], k['c'], k['rs'], k['rj'], k['l1'], k['l2']
    slack_end = -c / b
    contact = plant.contact
    contact_on = bool(contact.enabled)
    h_c, k_c, c_c = contact.height, contact.stiffness, contact.damping
    lo1, hi1, lo2, hi2 = plant.stop_positions
    (ks1, ks2), (cs1, cs2) = plant.end_stops.stiffness, plant.end_stops.damping

    def force(dl):
        return (a * dl + b) * dl + c if dl >= 0.0 else max(c + b * dl, 0.0)

    def slope(dl):
        return 2.0 * a * dl + b if dl >= 0.0 else (b if dl > slack_end else 0.0)

    def stretches(q1, q2, t1, t2, t3, t4):
        x1 = rj * q1
        x2 = rj * q2
        return (rs * t1 - x1, rs * t2 + x1, rs * t3 - x2, rs * t4 + x2)

    def joint_torques(x):
        d1, d2, d3, d4 = stretches(x[0], x[1], x[4], x[5], x[6], x[7])
        return (rj * (force(d1) - force(d2)), rj * (force(d3) - force(d4)))

    def outputs(q1, q2, w1, w2, t1, t2, t3, t4, v1, v2, v3, v4):
        dls = stretches(q1, q2, t1, t2, t3, t4)
        f = tuple([force(dl) for dl in dls])
        s = tuple([slope(dl) for dl in dls])
        s1, c1 = math.sin(q1), math.cos(q1)
        s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
        tip = (l1 * s1 + l2 * s12, -l1 * c1 - l2 * c12)
        fy = 0.0
        if contact_on:
            depth = h_c - tip[1]
            if depth > 0.0:
                vy = (l1 * s1 + l2 * s12) * w1 + l2 * s12 * w2
                fy = max(depth * (k_c - c_c * vy), 0.0)
        return PlantOutputs(
            joint_torque=(rj * (f[0] - f[1]), rj * (f[2] - f[3])),
            tension=f,
            stiffness=(rj * rj * (s[0] + s[1]), rj * rj * (s[2] + s[3])),
            contact_force=(0.0, fy),
            tip_position=tip,
            stop_torque=(_stop_torque(q1, w1, lo1, hi1, ks1, cs1),
                         _stop_torque(q2, w2, lo2, hi2, ks2, cs2)))

    return outputs, joint_torques


def _make_energy(plant):
    k = lumped_constants(plant.params, plant.payload)
    a, b, c, rs, rj = k['a'], k['b'], k['c'], k['rs'], k['rj']
    alpha, beta, delta, g1, g2 = k['alpha'], k['beta'], k['delta'], k['g1'], k['g2']
    l1, l2, jm = k['l1'], k['l2'], k['jm']
    slack_end = -c / b
    contact = plant.contact
    lo1, hi1, lo2, hi2 = plant.stop_positions
    ks1, ks2 = plant.end_stops.stiffness

    def spring_energy(dl):
        # integral of F from the fully slack stretch -c/b up to dl
        if dl <= slack_end:
            return 0.0
        e = c * dl + 0.5 * b * dl * dl + 0.5 * c * c / b
        return e + a * dl ** 3 / 3.0 if dl > 0.0 else e

    def stop_energy(q, lower, upper, k_stop):
        p = lower - q if q < lower else q - upper if q > upper else 0.0
        return 0.5 * k_stop * p * p

    def energy(q1, q2, w1, w2, t1, t2, t3, t4, v1, v2, v3, v4):
        c2 = math.cos(q2)
        m11, m12 = alpha + 2.0 * beta * c2, delta + beta * c2
        kinetic = 0.5 * (m11 * w1 * w1 + 2.0 * m12 * w1 * w2 + delta * w2 * w2) \
            + 0.5 * jm * (v1 * v1 + v2 * v2 + v3 * v3 + v4 * v4)
        c1, c12 = math.cos(q1), math.cos(q1 + q2)
        gravity = g1 * (1.0 - c1) + g2 * (1.0 - c12)
        springs = sum(spring_energy(dl) for dl in (
            rs * t1 - rj * q1, rs * t2 + rj * q1, rs * t3 - rj * q2, rs * t4 + rj * q2))
        stops = stop_energy(q1, lo1, hi1, ks1) + stop_energy(q2, lo2, hi2, ks2)
        surface = 0.0
        if contact.enabled:
            depth = contact.height + l1 * c1 + l2 * c12
            if depth > 0.0:
                surface = 0.5 * contact.stiffness * depth * depth
        return kinetic + gravity + springs + stops + surface

    return energy


__all__ = ['ArmPlant', 'ContactParams', 'EndStopParams', 'PlantOutputs', 'derivatives',
           'initial_state', 'lumped_constants', 'payload_tuple', 'NO_PAYLOAD',
           'JOINTS', 'MOTORS', 'STATE_NAMES', 'STATE_SIZE', 'INPUT_SIZE', 'Q', 'DQ', 'THETA',
           'DTHETA', 'U_MOTOR', 'U_EXTERNAL', 'JOINT_OF_MOTOR']

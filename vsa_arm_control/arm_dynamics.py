"""The planar 2-link arm's rigid-body terms (pure): gravity, inertia, inverse dynamics.

q_shoulder is measured from straight down, q_elbow relative to the upper arm;
``params`` is a vsa_arm_control.model.ArmParams (links, gravity). Re-exported
by vsa_arm_control.model, next to the springs and actuators. ``ArmDynamics``
works the constant factors out once, for the control loop (plain floats); the
module functions are the same terms for one call.
"""

import math

import numpy as np


class ArmDynamics:
    """The rigid-body terms of one ArmParams, with their constant factors worked out."""

    def __init__(self, params):
        u, f, g = params.upper_arm, params.forearm, params.gravity
        self.shoulder_gravity = g * (u.mass * u.com + f.mass * u.length)   # N m
        self.outer_gravity = g * f.mass * f.com                            # N m
        self.coupling = f.mass * u.length * f.com                          # kg m^2
        self.m22 = f.inertia + f.mass * f.com ** 2                         # kg m^2
        self.m11_straight = u.inertia + u.mass * u.com ** 2 + f.inertia + f.mass * (
            u.length ** 2 + f.com ** 2)                                    # M11 - 2 coupling
        self.damping = (u.damping, f.damping)                              # N m s/rad

    def gravity(self, q_shoulder, q_elbow, sin=math.sin):
        """(G1, G2) [N m]: G1 = g (m1 c1 + m2 l1) sin q1 + g m2 c2 sin(q1 + q2),
        G2 = g m2 c2 sin(q1 + q2) (``sin``: np.sin for arrays)."""
        outer = self.outer_gravity * sin(q_shoulder + q_elbow)
        return self.shoulder_gravity * sin(q_shoulder) + outer, outer

    def mass_matrix(self, q_elbow):
        """((M11, M12), (M12, M22)) [kg m^2]."""
        coupling = self.coupling * math.cos(q_elbow)
        m12 = self.m22 + coupling
        return (self.m11_straight + 2.0 * coupling, m12), (m12, self.m22)

    def inverse_dynamics(self, q, dq, ddq):
        """tau = M(q) q_ddot + c(q, q_dot) + D q_dot + G(q) [N m] (``inverse_dynamics``)."""
        return self.inverse_dynamics_and_gravity(q, dq, ddq)[0]

    def inverse_dynamics_and_gravity(self, q, dq, ddq):
        """(tau, G(q)) [N m]: ``inverse_dynamics`` and the gravity part of it."""
        q1, q2 = q
        w1, w2 = dq
        a1, a2 = ddq
        coupling, m22 = self.coupling, self.m22
        m12 = m22 + coupling * math.cos(q2)
        m11 = self.m11_straight + 2.0 * coupling * math.cos(q2)
        h = coupling * math.sin(q2)
        g1, outer = self.gravity(q1, q2)
        return ((m11 * a1 + m12 * a2 - h * (2.0 * w1 * w2 + w2 * w2) + self.damping[0] * w1 + g1,
                 m12 * a1 + m22 * a2 + h * w1 * w1 + self.damping[1] * w2 + outer), (g1, outer))


def gravity_torques(params, q_shoulder, q_elbow):
    """Gravity torque on each joint [N m], positive where gravity lowers the link.

    q_shoulder is measured from straight down; q_elbow is relative to the upper
    arm. These are the torques the springs must supply to hold the arm still:
    G1 = g (m1 c1 + m2 l1) sin q1 + g m2 c2 sin(q1 + q2),  G2 = g m2 c2 sin(q1 + q2).
    """
    sin = math.sin if isinstance(q_shoulder + q_elbow, float) else np.sin
    return np.array(ArmDynamics(params).gravity(q_shoulder, q_elbow, sin))


def mass_matrix(params, q_elbow):
    """Joint-space inertia M(q) of the planar 2-link arm [kg m^2] (depends on q2 only).

    M11 = I1 + m1 c1^2 + I2 + m2 (l1^2 + c2^2 + 2 l1 c2 cos q2),
    M12 = I2 + m2 (c2^2 + l1 c2 cos q2),  M22 = I2 + m2 c2^2.
    """
    return np.array(ArmDynamics(params).mass_matrix(q_elbow))


def inverse_dynamics(params, q, dq, ddq):
    """Joint torques [N m] the springs must supply for the motion (q, q_dot, q_ddot).

    tau = M(q) q_ddot + c(q, q_dot) + D q_dot + G(q) (eq. 11 for the 2-link arm),
    with the Coriolis/centrifugal terms c1 = -h (2 q1' q2' + q2'^2), c2 = h q1'^2,
    h = m2 l1 c2 sin q2.
    """
    return ArmDynamics(params).inverse_dynamics(q, dq, ddq)

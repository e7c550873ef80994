"""The planar 2-link arm's rigid-body terms (pure): gravity, inertia, inverse dynamics.

q_shoulder is measured from straight down, q_elbow relative to the upper arm;
``params`` is a vsa_arm_control.model.ArmParams (links, gravity). Re-exported
by vsa_arm_control.model, next to the springs and actuators.
"""

import math

import numpy as np


def gravity_torques(params, q_shoulder, q_elbow):
    """Gravity torque on each joint [N m], positive where gravity lowers the link.

    q_shoulder is measured from straight down; q_elbow is relative to the upper
    arm. These are the torques the springs must supply to hold the arm still:
    G1 = g (m1 c1 + m2 l1) sin q1 + g m2 c2 sin(q1 + q2),  G2 = g m2 c2 sin(q1 + q2).
    """
    u, f, g = params.upper_arm, params.forearm, params.gravity
    sin = math.sin if isinstance(q_shoulder + q_elbow, float) else np.sin
    outer = g * f.mass * f.com * sin(q_shoulder + q_elbow)
    shoulder = g * (u.mass * u.com + f.mass * u.length) * sin(q_shoulder) + outer
    return np.array([shoulder, outer])


def mass_matrix(params, q_elbow):
    """Joint-space inertia M(q) of the planar 2-link arm [kg m^2] (depends on q2 only).

    M11 = I1 + m1 c1^2 + I2 + m2 (l1^2 + c2^2 + 2 l1 c2 cos q2),
    M12 = I2 + m2 (c2^2 + l1 c2 cos q2),  M22 = I2 + m2 c2^2.
    """
    u, f = params.upper_arm, params.forearm
    coupling = f.mass * u.length * f.com * math.cos(q_elbow)
    m22 = f.inertia + f.mass * f.com ** 2
    m12 = m22 + coupling
    m11 = u.inertia + u.mass * u.com ** 2 + f.inertia + f.mass * (
        u.length ** 2 + f.com ** 2) + 2.0 * coupling
    return np.array([[m11, m12], [m12, m22]])


def inverse_dynamics(params, q, dq, ddq):
    """Joint torques [N m] the springs must supply for the motion (q, q_dot, q_ddot).

    tau = M(q) q_ddot + c(q, q_dot) + D q_dot + G(q) (eq. 11 for the 2-link arm),
    with the Coriolis/centrifugal terms c1 = -h (2 q1' q2' + q2'^2), c2 = h q1'^2,
    h = m2 l1 c2 sin q2. Scalar math: it runs in the control loop.
    """
    u, f, g = params.upper_arm, params.forearm, params.gravity
    q1, q2 = q
    w1, w2 = dq
    a1, a2 = ddq
    coupling = f.mass * u.length * f.com
    m22 = f.inertia + f.mass * f.com ** 2
    m12 = m22 + coupling * math.cos(q2)
    m11 = u.inertia + u.mass * u.com ** 2 + f.inertia + f.mass * (
        u.length ** 2 + f.com ** 2) + 2.0 * coupling * math.cos(q2)
    h = coupling * math.sin(q2)
    outer = g * f.mass * f.com * math.sin(q1 + q2)
    g1 = g * (u.mass * u.com + f.mass * u.length) * math.sin(q1) + outer
    return (m11 * a1 + m12 * a2 - h * (2.0 * w1 * w2 + w2 * w2) + u.damping * w1 + g1,
            m12 * a1 + m22 * a2 + h * w1 * w1 + f.damping * w2 + outer)

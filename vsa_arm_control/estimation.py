"""Joint stiffness, spring torque and external torque from measurements (pure, no rclpy).

What the rig measures: the spring tensions (left/right tension sensors), the
motor angles (encoders) and the joint angles. From them:

* ``spring_slope(spring, F)``: dF/d(dl) at a measured tension, eq. 1 inverted
  on the taut branch: sqrt(b^2 - 4 a (c - F)) for F >= c; b on the slack ramp
  (0 < F < c, model.spring_force's extension), 0 at F = 0 (fully slack);
* ``stiffness_from_tensions(params, tensions)``: K = RJ^2 (F1' + F2') per joint,
  the actual local stiffness whatever the motor angles (eq. 12 when taut);
* ``stiffness_from_motor_angles(params, thetas, q=None)``: eq. 12 from the
  motor angles; given q, the exact slope (a slack tendon contributes less);
* ``spring_torques(params, tensions)``: tau_E = RJ (F1 - F2) per joint (eq. 8);
* ``MomentumObserver``: the external torque per joint from the generalized
  momentum of the 2-link rigid-body model (De Luca's residual),
      p = M(q) q',
      r = K_O (p - integral(tau_E - D q' - G(q) + C^T(q, q') q' + r) dt - p0),
  so that r' = K_O (tau_ext - r): a first-order estimate of every torque
  the model does not explain (contacts, collisions, an unmodelled payload),
  with time constant 1/K_O, needing no acceleration. At the caller's dt the
  model terms are integrated by the trapezoidal rule and r explicitly:
  r_k = (1 - K_O dt) r_{k-1} + K_O dt tau_ext, stable for K_O dt < 2 and
  close to the continuous observer for K_O dt << 1 (0.05 at 50/s and 1 kHz).

Tensions are in model.MOTORS order (shoulder_m1, shoulder_m2, elbow_m1,
elbow_m2) as on the ``spring_tension`` topic; joints in model.JOINTS order.
The 2-link terms use the same parametrisation as the simulator's plant
(vsa_arm_sim.plant: M11 = alpha + 2 beta cos q2, M12 = delta + beta cos q2,
M22 = delta), with optional point masses at the elbow and the forearm tip.
"""

import math

from .model import ArmParams, SpringParams, joint_stiffness, stiffness_from_sum


def spring_slope(spring: SpringParams, tension: float) -> float:
    """dF/d(dl) [N/m] of the spring at tension F [N] (eq. 1 inverted, slack ramp below c)."""
    if tension >= spring.c:
        return math.sqrt(spring.b * spring.b - 4.0 * spring.a * (spring.c - tension))
    return spring.b if tension > 0.0 else 0.0


def stiffness_from_tensions(params: ArmParams, tensions) -> tuple:
    """K = RJ^2 (F1' + F2') per joint [N m/rad] from the four tensions [N] (motors order)."""
    s, rj2 = params.spring, params.actuator.joint_pulley_radius ** 2
    f = tuple(tensions)
    if len(f) != 4:
        raise ValueError(f'tensions: need 4 values (motors order), got {len(f)}')
    return (rj2 * (spring_slope(s, f[0]) + spring_slope(s, f[1])),
            rj2 * (spring_slope(s, f[2]) + spring_slope(s, f[3])))


def stiffness_from_motor_angles(params: ArmParams, thetas, q=None) -> tuple:
    """K per joint [N m/rad] from the motor angles [rad]: eq. 12, or the exact slope given q.

    Without q this assumes both tendons taut (eq. 12); with the joint angles
    q [rad] a slack tendon is detected and contributes its actual slope.
    """
    th = tuple(thetas)
    if len(th) != 4:
        raise ValueError(f'thetas: need 4 motor angles (motors order), got {len(th)}')
    if q is None:
        return (stiffness_from_sum(params, th[0] + th[1]),
                stiffness_from_sum(params, th[2] + th[3]))
    return (float(joint_stiffness(params, q[0], th[0], th[1])),
            float(joint_stiffness(params, q[1], th[2], th[3])))


def spring_torques(params: ArmParams, tensions) -> tuple:
    """tau_E = RJ (F1 - F2) per joint [N m] (eq. 8) from the four tensions [N]."""
    f = tuple(tensions)
    if len(f) != 4:
        raise ValueError(f'tensions: need 4 values (motors order), got {len(f)}')
    rj = params.actuator.joint_pulley_radius
    return (rj * (f[0] - f[1]), rj * (f[2] - f[3]))


class RigidBody:
    """M(q), G(q) and C^T(q, q') q' of the planar 2-link arm (joint 2 relative to link 1).

    ``payload``: point masses [kg] at the elbow (upper_arm.length from the
    shoulder) and at the forearm tip (forearm.length from the elbow).
    """

    def __init__(self, params: ArmParams, payload=(0.0, 0.0)):
        up, fo = params.upper_arm, params.forearm
        m_e, m_t = (float(m) for m in payload)
        l1, l2 = up.length, fo.length
        self.alpha = up.inertia + up.mass * up.com ** 2 + fo.inertia + fo.mass * (
            l1 ** 2 + fo.com ** 2) + m_e * l1 ** 2 + m_t * (l1 ** 2 + l2 ** 2)
        self.beta = fo.mass * l1 * fo.com + m_t * l1 * l2
        self.delta = fo.inertia + fo.mass * fo.com ** 2 + m_t * l2 ** 2
        self.g1 = params.gravity * (up.mass * up.com + (fo.mass + m_e + m_t) * l1)
        self.g2 = params.gravity * (fo.mass * fo.com + m_t * l2)
        self.damping = (up.damping, fo.damping)

    def mass_matrix(self, q2):
        """((M11, M12), (M12, M22)) [kg m^2]."""
        bc2 = self.beta * math.cos(q2)
        return ((self.alpha + 2.0 * bc2, self.delta + bc2), (self.delta + bc2, self.delta))

    def momentum(self, q, dq):
        """p = M(q) q' [kg m^2/s]."""
        (m11, m12), (_, m22) = self.mass_matrix(q[1])
        return (m11 * dq[0] + m12 * dq[1], m12 * dq[0] + m22 * dq[1])

    def gravity(self, q):
        """G(q) [N m], positive where gravity lowers the link (model.gravity_torques)."""
        outer = self.g2 * math.sin(q[0] + q[1])
        return (self.g1 * math.sin(q[0]) + outer, outer)

    def coriolis_transpose_term(self, q, dq):
        """C^T(q, q') q' = (1/2) q'^T dM/dq_i q' = (0, -beta sin q2 q1' (q1' + q2')) [N m]."""
        return (0.0, -self.beta * math.sin(q[1]) * dq[0] * (dq[0] + dq[1]))


class MomentumObserver:
    """External torque per joint [N m] from q, q' and the spring torque (see the module doc).

    ``gain``: K_O [1/s], one number or one per joint; the estimate follows a
    step of external torque with time constant 1/K_O. Call ``update`` once
    per sample with the sample period dt [s]; ``reset`` restarts it (the next
    update takes p0 from its q, q').
    """

    def __init__(self, params: ArmParams, gain=50.0, payload=(0.0, 0.0)):
        gains = tuple(float(g) for g in gain) if isinstance(gain, (tuple, list)) \
            else (float(gain),) * 2
        if len(gains) != 2 or not all(math.isfinite(g) and g > 0.0 for g in gains):
            raise ValueError(f'gain: must be one or two finite numbers > 0 [1/s], got {gain!r}')
        self.params = params
        self.gain = gains
        self.body = RigidBody(params, payload)
        self.reset()

    def set_payload(self, payload):
        """Model point masses [kg] (elbow, forearm tip) from now on; the state is kept."""
        self.body = RigidBody(self.params, payload)

    def reset(self):
        """Forget everything: the next update starts a new estimate at zero."""
        self.residual = (0.0, 0.0)     # r, the external torque estimate [N m]
        self.integral = (0.0, 0.0)     # integral term + p0 [kg m^2/s]
        self._model_terms = None       # tau_E - D q' - G + C^T q' at the last sample [N m]

    def update(self, q, dq, spring_torque, dt: float):
        """One sample: joint angles q [rad], rates dq [rad/s], tau_E [N m], dt [s] -> r [N m].

        The first sample after construction or ``reset`` only sets p0 (r stays 0).
        """
        body = self.body
        p = body.momentum(q, dq)
        g = body.gravity(q)
        ct = body.coriolis_transpose_term(q, dq)
        d = body.damping
        terms = (spring_torque[0] - d[0] * dq[0] - g[0] + ct[0],
                 spring_torque[1] - d[1] * dq[1] - g[1] + ct[1])
        last = self._model_terms
        if last is None:
            self.integral = p          # p0: the residual starts at zero
            self._model_terms = terms
            return self.residual
        if not dt > 0.0:
            raise ValueError(f'dt must be > 0 s, got {dt}')
        self._model_terms = terms
        r, before = self.residual, self.integral
        integral = (before[0] + (0.5 * (terms[0] + last[0]) + r[0]) * dt,
                    before[1] + (0.5 * (terms[1] + last[1]) + r[1]) * dt)
        self.integral = integral
        self.residual = (self.gain[0] * (p[0] - integral[0]),
                         self.gain[1] * (p[1] - integral[1]))
        return self.residual

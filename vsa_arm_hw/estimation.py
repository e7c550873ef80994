"""What the rig measures -> what the simulator publishes (pure, no rclpy).

Per joint, from the motor angles theta1, theta2 [rad] and either the tendon
tensions F1, F2 [N] or the joint angle q [rad] (the other one follows from the
spring model, eqs. 1, 3-4):

* ``joint_angle_from_tensions``: each tendon gives q through its stretch,
  dl1 = Rs theta1 - RJ q and dl2 = Rs theta2 + RJ q with dl = F^-1(tension);
  the two are averaged with weights slope^2 (the stretch a tension error
  makes is 1/slope: a stiffer, more loaded spring says more). A fully slack
  tendon (F = 0) says nothing; with both slack q is unobservable.
* ``tensions_from_joint_angle``: eq. 1 on the stretches of eqs. 3-4.
* ``joint_outputs``: spring torque tau_E = RJ (F1 - F2) (eq. 8) and stiffness
  K = RJ^2 (F'(dl1) + F'(dl2)) (eq. 12 where both are taut).
* ``zero_from_tensions``: the motor angles that make the measured tensions at
  a known q (zeroing an incremental encoder with the springs).
"""

from vsa_arm_control.model import ArmParams, spring_force, spring_slope, spring_stretch


def stretch_of(params: ArmParams, tension: float) -> float:
    """dl [m] giving ``tension`` [N] (eq. 1 inverted; negative tensions read as 0)."""
    return spring_stretch(params.spring, max(float(tension), 0.0))


def joint_angle_from_tensions(params: ArmParams, theta1, theta2, f1, f2):
    """(q [rad], observable) from one joint's motor angles and tendon tensions."""
    act = params.actuator
    rs, rj = act.motor_pulley_radius, act.joint_pulley_radius
    dl1, dl2 = stretch_of(params, f1), stretch_of(params, f2)
    w1 = spring_slope(params.spring, dl1) ** 2 if f1 > 0.0 else 0.0
    w2 = spring_slope(params.spring, dl2) ** 2 if f2 > 0.0 else 0.0
    if w1 + w2 <= 0.0:
        return None, False
    q1 = (rs * theta1 - dl1) / rj
    q2 = (dl2 - rs * theta2) / rj
    return (w1 * q1 + w2 * q2) / (w1 + w2), True


def stretches(params: ArmParams, q, theta1, theta2):
    """(dl1, dl2) [m] of one joint, eqs. 3-4."""
    act = params.actuator
    rs, rj = act.motor_pulley_radius, act.joint_pulley_radius
    return rs * theta1 - rj * q, rs * theta2 + rj * q


def tensions_from_joint_angle(params: ArmParams, q, theta1, theta2):
    """(F1, F2) [N] of one joint from eq. 1 on its stretches."""
    dl1, dl2 = stretches(params, q, theta1, theta2)
    return spring_force(params.spring, dl1), spring_force(params.spring, dl2)


def joint_outputs(params: ArmParams, f1, f2, dl1, dl2):
    """(tau_E [N m], K [N m/rad]) of one joint from its tensions and stretches."""
    rj = params.actuator.joint_pulley_radius
    k = rj * rj * (spring_slope(params.spring, dl1) + spring_slope(params.spring, dl2))
    return rj * (f1 - f2), k


def zero_from_tensions(params: ArmParams, q, f1, f2):
    """(theta1, theta2) [rad] at which one joint at q shows tensions f1, f2."""
    act = params.actuator
    rs, rj = act.motor_pulley_radius, act.joint_pulley_radius
    return (stretch_of(params, f1) + rj * q) / rs, (stretch_of(params, f2) - rj * q) / rs


def joint_state(params: ArmParams, theta1, theta2, forces=None, q=None, q_last=0.0):
    """(q, (F1, F2), tau_E, K, observable) of one joint from what the rig measured:
    tensions ``forces`` [N] (None: computed from q) and/or a joint angle ``q`` [rad]
    (None: from the tensions; ``q_last`` when both tendons are slack)."""
    observable = True
    if forces is not None:
        forces = [max(float(f), 0.0) for f in forces]
        if q is None:
            q, observable = joint_angle_from_tensions(params, theta1, theta2, *forces)
            q = q_last if q is None else q
        dl = (stretch_of(params, forces[0]), stretch_of(params, forces[1]))
    else:
        forces = list(tensions_from_joint_angle(params, q, theta1, theta2))
        dl = stretches(params, q, theta1, theta2)
    tau_e, k = joint_outputs(params, forces[0], forces[1], dl[0], dl[1])
    return q, forces, tau_e, k, observable


def measure(config, axes, joint_axes, drives, q_last):
    """What the drives' last replies say, in SI units: (theta, torque at the output, q,
    tension, tau_E, K, observable) from their counts, torque per mille, tension inputs
    and joint encoders, per ``config.joint_angle_source`` / ``tension_source``."""
    theta = [a.position(d.counts) for a, d in zip(axes, drives)]
    torque = [a.torque(d.torque_permille) for a, d in zip(axes, drives)]
    q, tension, tau_e, k, observable = [], [], [], [], []
    for j in (0, 1):
        i1, i2 = 2 * j, 2 * j + 1
        joint = joint_axes[i1].position(drives[i1].joint_counts) \
            if config.joint_angle_source == 'joint_encoder' else None
        forces = None if config.tension_source != 'sensor' else [
            config.tensions[i].tension(drives[i].tension_raw) for i in (i1, i2)]
        qj, f, te, kj, seen = joint_state(config.model, theta[i1], theta[i2], forces, joint,
                                          q_last[j])
        q.append(qj)
        tension += f
        tau_e.append(te)
        k.append(kj)
        observable.append(seen)
    return theta, torque, q, tension, tau_e, k, observable


class RateEstimator:
    """Differenced and low-pass filtered rate of a sampled value (tau [s], 0 = raw)."""

    def __init__(self, tau: float):
        self.tau = tau
        self.last = None
        self.rate = 0.0

    def update(self, value: float, dt: float) -> float:
        if self.last is not None and dt > 0.0:
            raw = (value - self.last) / dt
            alpha = dt / (self.tau + dt)
            self.rate += alpha * (raw - self.rate)
        self.last = value
        return self.rate

    def reset(self):
        self.last = None
        self.rate = 0.0


def zeroed_axes(config, axes, counts, joint_counts=None, tensions_raw=None):
    """(motor axes, joint axes) zeroed from the counts read at configure, by
    ``zeroing.mode``: pose (the rig stands at zeroing.motor_positions), offsets
    (the configured zero counts stay) or tension (theta from the tensions at
    zeroing.joint_positions). Raises ValueError if a tendon is too slack for it."""
    v = config.values
    mode = v['zeroing.mode']
    q = v['zeroing.joint_positions']
    thetas = None
    if mode == 'pose':
        thetas = v['zeroing.motor_positions']
    elif mode == 'tension':
        forces = [t.tension(r) for t, r in zip(config.tensions, tensions_raw)]
        low = [i for i, f in enumerate(forces) if f < v['zeroing.min_tension']]
        if low:
            raise ValueError(f'tension zeroing: tension below {v["zeroing.min_tension"]} N on '
                             f'motors {low} ({[round(f, 2) for f in forces]} N)')
        thetas = [*zero_from_tensions(config.model, q[0], forces[0], forces[1]),
                  *zero_from_tensions(config.model, q[1], forces[2], forces[3])]
    if thetas is not None:
        axes = [a.zeroed(n, t) for a, n, t in zip(axes, counts, thetas)]
    joints = [None if a is None else a.zeroed(joint_counts[i], q[i // 2])
              for i, a in enumerate(config.joint_axes)]
    return axes, joints

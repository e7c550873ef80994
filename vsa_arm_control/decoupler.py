"""Position/stiffness decoupler (pure, no rclpy): (q_d, K_d, load) -> motor angles.

Eq. 15 as corrected in DESIGN.md section 2, per joint:

    th1 + th2 = (K_d - 2 b RJ^2) / (2 a Rs RJ^2)
    th1 - th2 = (2 RJ / Rs) (q_d + T / K_d)

where T is the torque the springs must supply at q_d (gravity, from the 2-link
model). Feasibility: at that equilibrium the tendons stretch by
Rs (th1 + th2) / 2 +- RJ T / K_d; both must stay >= 0 (taut, inside the
eq. 1 fit), the angle sum in [0, theta_sum_max] and the larger tension below
spring.max_tension. Those bounds make a stiffness interval per load.
"""

from dataclasses import dataclass
import math

import numpy as np

from .model import ArmParams, gravity_torques, mass_matrix, max_stretch, spring_force, \
    stiffness_from_sum, sum_from_stiffness

POLICIES = ('nearest', 'reject')

RATE_DT_MIN = 1e-3   # s, shortest interval theta_dot_d is differenced over

# Bits of the per-joint flags field on decoupler/status.
FLAG_STIFFNESS_ADJUSTED = 1   # requested K was outside the feasible interval
FLAG_INFEASIBLE = 2           # no K keeps both tendons taut under this load
FLAG_HOLDING = 4              # command timeout: holding the commanded position


def decouple(params: ArmParams, q_d, stiffness, load_torque=0.0):
    """Eq. 15: motor angles (th1, th2) [rad] for joint angle q_d [rad], K [N m/rad], T [N m]."""
    act = params.actuator
    theta_sum = sum_from_stiffness(params, stiffness)
    theta_diff = 2.0 * act.joint_pulley_radius / act.motor_pulley_radius * (
        q_d + load_torque / stiffness)
    return 0.5 * (theta_sum + theta_diff), 0.5 * (theta_sum - theta_diff)


def taut_stiffness_min(params: ArmParams, load_torque) -> float:
    """Smallest K [N m/rad] that keeps both tendons taut under load T.

    Rs S(K)/2 >= RJ |T| / K with S from eq. 12 gives K^2 - K0 K - 4 a RJ^3 |T| >= 0,
    K0 = 2 b RJ^2.
    """
    a, rj = params.spring.a, params.actuator.joint_pulley_radius
    k0 = params.stiffness_min
    return 0.5 * (k0 + math.sqrt(k0 * k0 + 16.0 * a * rj ** 3 * abs(load_torque)))


def tension_stiffness_interval(params: ArmParams, load_torque):
    """K interval [N m/rad] keeping the more loaded tendon below max_tension.

    The larger stretch (K - K0)/(4 a RJ^2) + RJ |T| / K <= dl_max is a quadratic
    in K: K^2 A - K (K0 A + dl_max) + RJ |T| <= 0 with A = 1 / (4 a RJ^2).
    Returns (nan, nan) if no K satisfies it.
    """
    a, rj = params.spring.a, params.actuator.joint_pulley_radius
    k0 = params.stiffness_min
    big_a = 1.0 / (4.0 * a * rj * rj)
    big_b = k0 * big_a + max_stretch(params.spring)
    big_c = rj * abs(load_torque)
    disc = big_b * big_b - 4.0 * big_a * big_c
    if disc < 0.0:
        return math.nan, math.nan
    root = math.sqrt(disc)
    return (big_b - root) / (2.0 * big_a), (big_b + root) / (2.0 * big_a)


def feasible_stiffness(params: ArmParams, load_torque):
    """(K_min, K_max) [N m/rad] feasible under load T; K_min > K_max if none is."""
    t_lo, t_hi = tension_stiffness_interval(params, load_torque)
    k_lo = taut_stiffness_min(params, load_torque)
    k_hi = params.stiffness_max
    if math.isnan(t_lo):
        return k_lo, -math.inf
    return max(k_lo, t_lo), min(k_hi, t_hi)


def nearest_feasible(stiffness, interval):
    """The policy 'nearest': K clipped into the interval; the stiffest bound if empty."""
    lo, hi = interval
    if lo > hi:
        return hi if math.isfinite(hi) else lo
    return min(max(stiffness, lo), hi)


def stiffness_rejection(params: ArmParams, stiffness, load_torque=None):
    """Reason a stiffness request is refused, or None if it is acceptable.

    Always checks the model's absolute range [K(0), K(theta_sum_max)]; with a
    load, checks the feasible interval for it too (policy 'reject').
    """
    if not isinstance(stiffness, (int, float)) or not math.isfinite(stiffness):
        return f'stiffness must be a finite number, got {stiffness!r}'
    k_min, k_max = params.stiffness_min, params.stiffness_max
    if not k_min <= stiffness <= k_max:
        return (f'stiffness {stiffness:g} N m/rad outside the model range '
                f'[{k_min:.4g}, {k_max:.4g}] N m/rad')
    if load_torque is not None:
        lo, hi = feasible_stiffness(params, load_torque)
        if not lo <= stiffness <= hi:
            return (f'stiffness {stiffness:g} N m/rad infeasible under the load torque '
                    f'{load_torque:.4g} N m: feasible [{lo:.4g}, {hi:.4g}] N m/rad')
    return None


def _slew_scalar(current, target, step):
    return current + min(max(target - current, -step), step)


def slew(current, target, max_rate, dt):
    """Move ``current`` toward ``target`` by at most max_rate * dt (elementwise)."""
    step = max_rate * dt
    return np.array([_slew_scalar(c, t, step)
                     for c, t in zip(np.atleast_1d(current), np.atleast_1d(target))])


@dataclass(frozen=True)
class DecouplerConfig:
    """Runtime settings of the decoupler (all changeable as ROS parameters)."""

    gravity_compensation: bool = True
    stiffness_policy: str = 'nearest'
    max_position_rate: float = 2.0          # rad/s, slew limit on q_d
    max_stiffness_rate: float = 10.0        # N m/rad/s, slew limit on K_d
    position_correction_gain: float = 0.0   # 1/s, outer integral on q error (0 = off)
    position_correction_limit: float = 0.2  # rad, clamp of that correction
    damping_ratio: float = 0.3              # target joint damping ratio (0 = passive only)

    def validate(self) -> list:
        """Problems as 'field: reason' strings (empty when valid)."""
        errors = []
        if self.stiffness_policy not in POLICIES:
            errors.append(f'stiffness_policy: must be one of {POLICIES}, '
                          f'got {self.stiffness_policy!r}')
        for name in ('max_position_rate', 'max_stiffness_rate'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                errors.append(f'{name}: must be a finite number > 0, got {v}')
        for name in ('position_correction_gain', 'position_correction_limit', 'damping_ratio'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                errors.append(f'{name}: must be a finite number >= 0, got {v}')
        return errors


@dataclass
class DecouplerOutput:
    """One update: motor targets (th1, th2 per joint, motors order) and status.

    Tuples of floats: the update runs at the control rate, and numpy on
    2-element arrays cost more than the arithmetic (73 -> 22 us per update).
    """

    theta: tuple                 # rad, (j0_m1, j0_m2, j1_m1, j1_m2)
    theta_rate: tuple            # rad/s, same order
    motor_load_torque: tuple     # N m, Rs F_i at the commanded equilibrium
    q_command: tuple             # rad, slewed q_d per joint (before correction)
    load_torque: tuple           # N m, T used per joint
    stiffness_effective: tuple   # N m/rad per joint
    stiffness_interval: tuple    # ((K_min, K_max), (K_min, K_max)) per joint
    flags: tuple = (0, 0)        # FLAG_* bits per joint


class Decoupler:
    """Stateful decoupler for the 2-DOF arm: slew limits, gravity feed-forward, eq. 15.

    Call ``reset`` with the measured state (so the first command holds the arm
    where it is), then ``update(dt, ...)`` at the control rate.
    """

    def __init__(self, params: ArmParams, config: DecouplerConfig = DecouplerConfig()):
        params.validate()
        problems = config.validate()
        if problems:
            raise ValueError('; '.join(problems))
        self.params = params
        self.config = config
        self.q_command = None            # rad per joint, slewed toward q_d
        self.stiffness_command = None    # N m/rad per joint, slewed toward K_d
        self.correction = (0.0, 0.0)     # rad per joint, outer position correction
        self._theta_prev = None

    @property
    def ready(self) -> bool:
        return self.q_command is not None

    def reset(self, q_measured, stiffness_measured):
        """Start from the measured joint angles [rad] and stiffness [N m/rad]: no jump."""
        lo, hi = self.params.stiffness_min, self.params.stiffness_max
        self.q_command = tuple(float(q) for q in q_measured)
        self.stiffness_command = tuple(min(max(float(k), lo), hi) for k in stiffness_measured)
        self.correction = (0.0, 0.0)
        self._theta_prev = None

    def load_torques(self, q):
        """Torque the springs must supply at q [N m] (gravity, if compensated)."""
        if not self.config.gravity_compensation:
            return (0.0, 0.0)
        return tuple(float(t) for t in gravity_torques(self.params, q[0], q[1]))

    def damping_shift(self, stiffness, q_measured, dq_measured):
        """Equilibrium shift [rad] that adds joint damping: -(D_add / K) q_dot.

        The springs then push K (q0 - q) - D_add q_dot: the link sees viscous
        damping D_add = 2 zeta sqrt(K M_jj(q)) - D_j on top of its own D_j
        (paper section V: damping handled by feed-forward only was the weak
        point). Needs the motor loops to be faster than the link mode.
        """
        zeta = self.config.damping_ratio
        if zeta <= 0.0 or dq_measured is None:
            return (0.0, 0.0)
        m = mass_matrix(self.params, q_measured[1])
        passive = (self.params.upper_arm.damping, self.params.forearm.damping)
        shift = []
        for j in range(2):
            added = max(2.0 * zeta * math.sqrt(stiffness[j] * m[j][j]) - passive[j], 0.0)
            shift.append(-added * dq_measured[j] / stiffness[j])
        return tuple(shift)

    def update(self, dt, q_target, stiffness_target, q_measured=None,
               dq_measured=None) -> DecouplerOutput:
        """Advance the slewed commands by dt [s] and decouple them into motor angles.

        q_measured [rad] feeds the optional position correction, and with
        dq_measured [rad/s] the damping injection.
        """
        if not self.ready:
            raise RuntimeError('Decoupler.update before reset')
        cfg, params = self.config, self.params
        q_step, k_step = cfg.max_position_rate * dt, cfg.max_stiffness_rate * dt
        self.q_command = q_cmd = tuple(
            _slew_scalar(c, float(t), q_step) for c, t in zip(self.q_command, q_target))
        self.stiffness_command = k_cmd = tuple(
            _slew_scalar(c, float(t), k_step) for c, t in zip(self.stiffness_command,
                                                               stiffness_target))
        if q_measured is not None and cfg.position_correction_gain > 0.0:
            limit, gain = cfg.position_correction_limit, cfg.position_correction_gain * dt
            self.correction = tuple(
                min(max(c + gain * (qc - float(qm)), -limit), limit)
                for c, qc, qm in zip(self.correction, q_cmd, q_measured))
        load = self.load_torques(q_cmd)
        intervals = tuple(feasible_stiffness(params, t) for t in load)
        k_eff = tuple(nearest_feasible(k, iv) for k, iv in zip(k_cmd, intervals))
        flags = tuple((FLAG_STIFFNESS_ADJUSTED if ke != kc else 0) | (FLAG_INFEASIBLE if lo > hi else 0)
                      for ke, kc, (lo, hi) in zip(k_eff, k_cmd, intervals))
        shift = (0.0, 0.0) if q_measured is None else \
            self.damping_shift(k_eff, q_measured, dq_measured)

        theta, motor_load = [], []
        rs, rj = params.actuator.motor_pulley_radius, params.actuator.joint_pulley_radius
        for j in range(2):
            k, t = k_eff[j], load[j]
            th1, th2 = decouple(params, q_cmd[j] + self.correction[j] + shift[j], k, t)
            theta += [th1, th2]
            # Spring stretch at the commanded equilibrium: Rs S/2 +- RJ T/K.
            half, arm = 0.5 * rs * (th1 + th2), rj * t / k
            motor_load += [rs * spring_force(params.spring, half + arm),
                           rs * spring_force(params.spring, half - arm)]
        # theta_dot_d: the difference of theta_d over at least RATE_DT_MIN. The
        # damping shift's part of it is phase lead the damping loop needs (without
        # it the loop goes unstable once delays grow); the floor keeps an update
        # right after another (a setpoint just after a tick, dt ~ 10 us) from
        # turning a small velocity change into a huge feed-forward.
        if self._theta_prev is None or dt <= 0.0:
            theta_rate = (0.0,) * 4
        else:
            h = max(dt, RATE_DT_MIN)
            theta_rate = tuple((a - b) / h for a, b in zip(theta, self._theta_prev))
        self._theta_prev = theta = tuple(theta)
        return DecouplerOutput(theta=theta, theta_rate=theta_rate,
                               motor_load_torque=tuple(motor_load), q_command=q_cmd,
                               load_torque=load, stiffness_effective=k_eff,
                               stiffness_interval=intervals, flags=flags)


def stiffness_of_motors(params: ArmParams, theta1, theta2):
    """Eq. 12 from motor angles, clipped to the model range [N m/rad]."""
    return float(np.clip(stiffness_from_sum(params, theta1 + theta2),
                         params.stiffness_min, params.stiffness_max))

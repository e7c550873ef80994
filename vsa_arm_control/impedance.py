"""The per-joint impedance law of the decoupler (pure, no rclpy; docs/control.md).

For joint j with stiffness K, link inertia M_jj, reference q_r and the torque
the springs must supply for it (load = tau_ff + T_i), the spring torque
commanded is

    tau_c = load - D_eff (q_dot - q_r'),     |tau_c| <= W_taut(K)

and the commanded equilibrium phi_d = q_r + tau_c / K, unless the whole spring
torque K (q_r - q) + tau_c would exceed what the motors hold, W_hold(K): then
the equilibrium yields to the link, phi_d = q +- W / K, and the reference
slips to where that is the whole spring torque, q_r = q + (+-W - tau_c) / K:
a push the motors cannot hold moves the reference with it (a slip clutch), and
once released the arm returns along a planned trajectory. The clutch torque W
starts at W_hold and, the longer the push lasts, gives way towards W_taut
(W = W_taut + g (W_hold - W_taut), g falling as exp(-t / yield_time) while a
push holds the spring torque beyond W_taut and recovering once it is back
inside): a long push does not leave the spring wound up to fling the arm back
on release. A push is what the load integral does not learn: an error beyond
INTEGRAL_ERROR_BAND or a joint outside its limits.
"""

import math

from .equilibrium import JointSprings
from .model import ArmParams, spring_force

INTEGRAL_MARGIN = 4.0      # T_I >= INTEGRAL_MARGIN M / D (Routh bound: T_I > M / D)
INTEGRAL_ERROR_BAND = 0.5  # rad, |q - q_r| beyond which the load integral waits
INTEGRAL_RATE_BAND = 0.5   # rad/s, |q_dot - q_r'| at which the load integral stops
INTEGRAL_SHIFT_RATE = 0.5  # rad/s, fastest equilibrium shift the load integral makes


def damping_limit(frequency_ratio: float) -> float:
    """Largest damping ratio the injection may aim for at omega_l / omega_m.

    The injected damping passes through the motor loops; the linear analysis
    of the cascade (tools/damping_design.py) gives the ratio that damps the
    slowest pole best: ~0.8 for a link mode far below the motor loop, falling
    about linearly to ~0.3 at half its bandwidth. Never below 0.1.
    """
    return max(0.8 - 1.1 * frequency_ratio, 0.1)


def injected_damping(k, m_jj, passive, zeta, motor_bandwidth) -> float:
    """D_inj [N m s/rad] = 2 zeta_j sqrt(K M_jj) - D, zeta_j bounded by damping_limit."""
    zeta_j = min(zeta, damping_limit(math.sqrt(k / m_jj) / motor_bandwidth))
    return max(2.0 * zeta_j * math.sqrt(k * m_jj) - passive, 0.0)


def equilibrium_acceleration_max(params: ArmParams, torque_reserve: float,
                                 motor_acceleration_limit: float = 0.0) -> float:
    """Fastest the commanded equilibrium may accelerate [rad/s^2]: the reserve fraction
    of the fastest the motors can accelerate (their torque over their inertia, or
    ``motor_acceleration_limit`` [rad/s^2] when lower and > 0: what the drives' target
    shaping allows), times Rs / RJ (the equilibrium moves by that much of the motor
    angle)."""
    act = params.actuator
    motor_max = act.motor_torque_limit / act.motor_inertia
    if motor_acceleration_limit > 0.0:
        motor_max = min(motor_max, motor_acceleration_limit)
    return torque_reserve * motor_max * act.motor_pulley_radius / act.joint_pulley_radius


def bounded_damping(d_inj, k, m_jj, e, de, phi_acc_max) -> float:
    """D_eff [N m s/rad]: D_inj, lowered when the oscillation's velocity amplitude A =
    sqrt(e'^2 + (K / M) e^2) would make the damping torque exceed M_jj phi''_max, what
    the motors can follow at the link's frequency. A comes from the oscillation's
    energy, not its phase, so the command stays sinusoidal and D_eff >= 0."""
    envelope = math.sqrt(de * de + k / m_jj * e * e)
    tau_max = m_jj * phi_acc_max
    return d_inj if d_inj * envelope <= tau_max else tau_max / envelope


def spring_command(springs: JointSprings, k, q, q_r, commanded, give=1.0):
    """(tau_s, phi_d, saturated, q_slip): the spring torque [N m] and equilibrium [rad]
    the motors are asked for, from the commanded torque, within the tension windows of
    ``springs`` (its dl_min and dl_max); q_slip [rad] is where the reference slips to
    when the spring torque would exceed the clutch torque (``give`` in [0, 1] of the way
    from W_taut to W_hold), else None."""
    w_taut, w_hold = springs.windows(k)
    w_taut = max(w_taut, 0.0)
    tau_c = min(max(commanded, -w_taut), w_taut)
    w_hold = max(w_hold, 0.0)
    w_hold = min(w_taut, w_hold) + give * max(w_hold - w_taut, 0.0)
    total = k * (q_r - q) + tau_c
    if abs(total) > w_hold:
        tau_s = math.copysign(w_hold, total)
        return tau_s, q + tau_s / k, True, q + (tau_s - tau_c) / k
    return total, q_r + tau_c / k, tau_c != commanded, None


def clutch_give(give, beyond_taut, dt, yield_time) -> float:
    """The clutch's g in [0, 1] after dt [s]: falling as exp(-t / yield_time) while the
    spring torque is beyond the taut window (a tendon below its minimum tension), coming
    back at the same rate once it is inside (yield_time 0: g = 0 beyond it)."""
    if give == 1.0 and not beyond_taut:
        return 1.0
    decay = math.exp(-dt / yield_time) if yield_time > 0.0 else 0.0
    return give * decay if beyond_taut else 1.0 - (1.0 - give) * decay


def load_integral_rate(k, e, de, inside_limits, m_jj, damping_total, integral_time):
    """dT_i/dt [N m/s] of the load estimate: K (q_r - q) / T_I with T_I >= 4 M / D_total
    (well inside the Routh bound M / D of M s^3 + D s^2 + K s + K / T_I), fading out
    as |q_dot - q_r'| reaches INTEGRAL_RATE_BAND (it learns a load, not a swing),
    zero beyond INTEGRAL_ERROR_BAND or outside the joint limits (a push or an end
    stop is not a load), and never moving the equilibrium faster than
    INTEGRAL_SHIFT_RATE (so the motors follow it without saturating)."""
    if integral_time <= 0.0 or not inside_limits or abs(e) > INTEGRAL_ERROR_BAND:
        return 0.0
    weight = max(0.0, 1.0 - abs(de) / INTEGRAL_RATE_BAND)
    t_i = max(integral_time, INTEGRAL_MARGIN * m_jj / damping_total)
    rate = -weight * k * e / t_i
    return min(max(rate, -INTEGRAL_SHIFT_RATE * k), INTEGRAL_SHIFT_RATE * k)


def motor_feedforward(springs: JointSprings, k, tau_s, sigma_acc, q_acc, theta_rates):
    """Feed-forward torque [N m] for the joint's two motors: the spring load Rs F_i at
    the commanded equilibrium + J theta_i'' + D_m theta_i' (theta_i'' = sigma''/2 +-
    (RJ / Rs) q_r'', theta_rates the two motors' setpoint velocities [rad/s])."""
    act, spring = springs.params.actuator, springs.params.spring
    rs, rj = act.motor_pulley_radius, act.joint_pulley_radius
    half, arm = springs.half_stretch(k), rj * tau_s / k
    half_acc, q_part = 0.5 * sigma_acc, (rj / rs) * q_acc
    j_m, d_m = act.motor_inertia, act.motor_damping
    return (rs * spring_force(spring, half + arm) + j_m * (half_acc + q_part)
            + d_m * theta_rates[0],
            rs * spring_force(spring, half - arm) + j_m * (half_acc - q_part)
            + d_m * theta_rates[1])

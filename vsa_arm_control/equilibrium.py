"""Motor angles for a joint equilibrium and stiffness, and the feasible set (pure).

Eq. 15 (typos fixed), per joint: to hold the joint at q_d with stiffness K
while the springs supply the torque T,

    th1 + th2 = (K - 2 b RJ^2) / (2 a Rs RJ^2)          (eq. 12 inverted)
    th1 - th2 = (2 RJ / Rs) (q_d + T / K)                (eqs. 13-14)

At that equilibrium the tendons stretch by Rs (th1 + th2)/2 +- RJ T / K. It is
feasible when the less loaded tendon keeps a minimum stretch dl_min >= 0 (a
minimum tension: taut, inside the eq. 1 fit, with margin), the more loaded
one stays below the tension limit, and th1 + th2 stays in [0, theta_sum_max].
For a given K those bounds are a window |T| <= W(K); for a given T they are
a stiffness interval. ``JointSprings`` holds these for one ArmParams and one
pair of margins (dl_min, dl_max), its constant factors worked out once: the
control loop's form of the functions below, with the same results.
"""

import math

from .model import ArmParams, max_stretch, spring_stretch, sum_from_stiffness


class JointSprings:
    """Eqs. 12 and 15 and the feasible set of a joint's springs, for one ArmParams with
    the margins dl_min (the less loaded tendon's least stretch [m]) and dl_max (the more
    loaded one's largest [m], default the tension limit)."""

    def __init__(self, params: ArmParams, dl_min=0.0, dl_max=None):
        s, act = params.spring, params.actuator
        a, rj, rs = s.a, act.joint_pulley_radius, act.motor_pulley_radius
        self.params, self.dl_min = params, dl_min
        self.dl_max = max_stretch(s) if dl_max is None else dl_max
        self.joint_pulley_radius = rj
        self.stiffness_min, self.stiffness_max = params.stiffness_min, params.stiffness_max
        self._stretch_per_stiffness = 4.0 * a * rj * rj          # half_stretch
        # taut_stiffness_min: K = (B + sqrt(B^2 + C |T|)) / 2
        self._taut_b = params.stiffness_min + 4.0 * a * rj * rj * dl_min
        self._taut_b2 = self._taut_b * self._taut_b
        self._taut_c = 16.0 * a * rj ** 3
        # tension_stiffness_interval: K = (B -+ sqrt(B^2 - C |T|)) / (2 A)
        big_a = 1.0 / (4.0 * a * rj * rj)
        self._tension_b = params.stiffness_min * big_a + self.dl_max
        self._tension_b2 = self._tension_b * self._tension_b
        self._tension_c = 4.0 * big_a * rj
        self._tension_2a = 2.0 * big_a
        # decouple: th1 + th2 = (K - K0) / (2 a Rs RJ^2), th1 - th2 = (2 RJ / Rs) q_d
        rj2 = rj ** 2
        self._k0 = 2.0 * s.b * rj2
        self._sum_per_stiffness = 2.0 * s.a * rs * rj2
        self._diff_per_angle = 2.0 * rj / rs

    def half_stretch(self, stiffness):
        """Rs (th1 + th2) / 2 [m] at K [N m/rad] (``half_stretch``)."""
        return (stiffness - self.stiffness_min) / self._stretch_per_stiffness

    def windows(self, stiffness):
        """(W_taut, W_hold) [N m] at K: ``taut_window`` with dl_min and
        ``tension_window`` with dl_max (either < 0 if none)."""
        half, rj = self.half_stretch(stiffness), self.joint_pulley_radius
        return stiffness * (half - self.dl_min) / rj, stiffness * (self.dl_max - half) / rj

    def taut_window(self, stiffness):
        """``taut_window`` with dl_min [N m]."""
        return stiffness * (self.half_stretch(stiffness) - self.dl_min) / self.joint_pulley_radius

    def interval(self, load_torque):
        """(K_min, K_max) [N m/rad] feasible under T [N m] (``feasible_stiffness``)."""
        t = abs(load_torque)
        k_lo = 0.5 * (self._taut_b + math.sqrt(self._taut_b2 + self._taut_c * t))
        disc = self._tension_b2 - self._tension_c * t
        if not disc >= 0.0:
            return k_lo, -math.inf
        root = math.sqrt(disc)
        return max(k_lo, (self._tension_b - root) / self._tension_2a), \
            min(self.stiffness_max, (self._tension_b + root) / self._tension_2a)

    def motor_angles(self, q_d, stiffness):
        """Eq. 15 with T = 0: (th1, th2) [rad] for q_d [rad] and K [N m/rad] (``decouple``)."""
        theta_sum = (stiffness - self._k0) / self._sum_per_stiffness
        theta_diff = self._diff_per_angle * q_d
        return 0.5 * (theta_sum + theta_diff), 0.5 * (theta_sum - theta_diff)


def decouple(params: ArmParams, q_d, stiffness, load_torque=0.0):
    """Eq. 15: (th1, th2) [rad] for joint angle q_d [rad], K [N m/rad], torque T [N m]."""
    act = params.actuator
    theta_sum = sum_from_stiffness(params, stiffness)
    theta_diff = 2.0 * act.joint_pulley_radius / act.motor_pulley_radius * (
        q_d + load_torque / stiffness)
    return 0.5 * (theta_sum + theta_diff), 0.5 * (theta_sum - theta_diff)


def min_stretch(params: ArmParams, min_tension: float) -> float:
    """Stretch [m] of the least loaded tendon for a minimum tension [N] (>= 0: taut)."""
    return max(spring_stretch(params.spring, float(min_tension)), 0.0)


def max_tension(params: ArmParams, torque_reserve: float = 0.0) -> float:
    """Largest tension [N] a tendon may carry: the spring's limit, and what the motor
    holds statically with ``torque_reserve`` (a fraction) of its torque left for motion."""
    act = params.actuator
    held = (1.0 - torque_reserve) * act.motor_torque_limit / act.motor_pulley_radius
    return min(params.spring.max_tension, held)


def half_stretch(params: ArmParams, stiffness):
    """Rs (th1 + th2) / 2 [m]: each tendon's stretch with no torque, eq. 12 inverted."""
    a, rj = params.spring.a, params.actuator.joint_pulley_radius
    return (stiffness - params.stiffness_min) / (4.0 * a * rj * rj)


def taut_window(params: ArmParams, stiffness, dl_min=0.0) -> float:
    """Largest |T| [N m] the springs supply at K [N m/rad] with the less loaded tendon
    still stretched >= dl_min [m] (taut with margin); < 0 if none."""
    rj = params.actuator.joint_pulley_radius
    return stiffness * (half_stretch(params, stiffness) - dl_min) / rj


def tension_window(params: ArmParams, stiffness, dl_max=None) -> float:
    """Largest |T| [N m] at K [N m/rad] with the more loaded tendon stretched <= dl_max
    [m] (below the tension limit); < 0 if none."""
    rj = params.actuator.joint_pulley_radius
    dl_max = max_stretch(params.spring) if dl_max is None else dl_max
    return stiffness * (dl_max - half_stretch(params, stiffness)) / rj


def taut_stiffness_min(params: ArmParams, load_torque, dl_min=0.0) -> float:
    """Smallest K [N m/rad] keeping the less loaded tendon stretched >= dl_min under T.

    (K - K0)/(4 a RJ^2) - RJ |T| / K >= dl_min, K0 = 2 b RJ^2, is
    K^2 - (K0 + 4 a RJ^2 dl_min) K - 4 a RJ^3 |T| >= 0.
    """
    a, rj = params.spring.a, params.actuator.joint_pulley_radius
    big_b = params.stiffness_min + 4.0 * a * rj * rj * dl_min
    return 0.5 * (big_b + math.sqrt(big_b * big_b + 16.0 * a * rj ** 3 * abs(load_torque)))


def tension_stiffness_interval(params: ArmParams, load_torque, dl_max=None):
    """K interval [N m/rad] keeping the more loaded tendon stretched <= dl_max [m].

    (K - K0)/(4 a RJ^2) + RJ |T| / K <= dl_max is a quadratic in K:
    K^2 A - K (K0 A + dl_max) + RJ |T| <= 0 with A = 1 / (4 a RJ^2).
    Returns (nan, nan) if no K satisfies it.
    """
    a, rj = params.spring.a, params.actuator.joint_pulley_radius
    dl_max = max_stretch(params.spring) if dl_max is None else dl_max
    big_a = 1.0 / (4.0 * a * rj * rj)
    big_b = params.stiffness_min * big_a + dl_max
    disc = big_b * big_b - 4.0 * big_a * rj * abs(load_torque)
    if disc < 0.0:
        return math.nan, math.nan
    root = math.sqrt(disc)
    return (big_b - root) / (2.0 * big_a), (big_b + root) / (2.0 * big_a)


def feasible_stiffness(params: ArmParams, load_torque, dl_min=0.0, dl_max=None):
    """(K_min, K_max) [N m/rad] feasible under T; K_min > K_max if none is."""
    t_lo, t_hi = tension_stiffness_interval(params, load_torque, dl_max)
    k_lo = taut_stiffness_min(params, load_torque, dl_min)
    if math.isnan(t_lo):
        return k_lo, -math.inf
    return max(k_lo, t_lo), min(params.stiffness_max, t_hi)


def nearest_feasible(stiffness, interval):
    """Policy 'nearest': K clipped into the interval; the stiffest bound if it is empty."""
    lo, hi = interval
    if lo > hi:
        return hi if math.isfinite(hi) else lo
    return min(max(stiffness, lo), hi)


def stiffness_rejection(params: ArmParams, stiffness, interval=None):
    """Reason a stiffness request [N m/rad] is refused, or None if acceptable.

    Always the model's range [K(0), K(theta_sum_max)] (eq. 12); with an
    interval (policy 'reject'), that interval too.
    """
    if not isinstance(stiffness, (int, float)) or not math.isfinite(stiffness):
        return f'stiffness must be a finite number, got {stiffness!r}'
    k_min, k_max = params.stiffness_min, params.stiffness_max
    if not k_min <= stiffness <= k_max:
        return (f'stiffness {stiffness:g} N m/rad outside the model range '
                f'[{k_min:.4g}, {k_max:.4g}] N m/rad')
    if interval is not None and not interval[0] <= stiffness <= interval[1]:
        return (f'stiffness {stiffness:g} N m/rad infeasible under the present load: '
                f'feasible [{interval[0]:.4g}, {interval[1]:.4g}] N m/rad')
    return None


def stiffness_of_motors(params: ArmParams, theta1, theta2) -> float:
    """Eq. 12 from motor angles [rad], clipped to the model range [N m/rad]."""
    k = params.stiffness_min + 2.0 * params.spring.a * params.actuator.motor_pulley_radius * \
        params.actuator.joint_pulley_radius ** 2 * (theta1 + theta2)
    return min(max(k, params.stiffness_min), params.stiffness_max)

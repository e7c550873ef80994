"""The decoupler's behaviour (pure, no rclpy): (q_d, K_d) per joint -> motor setpoints.

Per update, at time t [s], with the measured joint angles q and rates q_dot:

1. Reference. Each accepted setpoint starts a jerk-limited, time-synchronised
   trajectory of q and K (vsa_arm_control.trajectory) from where the
   reference is; it gives q_r, q_r', q_r'' and K_r, K_r', K_r''.
2. Feed-forward. The springs must supply tau_ff = M(q_r) q_r'' + c(q_r, q_r')
   + D q_r' + G(q_r) (model.inverse_dynamics; gravity on both joints) plus
   the integral load estimate T_i.
3. Stiffness. The K used is K_r moved into the interval that keeps both
   tendons at >= min_tension and below the tension the motor holds
   (equilibrium.feasible_stiffness) under tau_ff + T_i (policy 'nearest').
4. The impedance law. The spring torque demanded of joint j is
       tau_s = K (q_r - q) + tau_ff + T_i - D_inj (q_dot - q_r'),
   clipped to the window |tau_s| <= W(K) that keeps both tendons taut with
   margin (equilibrium.torque_window). With the motors on target the link
   error e = q - q_r then obeys M e'' + (D + D_inj) e' + K e = T_i - load:
   the springs' stiffness K, damping ratio zeta. D_inj = 2 zeta_j sqrt(K M_jj) - D
   with zeta_j <= damping_limit(omega_l / omega_m): the injection acts
   through the motor loops (bandwidth omega_m), and a link mode omega_l =
   sqrt(K / M_jj) near it can only take less (docs/control.md: the design
   and its stability argument).
5. Load integral: T_i' = K (q_r - q) / T_I while the window is not
   saturated, clamped to +-load_integral_limit: an unknown constant load is
   rejected without windup.
6. Eq. 15 with q_d = q + tau_s / K and T = 0 gives the motor angles; their
   rates are differenced, their accelerations follow the reference; the
   motor feed-forward torque is Rs F_i (the spring load at the commanded
   equilibrium) + J theta_i'' + D_m theta_i'.

Setpoints outside the joint limits (model.limits) are refused; with
``setpoint_timeout`` > 0 the reference holds where it is when setpoints stop.

Collision reflex: given the measured spring torque tau_E, each update feeds
a momentum observer and a collision monitor (collision.CollisionReflex,
``config.collision``); on detection the reaction applies at once: soften
(step 3 uses the lower end of the feasible interval), hold (the reference
freezes at the measured q), halt (hold, and setpoints are refused until
``rearm``), none (report only). Events go to ``collision.events``.
"""

from dataclasses import replace
from typing import NamedTuple

from .arm_dynamics import ArmDynamics
from .collision import CollisionReflex
from .decoupler_config import CONFIG_SCHEMA, INPUT_RANGES, POLICIES, DecouplerConfig  # noqa: F401
from .equilibrium import JointSprings, max_tension, min_stretch, nearest_feasible, \
    stiffness_of_motors
from .impedance import INTEGRAL_ERROR_BAND, bounded_damping, clutch_give, \
    equilibrium_acceleration_max, injected_damping, load_integral_rate, motor_feedforward, \
    spring_command
from .inputs import MOTOR_SETPOINT_RATE
from .model import ArmParams, spring_force, spring_stretch
from .trajectory import Reference

RATE_DT_MIN = 1e-3   # s, shortest interval theta_dot_d is differenced over
EQUILIBRIUM_MARGIN = 0.5   # rad, how far the commanded equilibrium may lie beyond a limit

# Bits of the per-joint flags field on decoupler/status.
FLAG_STIFFNESS_ADJUSTED = 1   # requested K was outside the feasible interval
FLAG_INFEASIBLE = 2           # no K keeps both tendons taut under this load
FLAG_HOLDING = 4              # setpoint timeout: holding the commanded position
FLAG_SATURATED = 8            # the spring torque demand hit the taut window
FLAG_COLLISION = 16           # a collision was detected, not re-armed yet
STATUS_FIELDS = ('q_command', 'stiffness_requested', 'stiffness_effective',
                 'stiffness_min', 'stiffness_max', 'flags', 'tension_margin', 'load_estimate')


class MotorTargets(NamedTuple):
    """One update's output, motors order (j0_m1, j0_m2, j1_m1, j1_m2), SI."""

    theta: tuple          # rad, theta_d
    theta_rate: tuple     # rad/s, theta_dot_d
    effort: tuple         # N m, feed-forward torque: Rs F + J theta_ddot_d + D_m theta_dot_d


class JointStatus(NamedTuple):
    """What decoupler/status reports per joint (STATUS_FIELDS order)."""

    q_command: float            # rad, the reference q_r
    stiffness_requested: float  # N m/rad, K_d
    stiffness_effective: float  # N m/rad, K used
    stiffness_min: float        # N m/rad, feasible interval under the present load
    stiffness_max: float
    flags: int                  # FLAG_* bits
    tension_margin: float       # N, least tendon tension at the commanded equilibrium - min
    load_estimate: float        # N m, the integral load estimate T_i
    stiffness_aimed: float = 0.0  # N m/rad, where K is going (K_d, or what the load needs)


class Decoupler:
    """Setpoints in, motor setpoints out; call ``start`` with the measured state first."""

    def __init__(self, params: ArmParams, config: DecouplerConfig = DecouplerConfig()):
        params.validate()
        self.params = params
        self.config = config
        self.reference = None
        self._pending_setpoint = None     # (q_target, velocity) received before start
        self.stiffness_requested = None
        self.load_estimate = [0.0, 0.0]
        self.holding = False
        self._stiffness_raise = [0.0, 0.0]   # N m/rad, K used above the reference's
        self._k_reference = [None, None]     # N m/rad, the reference's K last update
        self._give = [1.0, 1.0]              # clutch g per joint (impedance.clutch_give)
        self._inertial = None                # N m, low-passed inertial feed-forward
        self._intervals = [None, None]       # feasible K interval per joint, last update
        self.problems = []                   # (key, text) for the node to log
        self._last_setpoint_t = None
        self._last_t = None
        self._theta_prev = None
        self._t_prev = None
        self.collision = CollisionReflex(params, config.collision)
        self._derive()

    def _derive(self):
        """Work out once what the update needs from the parameters and the config alone."""
        p, cfg, rj = self.params, self.config, self.params.actuator.joint_pulley_radius
        self._springs = JointSprings(p, min_stretch(p, cfg.min_tension), spring_stretch(
            p.spring, max_tension(p, cfg.motor_torque_reserve)))
        self._body = ArmDynamics(p)
        (m11, _), (_, m22) = self._body.mass_matrix(0.0)
        self._inertia_max = (m11, m22)       # kg m^2, M_jj at q2 = 0 (the largest)
        self._phi_acc_max = equilibrium_acceleration_max(p, cfg.motor_torque_reserve,
                                                         cfg.motor_acceleration_limit)
        # sigma'' = K'' / (2 a Rs RJ^2), eq. 12
        self._stiffness_per_sum = 2.0 * p.spring.a * p.actuator.motor_pulley_radius * rj * rj

    @property
    def started(self) -> bool:
        return self.reference is not None

    def start(self, t, q_measured, theta_measured):
        """Start from the measured q [rad] at the stiffness the motors give (eq. 12), so
        nothing jumps; then move K to the requested K_d (if set) at the measured q."""
        th = theta_measured
        k = [stiffness_of_motors(self.params, th[0], th[1]),
             stiffness_of_motors(self.params, th[2], th[3])]
        self.reference = Reference(self.config.limits, t, q_measured, k)
        self.load_estimate = [0.0, 0.0]
        self._last_t = t
        if self.stiffness_requested is None:
            self.stiffness_requested = list(k)
        else:
            self._replan(t, list(q_measured), None)
        pending, self._pending_setpoint = self._pending_setpoint, None
        if pending is not None:
            target = [q if p is None else p for q, p in zip(q_measured, pending[0])]
            self.set_joint_setpoint(t, target, None)

    def configure(self, config: DecouplerConfig, t=None):
        """New settings; a running reference re-plans under the new limits. New
        collision settings re-arm the reflex."""
        if config.collision != self.config.collision:
            self.collision = CollisionReflex(self.params, config.collision)
        self.config = config
        self._derive()
        if self.started:
            self.reference.limits = config.limits
            if t is not None:
                self._replan(t, self.reference.target[:2], None)

    # --- setpoints -------------------------------------------------------------

    def setpoint_rejection(self, positions: dict, joints) -> str:
        """Why a joint setpoint {joint: q [rad]} is refused (joint limits, a collision
        halt), or None."""
        if self.collision.halted:
            return 'halted after a collision: setpoints are refused until re-armed'
        lim = self.params.limits
        for j, joint in enumerate(joints):
            q = positions.get(joint)
            if q is not None and not lim.lower[j] <= q <= lim.upper[j]:
                return (f'{joint} {q:g} rad outside the joint limits '
                        f'[{lim.lower[j]:g}, {lim.upper[j]:g}] rad')
        return None

    def set_joint_setpoint(self, t, q_target, velocity=None):
        """Plan to q_target [rad] per joint (None = keep that joint's target). Before
        ``start`` the newest one is kept and planned to from the measured start."""
        if not self.started:
            self._pending_setpoint = (list(q_target), velocity)
            return
        target = [old if new is None else float(new)
                  for old, new in zip(self.reference.target[:2], q_target)]
        self.holding = False
        self._last_setpoint_t = t
        self._replan(t, target, velocity)

    def set_stiffness(self, t, stiffness):
        """Plan to K_d [N m/rad] per joint (None = keep)."""
        self.stiffness_requested = [old if new is None else float(new)
                                    for old, new in zip(self.stiffness_requested, stiffness)]
        if self.started:
            self._replan(t, self.reference.target[:2], None)

    def _replan(self, t, q_target, velocity, moved=None):
        (q_now, _, _), (k_now, _) = self.reference.sample(t)
        # A move to a new position raises K along its path before it starts; a stream
        # (setpoints with a velocity) keeps K_d and relies on the raise in update().
        streaming = velocity is not None and any(velocity)
        k_path = self.stiffness_requested if streaming else self.path_stiffness(q_now, q_target)
        k_target = [max(k, k_min) for k, k_min in zip(self.stiffness_requested, k_path)]
        limits = self.motion_limits([min(a, b) for a, b in zip(k_now, k_target)])
        if not self.reference.set_target(t, q_target, k_target, velocity, limits, moved):
            self.problems.append(('plan', f'no trajectory to q = {list(q_target)} rad, K = '
                                  f'{[round(k, 3) for k in k_target]} N m/rad within the '
                                  'limits; the previous plan goes on'))

    def motion_limits(self, stiffness):
        """The configured limits, with each joint's acceleration and jerk lowered to what
        its springs at K [N m/rad] can follow: the feed-forward deflection M a / K stays
        within deflection_budget, and M j / K (the motor velocity it asks) within
        deflection_budget / jerk_time."""
        lim, cfg, m_max = self.config.limits, self.config, self._inertia_max
        acc = tuple(min(a, cfg.deflection_budget * k / m)
                    for a, k, m in zip(lim.acceleration, stiffness, m_max))
        jerk = tuple(min(j, cfg.deflection_budget * k / (m * cfg.jerk_time))
                     for j, k, m in zip(lim.jerk, stiffness, m_max))
        return replace(lim, acceleration=acc, jerk=jerk)

    def _give_back_path_stiffness(self, t):
        """Once at the target, lower a K the path needed above K_d to what the target needs."""
        if not self.reference.done(t):
            return
        n = len(self.stiffness_requested)
        target = self.reference.target
        if not any([k > kd + 1e-6 for k, kd in zip(target[n:], self.stiffness_requested)]):
            return          # nothing above K_d to give back
        need = self.path_stiffness(target[:n], target[:n], samples=1)
        if any(k > max(kd, kn) + 1e-6 for k, kd, kn in
               zip(target[n:], self.stiffness_requested, need)):
            self._replan(t, list(target[:n]), None)

    def path_stiffness(self, q_from, q_to, samples=9):
        """Least K [N m/rad] per joint feasible under gravity (and the load estimate) all
        along the straight joint-space path: the reference raises K before it moves."""
        gravity = self._body.gravity if self.config.gravity_compensation else None
        need = [self.params.stiffness_min] * 2
        for i in range(samples):
            a = i / max(samples - 1, 1)
            g = gravity(*(f + a * (t - f) for f, t in zip(q_from, q_to))) if gravity \
                else (0.0, 0.0)
            for j in range(2):
                need[j] = max(need[j], self.feasible_interval(g[j] + self.load_estimate[j])[0])
        return need

    def _check_timeout(self, t):
        timeout = self.config.setpoint_timeout
        if timeout > 0.0 and self._last_setpoint_t is not None and not self.holding \
                and t - self._last_setpoint_t > timeout:
            self.holding = True
            (q_r, _, _), _ = self.reference.sample(t)
            self._replan(t, q_r, None)
            return True
        return False

    # --- the update ----------------------------------------------------------

    def load_torque(self, t, q_r, dq_r, dt=0.0):
        """tau_ff [N m] per joint for the reference motion at time t [s] (step 2, no T_i).

        The inertial part (M q_r'' + c) is low-passed over feedforward_filter_time,
        taken from the reference that far ahead so that it does not lag: through a
        soft spring it asks the motors for M q_r''' / K, and the jerk of a re-planned
        reference can jump (a stream re-plans on every sample).
        """
        cfg, body = self.config, self._body
        d0, d1 = body.damping
        g0, g1 = body.gravity(q_r[0], q_r[1]) if cfg.gravity_compensation else (0.0, 0.0)
        static = (d0 * dq_r[0] + g0, d1 * dq_r[1] + g1)
        if not cfg.inertia_feedforward:
            return static
        tau_f = cfg.feedforward_filter_time
        pos, vel, acc = self.reference.sample_axes(t + tau_f)
        full, g = body.inverse_dynamics_and_gravity(pos[:2], vel[:2], acc[:2])
        new = (full[0] - g[0] - d0 * vel[0], full[1] - g[1] - d1 * vel[1])
        old = self._inertial
        if old is not None and tau_f > 0.0:
            a = dt / (tau_f + dt)
            new = (old[0] + a * (new[0] - old[0]), old[1] + a * (new[1] - old[1]))
        self._inertial = new
        return (static[0] + new[0], static[1] + new[1])

    def present_interval(self, joint):
        """The feasible K interval [N m/rad] of a joint at the last update (model range
        before the first)."""
        return self._intervals[joint] or (self.params.stiffness_min, self.params.stiffness_max)

    def feasible_interval(self, load):
        """(K_min, K_max) [N m/rad] for a spring torque load [N m] under the margins."""
        return self._springs.interval(abs(load) + self.config.torque_margin)

    def rearm(self, t) -> str:
        """End a collision reaction on request (its stiffness comes back rate-limited)."""
        return self.collision.rearm(t)

    def _collision_check(self, t, q, dq, tau_e, stamp):
        event = self.collision.update(t if stamp is None else stamp, q, dq, tau_e)
        if event is not None and event.reaction in ('hold', 'halt', 'retract'):
            (_, _, _), (k_now, _) = self.reference.sample(t)
            self.reference = Reference(self.config.limits, t, q, k_now)
            if event.reaction == 'retract':
                self.reference.set_target(t, self.collision.monitor.reaction.hold_position,
                                          k_now)

    def update(self, t, q, dq, tau_e=None, stamp=None):
        """One update at time t [s] with measured q [rad], q_dot [rad/s].

        ``tau_e``: the measured spring torque per joint [N m] of that sample, for
        the collision reflex (None: no detection), ``stamp`` [s] the sample's
        time (default t; a repeated stamp is not a new sample for the observer).
        Returns (MotorTargets, (JointStatus, JointStatus), timed_out) where
        timed_out is True on the update that started a setpoint-timeout hold.
        """
        if not self.started:
            raise RuntimeError('Decoupler.update before start')
        cfg, springs = self.config, self._springs
        dt = 0.0 if self._last_t is None else max(t - self._last_t, 0.0)
        self._last_t = t
        if tau_e is not None:
            self._collision_check(t, q, dq, tau_e, stamp)
        collision = self.collision
        collided = collision.collided
        timed_out = self._check_timeout(t)
        self._give_back_path_stiffness(t)
        pos, vel, acc = self.reference.sample_axes(t)
        q_r, dq_r, ddq_r, k_r, k_acc = pos[:2], vel[:2], acc[:2], pos[2:], acc[2:]
        tau_ff = self.load_torque(t, q_r, dq_r, dt)
        (m11, _), (_, m22) = self._body.mass_matrix(q[1])
        lower, upper = self.params.limits.lower, self.params.limits.upper
        passive, target, give = self._body.damping, self.reference.target, self._give
        estimate, requested = self.load_estimate, self.stiffness_requested
        bound = cfg.load_integral_limit
        theta, status, springs_used, slips = [], [], [], {}
        for j, m_jj in enumerate((m11, m22)):
            load = tau_ff[j] + estimate[j]
            k, interval = self._stiffness(j, k_r[j], load, dt)
            k = collision.stiffness(j, k, interval[0], cfg.limits.stiffness_rate[j], dt)
            e, de = q[j] - q_r[j], dq[j] - dq_r[j]
            d_inj = injected_damping(k, m_jj, passive[j], cfg.damping_ratio,
                                     cfg.motor_bandwidth)
            d_eff = bounded_damping(d_inj, k, m_jj, e, de, self._phi_acc_max)
            tau_s, phi_d, saturated, q_slip = spring_command(
                springs, k, q[j], q_r[j], load - d_eff * de, give[j])
            if q_slip is not None:
                slips[j] = q_slip
            inside = lower[j] <= q[j] <= upper[j]
            # A push (not a load the integral learns: beyond its error band or the
            # limits) that takes a tendon below its minimum tension is given way to.
            pushed = (abs(e) > INTEGRAL_ERROR_BAND or not inside) and \
                abs(tau_s) > springs.taut_window(k) + 1e-9
            give[j] = clutch_give(give[j], pushed, dt, cfg.yield_time)
            rate = load_integral_rate(k, e, de, inside, m_jj, passive[j] + d_eff,
                                      cfg.load_integral_time)
            estimate[j] = min(max(estimate[j] + dt * rate, -bound), bound)
            # The equilibrium never leaves the joint range by more than the end stops
            # could let the arm be pushed: the motor targets stay bounded whatever q does.
            phi_d = min(max(phi_d, lower[j] - EQUILIBRIUM_MARGIN), upper[j] + EQUILIBRIUM_MARGIN)
            theta += springs.motor_angles(phi_d, k)
            springs_used.append((k, tau_s, k_acc[j] / self._stiffness_per_sum))
            # Adjusted: the K aimed for (the reference's target, or a raise on top of the
            # reference) is not K_d; a ramp towards K_d is not an adjustment.
            k_target = target[2 + j]
            adjusted = self._stiffness_raise[j] > 1e-9 or abs(k_target - requested[j]) > 1e-9
            flags = (FLAG_STIFFNESS_ADJUSTED if adjusted else 0) | \
                (FLAG_INFEASIBLE if interval[0] > interval[1] else 0) | \
                (FLAG_HOLDING if self.holding else 0) | (FLAG_SATURATED if saturated else 0) | \
                (FLAG_COLLISION if collided else 0)
            least = spring_force(springs.params.spring, springs.half_stretch(k)
                                 - springs.joint_pulley_radius * abs(load) / k)
            status.append(JointStatus(q_r[j], requested[j], k, interval[0], interval[1], flags,
                                      least - cfg.min_tension, estimate[j],
                                      max(k_target, k)))
        if slips:
            # Pushed beyond what the motors hold: the reference moves with the arm and
            # plans back to the target from there (impedance.spring_command).
            self._replan(t, self.reference.target[:2], None, slips)
        # theta_dot_d: differenced over at least RATE_DT_MIN (an update right after
        # another must not turn a small change into a huge velocity feed-forward).
        if self._theta_prev is None:
            theta_rate = (0.0,) * 4
        else:
            # ... and clipped to the motor's top speed (MOTOR_SETPOINT_RATE, what the PIDs
            # accept): a jump of the equilibrium (the arm moved while no loop ran) must
            # not produce a setpoint every PID refuses.
            h = max(t - self._t_prev, RATE_DT_MIN)
            top = MOTOR_SETPOINT_RATE.high
            rates = [(a - b) / h for a, b in zip(theta, self._theta_prev)]
            theta_rate = tuple([-top if r < -top else top if r > top else r for r in rates])
        self._theta_prev, self._t_prev = tuple(theta), t
        effort = []
        for j, (k, tau_s, sigma_acc) in enumerate(springs_used):
            effort += motor_feedforward(springs, k, tau_s, sigma_acc, ddq_r[j],
                                        theta_rate[2 * j:2 * j + 2])
        return MotorTargets(tuple(theta), theta_rate, tuple(effort)), tuple(status), timed_out

    def _stiffness(self, j, k_r, load, dt):
        """(K used, feasible interval) for joint j: the reference's K, plus what the present
        load needs beyond it, added at the stiffness rate limit and given back at
        stiffness_relax_rate (a periodic motion that needs it for part of its cycle does
        not pump K up and down). A rise of the reference's K uses up the raise first, so
        a higher K_d is not added on top of it."""
        cfg = self.config
        interval = self._intervals[j] = self._springs.interval(abs(load) + cfg.torque_margin)
        prev, self._k_reference[j] = self._k_reference[j], k_r
        raised = self._stiffness_raise[j]
        if prev is not None and k_r > prev:
            raised = max(raised - (k_r - prev), 0.0)
        raise_to = max(nearest_feasible(k_r, interval) - k_r, 0.0)
        up, down = cfg.limits.stiffness_rate[j] * dt, cfg.stiffness_relax_rate * dt
        raised += min(max(raise_to - raised, -down), up)
        self._stiffness_raise[j] = raised
        return min(k_r + raised, self._springs.stiffness_max), interval

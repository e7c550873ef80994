"""Jerk-limited, time-synchronised reference for joint positions and stiffnesses (pure).

Each new target (q_d per joint, K_d per joint, optionally the joint velocity
to pass q_d with) starts a new ruckig trajectory from where the reference is
at that moment (position, velocity and acceleration: the reference never
jumps), with per-axis velocity, acceleration and jerk limits; all axes arrive
together (time synchronisation). ``sample(t)`` evaluates the reference at any
time t [s], so the control rate and the update times are free.

A setpoint with a velocity is one sample of a stream (e.g. a sine published at
500 Hz): its acceleration is estimated from the previous sample, the
reference aims at where the stream will be when it gets there (at most
PREDICTION_HORIZON_S ahead), the stiffness axes do not hold the joints back,
and if the stream stops the reference brakes to rest as fast as the limits
allow: it never runs on by itself.

Axes, in this order: q of each joint [rad], then K of each joint [N m/rad].
"""

from dataclasses import dataclass

from ruckig import ControlInterface, InputParameter, Result, Ruckig, RuckigError, \
    Synchronization, Trajectory

STREAM_GAP_S = 0.1           # s, longest gap between two samples of one stream
SNAP = 1e-9                  # below this an axis counts as at rest at its goal
PREDICTION_HORIZON_S = 0.05  # s, furthest a stream is extrapolated


@dataclass(frozen=True)
class Limits:
    """Per-axis limits of the reference (joints order, SI)."""

    velocity: tuple = (2.0, 3.0)                  # rad/s
    acceleration: tuple = (10.0, 20.0)            # rad/s^2
    jerk: tuple = (80.0, 300.0)                   # rad/s^3
    stiffness_rate: tuple = (10.0, 10.0)          # N m/rad/s
    stiffness_acceleration: tuple = (60.0, 60.0)  # N m/rad/s^2
    stiffness_jerk: tuple = (600.0, 600.0)        # N m/rad/s^3

    def axes(self):
        """(max velocity, max acceleration, max jerk) lists over the 2n axes."""
        return ([*self.velocity, *self.stiffness_rate],
                [*self.acceleration, *self.stiffness_acceleration],
                [*self.jerk, *self.stiffness_jerk])


def _clip(values, bounds):
    return [min(max(float(v), -b), b) for v, b in zip(values, bounds)]


class Reference:
    """The reference trajectory: (q, q_dot, q_ddot) and (K, K_dot) per joint at time t."""

    def __init__(self, limits: Limits, t: float, q, stiffness):
        self.n = len(q)
        self.limits = limits
        self._otg = Ruckig(2 * self.n)
        self._trajectory = Trajectory(2 * self.n)
        self._spare = Trajectory(2 * self.n)
        self._hold = [*map(float, q), *map(float, stiffness)]
        self._t0 = t
        self._active = False            # a trajectory exists (else: hold _hold)
        self._moving = False            # it ends moving (a stream): brake at its end
        self._last_stream = None        # (t, joint velocities) of the last stream sample
        self.target = tuple(self._hold)

    def set_target(self, t: float, q, stiffness, velocity=None, limits: Limits = None,
                   moved=None):
        """Plan from the reference at time t [s] to q [rad] and K [N m/rad] per joint,
        passing q with ``velocity`` [rad/s] (a stream sample; None or zeros = stop
        there), under ``limits`` (default: the configured ones). ``moved``, {joint
        index: q [rad]}, first puts those joints' reference at rest there (a slip).

        Returns False (the previous plan stays) if ruckig finds no trajectory.
        """
        n, n2 = self.n, 2 * self.n
        vmax, amax, jmax = (limits or self.limits).axes()
        pos, vel, acc = self.sample_axes(t)
        for i, q_i in (moved or {}).items():
            pos[i], vel[i], acc[i] = float(q_i), 0.0, 0.0
        goal = [*map(float, q), *map(float, stiffness)]
        # An axis already at rest at its goal (to rounding) is put exactly there:
        # ruckig fails on a zero-length move with 1e-16 residues.
        for i, g in enumerate(goal):
            if abs(pos[i] - g) < SNAP and abs(vel[i]) < SNAP and abs(acc[i]) < SNAP:
                pos[i], vel[i], acc[i] = g, 0.0, 0.0
        inp = InputParameter(n2)
        inp.current_position, inp.current_velocity = pos, vel
        # Limits may have been lowered below the present motion: clip what ruckig checks.
        inp.current_acceleration = _clip(acc, amax)
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = vmax, amax, jmax
        v_goal, a_goal = [0.0] * n2, [0.0] * n2
        stream = velocity is not None and any(velocity)
        if stream:
            v_goal[:n] = _clip(velocity, vmax)
            last = self._last_stream
            if last is not None and 0.0 < t - last[0] <= STREAM_GAP_S:
                a_goal[:n] = _clip([(v - w) / (t - last[0]) for v, w in zip(v_goal, last[1])],
                                   amax)
            self._last_stream = (t, v_goal[:n])
            inp.per_dof_synchronization = [Synchronization.Time] * n + [Synchronization.No] * n
        else:
            self._last_stream = None
        plans = [(goal, v_goal, a_goal), (goal, v_goal, [0.0] * n2), (goal, [0.0] * n2, [0.0] * n2)]
        for goal_p, goal_v, goal_a in plans:
            inp.target_position, inp.target_velocity, inp.target_acceleration = \
                goal_p, goal_v, goal_a
            if self._calculate(inp):
                break
        else:
            return False
        moving = any(inp.target_velocity) or any(inp.target_acceleration)
        if moving:
            # Aim where the stream will be when the reference gets there, arriving then.
            h = min(self._trajectory.duration, PREDICTION_HORIZON_S)
            aimed = [p + v * h + 0.5 * a * h * h
                     for p, v, a in zip(goal_p, goal_v, goal_a)]
            inp.target_position = aimed
            inp.target_velocity = _clip([v + a * h for v, a in zip(goal_v, goal_a)], vmax)
            inp.minimum_duration = h
            if not self._calculate(inp):      # that duration is not reachable: plain plan
                inp.target_position, inp.target_velocity = goal_p, goal_v
                inp.minimum_duration = None
                self._calculate(inp)
        self._t0, self._active, self._moving = t, True, moving
        self.target = tuple(inp.target_position)
        return True

    def _calculate(self, inp) -> bool:
        """Plan into a spare trajectory and swap it in only if ruckig succeeded (a
        failed calculation leaves its output unusable)."""
        try:
            result = self._otg.calculate(inp, self._spare)
        except RuckigError:
            return False
        if result not in (Result.Working, Result.Finished):
            return False
        self._trajectory, self._spare = self._spare, self._trajectory
        return True

    def _brake(self):
        """At the end of a trajectory that arrived moving: come to rest at once."""
        end = self._t0 + self._trajectory.duration
        pos, vel, acc = (list(v) for v in self._trajectory.at_time(self._trajectory.duration))
        vmax, amax, jmax = self.limits.axes()
        inp = InputParameter(2 * self.n)
        inp.control_interface = ControlInterface.Velocity
        inp.current_position, inp.current_velocity = pos, vel
        inp.current_acceleration = _clip(acc, amax)
        inp.target_velocity = inp.target_acceleration = [0.0] * (2 * self.n)
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = vmax, amax, jmax
        if not self._calculate(inp):
            self._hold, self._active = pos, False    # cannot happen within the limits
        self._t0, self._moving = end, False
        stop, _, _ = self.sample_axes(end + self._trajectory.duration)
        self.target = tuple(stop)

    def sample_axes(self, t: float):
        """(position, velocity, acceleration) lists over the 2n axes at time t [s]."""
        if self._moving and t - self._t0 > self._trajectory.duration:
            self._brake()
        if not self._active:
            return list(self._hold), [0.0] * (2 * self.n), [0.0] * (2 * self.n)
        return self._trajectory.at_time(max(t - self._t0, 0.0))   # new lists on each call

    def done(self, t: float) -> bool:
        """True once the reference is at rest at its target (at time t [s])."""
        return not self._moving and (not self._active or
                                     t - self._t0 >= self._trajectory.duration)

    def sample(self, t: float):
        """((q, q_dot, q_ddot), (K, K_dot)) per joint at time t [s]."""
        pos, vel, acc = self.sample_axes(t)
        n = self.n
        return (tuple(pos[:n]), tuple(vel[:n]), tuple(acc[:n])), (tuple(pos[n:]), tuple(vel[n:]))

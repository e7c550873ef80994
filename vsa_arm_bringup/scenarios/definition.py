"""What a scenario run is, independent of where it runs (pure, no rclpy, no plotting).

A ``Run`` is one experiment of the paper as data: the pose and stiffness the
arm settles at first (``start``, ``stiffness``, for ``settle`` s from the
hanging arm), then a timeline of ``Command``s from the input time t = 0
(setpoints, stiffness, a released payload, an external torque, the floor
contact switched on during the settle), recorded for ``duration`` s. The
headless runner (vsa_arm_bringup.scenarios.headless) and the ROS runner
(vsa_arm_bringup.scenarios.ros) replay the same timeline and return the same
``Trace``, so the scenarios' metrics and figures never know which one ran.

Units: SI throughout, angles in rad, (shoulder, elbow) order for joints and
motors order (shoulder_m1, shoulder_m2, elbow_m1, elbow_m2) for tensions.
"""

from dataclasses import dataclass, field
import math

import numpy as np

from vsa_arm_control.model import ArmParams
from vsa_arm_control.rates import LOOP_PERIOD_S, LOOP_RATE_HZ, SIM_SUBSTEPS
from vsa_arm_sim.plant_params import ContactParams

STEP = LOOP_PERIOD_S          # s, the plant's step (joint_sim step_rate)
STREAM_RATE = LOOP_RATE_HZ    # Hz, streamed setpoints (the decoupler's update rate)
CONTACT_LEAD = 0.5     # s before t = 0 at which a run's floor contact is switched on
# The paper's rig has no collision reflex: its experiments run with detection only (the
# decoupler's events are still reported); the collision experiment sets its own reaction.
PAPER_DECOUPLER = {'collision.reaction': 'none'}


@dataclass(frozen=True)
class Command:
    """Inputs given at time ``t`` [s] from the run's input time (None = unchanged)."""

    t: float
    setpoint: tuple = None          # q_d (shoulder, elbow) [rad]
    velocity: tuple = None          # its rate [rad/s], for a streamed setpoint
    stiffness: tuple = None         # K_d (shoulder, elbow) [N m/rad]
    payload: tuple = None           # point masses at (upper-arm tip, forearm tip) [kg]
    external_torque: tuple = None   # disturbance torque per joint [N m]
    contact: ContactParams = None   # the floor under the tip


@dataclass(frozen=True)
class Run:
    """One run: settle at (start, stiffness), then the commands, recorded for duration s.

    inputs: what the result JSON reports as this run's inputs (SI, rad).
    decoupler: decoupler parameters (vsa_arm_control.decoupler.CONFIG_SCHEMA
    names) that differ from the defaults; substeps: RK4 sub-steps per plant step.
    """

    label: str
    inputs: dict
    start: tuple
    stiffness: tuple
    duration: float
    commands: tuple = ()
    settle: float = 3.0
    decoupler: dict = field(default_factory=lambda: dict(PAPER_DECOUPLER))
    substeps: int = SIM_SUBSTEPS
    joint: int = 0                  # the joint the experiment is about

    def timeline(self):
        """All commands in time order (stable: equal times keep their order)."""
        return sorted(self.commands, key=lambda c: c.t)

    def held(self, times, name, initial):
        """Zero-order hold of one command field at ``times`` [s]: an (n, k) array."""
        changes = [(c.t, getattr(c, name)) for c in self.timeline()
                   if getattr(c, name) is not None]
        out = np.tile(np.asarray(initial, float), (len(times), 1))
        if changes:
            at = np.array([t for t, _ in changes])
            values = np.array([v for _, v in changes], float)
            idx = np.searchsorted(at, np.asarray(times) + 1e-9, side='right') - 1
            has = idx >= 0
            out[has] = values[idx[has]]
        return out

    def setpoints(self, times):
        """q_d [rad] in force at ``times``, (n, 2)."""
        return self.held(times, 'setpoint', self.start)

    def stiffness_requested(self, times):
        """K_d [N m/rad] in force at ``times``, (n, 2)."""
        return self.held(times, 'stiffness', self.stiffness)

    @property
    def total_time(self):
        """Simulated seconds the run takes (settle + duration)."""
        return self.settle + self.duration


def stream(t0, t1, function, rate=STREAM_RATE, **fixed):
    """Commands from t0 to t1 [s] at ``rate`` [Hz]: ``function(t)`` returns a dict of
    Command fields (e.g. setpoint and velocity), plus ``fixed`` fields on the first."""
    n = int(round((t1 - t0) * rate))
    out = []
    for i in range(n):
        t = t0 + i / rate
        values = function(t - t0)
        if i == 0:
            values = {**fixed, **values}
        out.append(Command(t, **values))
    return tuple(out)


def sine_setpoint(joint, amplitude, period, centre=(0.0, 0.0), phase=0.0):
    """function(t) for ``stream``: q_d = centre + amplitude sin(2 pi t / period + phase)
    on ``joint`` with its velocity."""
    w = 2.0 * math.pi / period

    def f(t):
        q, v = list(centre), [0.0, 0.0]
        q[joint] += amplitude * math.sin(w * t + phase)
        v[joint] = amplitude * w * math.cos(w * t + phase)
        return {'setpoint': tuple(q), 'velocity': tuple(v)}
    return f


def square_times(period, duration):
    """Switching times of a square wave of ``period`` [s] over ``duration``: 0, T/2, T, ..."""
    n = int(math.floor(duration / (period / 2.0) + 1e-9))
    return [i * period / 2.0 for i in range(n) if i * period / 2.0 < duration]


@dataclass
class Trace:
    """A recorded run from t = 0, one row per plant step (SI).

    q_ref / stiffness_used: the decoupler's reference q_r and the stiffness it
    used (raised above K_d when K_d is infeasible); stiffness: the arm's actual
    K (eq. 12 when both tendons are taut); tension: spring tensions, motors
    order; contact_force: the floor's normal force on the tip (0 without contact).
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    q_ref: np.ndarray
    stiffness_used: np.ndarray
    stiffness: np.ndarray
    tension: np.ndarray
    contact_force: np.ndarray
    source: str = 'headless'

    @classmethod
    def from_rows(cls, rows, source):
        """From rows (t, q1, q2, dq1, dq2, qr1, qr2, ku1, ku2, k1, k2, F1..F4, Fc)."""
        a = np.asarray(rows, float).reshape(-1, 16)
        return cls(a[:, 0], a[:, 1:3], a[:, 3:5], a[:, 5:7], a[:, 7:9], a[:, 9:11],
                   a[:, 11:15], a[:, 15], source)

    def window(self, t0=-math.inf, t1=math.inf):
        """Boolean mask of t0 <= t <= t1."""
        return (self.t >= t0 - 1e-9) & (self.t <= t1 + 1e-9)


def tip_position(params: ArmParams, q):
    """(x, y) of the forearm tip [m] for joint angles q (n, 2), shoulder at the origin."""
    q = np.atleast_2d(q)
    l1, l2 = params.upper_arm.length, params.forearm.length
    x = l1 * np.sin(q[:, 0]) + l2 * np.sin(q[:, 0] + q[:, 1])
    y = -l1 * np.cos(q[:, 0]) - l2 * np.cos(q[:, 0] + q[:, 1])
    return np.column_stack([x, y])

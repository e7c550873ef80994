"""Closed-loop experiments on the headless arm and their metrics (pure, no rclpy).

Each experiment starts from the hanging arm, brings it to a pose and a
stiffness, then applies one input and records the response:

* ``step``:   a position step of one joint;
* ``sine``:   a streamed sine setpoint (position and velocity at the update rate);
* ``load``:   a mass released onto the upper-arm tip (an unknown payload);
* ``pulse``:  a torque pulse on one joint (a push or a blow).

The metrics are plain functions of the recorded arrays, in SI units, so the
control targets, the tests and the scenarios judge the same numbers.
"""

from dataclasses import dataclass
import math

import numpy as np

from .headless import HeadlessArm


@dataclass
class Record:
    """A recorded response: time [s] from the input, q [rad], q_dot [rad/s] (n x 2),
    least tendon tension [N] (n,), the stiffness used per joint [N m/rad], the arm it ran on."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    tension_min: np.ndarray
    stiffness_used: tuple
    arm: object = None


def _record(arm, seconds, before_step=None):
    rows, t0 = [], arm.time
    for k in range(int(round(seconds / arm.dt))):
        if before_step is not None:
            before_step(arm, k)
        arm.step()
        rows.append((arm.time - t0, *arm.q, *arm.dq, min(arm.outputs.tension)))
    r = np.array(rows)
    used = tuple(s.stiffness_effective for s in arm.status)
    return Record(r[:, 0], r[:, 1:3], r[:, 3:5], r[:, 5], used, arm)


def prepared(q, stiffness, settle=3.0, **arm_options):
    """A HeadlessArm at rest at q [rad] with K_d = stiffness [N m/rad] (``arm_class``: a
    subclass of HeadlessArm to build instead)."""
    arm = arm_options.pop('arm_class', HeadlessArm)(**arm_options)
    arm.set_stiffness(stiffness)
    arm.set_setpoint(q)
    arm.run(settle)
    return arm


def step(joint, start, size, stiffness, seconds=3.0, **arm_options):
    """q_d of ``joint`` from start to start + size [rad] at t = 0."""
    arm = prepared(start, stiffness, **arm_options)
    target = list(start)
    target[joint] += size
    arm.set_setpoint(target)
    return _record(arm, seconds)


def sine(joint, amplitude, period, stiffness, cycles=2.0, centre=(0.0, 0.0), **arm_options):
    """q_d(t) = centre + amplitude sin(2 pi t / period) on ``joint``, streamed with its
    velocity at the decoupler's update rate."""
    arm = prepared(centre, stiffness, **arm_options)
    w = 2.0 * math.pi / period
    every = arm._decimation

    def stream(a, k):
        if k % every == 0:
            t = k * a.dt
            q, v = list(centre), [0.0, 0.0]
            q[joint] += amplitude * math.sin(w * t)
            v[joint] = amplitude * w * math.cos(w * t)
            a.set_setpoint(q, v)
    return _record(arm, cycles * period, stream)


def load(mass, q, stiffness, seconds=4.0, **arm_options):
    """A point mass [kg] released onto the upper-arm tip at t = 0 (gravity and inertia;
    the controller does not know it)."""
    arm = prepared(q, stiffness, settle=4.0, **arm_options)
    arm.set_payload((mass, 0.0))
    return _record(arm, seconds)


def pulse(joint, torque, duration, q, stiffness, seconds=6.0, **arm_options):
    """A torque [N m] on ``joint`` for ``duration`` [s] from t = 0."""
    arm = prepared(q, stiffness, settle=4.0, **arm_options)
    steps = int(round(duration / arm.dt))

    def push(a, k):
        e = [0.0, 0.0]
        if k < steps:
            e[joint] = torque
        a.external = tuple(e)
    return _record(arm, duration + seconds, push)


# --- metrics --------------------------------------------------------------------

def overshoot(t, x, start, target):
    """Overshoot past the target as a fraction of the step |target - start| (>= 0)."""
    size = target - start
    beyond = (x - target) * math.copysign(1.0, size)
    return max(float(np.max(beyond)), 0.0) / abs(size)


def settling_time(t, x, target, tolerance):
    """Time after which |x - target| stays <= tolerance; inf if it never does."""
    outside = np.nonzero(np.abs(x - target) > tolerance)[0]
    if len(outside) == 0:
        return 0.0
    return float(t[outside[-1] + 1]) if outside[-1] + 1 < len(t) else math.inf


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def time_taut_again(t, tension_min, after, threshold=1e-6):
    """Time from ``after`` [s] until the least tension stays above threshold [N]."""
    mask = t >= after
    slack = np.nonzero(tension_min[mask] <= threshold)[0]
    if len(slack) == 0:
        return 0.0
    times = t[mask]
    return float(times[slack[-1] + 1] - after) if slack[-1] + 1 < len(times) else math.inf


def max_error(x):
    """Largest |x| (e.g. of an error signal); 0 for an empty array."""
    return float(np.max(np.abs(x))) if len(x) else 0.0


def max_deflection(x, reference):
    """Largest |x - reference|: how far a held joint was pushed from where it was held."""
    return max_error(np.asarray(x) - reference)


def window_mean(t, x, t0, t1):
    """Mean of x over t0 <= t <= t1 (NaN when the window is empty)."""
    mask = (t >= t0 - 1e-9) & (t <= t1 + 1e-9)
    return float(np.mean(x[mask], axis=0)) if np.any(mask) else math.nan


def first_contact(t, force, threshold=0.0):
    """(start, end, peak) of the first interval where force > threshold [N]: times [s]
    and the peak force in it; None without contact. end is the first sample after."""
    on = np.nonzero(force > threshold)[0]
    if len(on) == 0:
        return None
    i0 = on[0]
    off = np.nonzero(force[i0:] <= threshold)[0]
    i1 = i0 + off[0] if len(off) else len(force) - 1
    return float(t[i0]), float(t[i1]), float(np.max(force[i0:i1 + 1]))


def rise_time(t, x, start, target, low=0.1, high=0.9):
    """Time from reaching low to reaching high of the way from start to target [s]
    (first crossings; inf when x never gets there)."""
    size = target - start
    progress = (x - start) / size
    lo = np.nonzero(progress >= low)[0]
    hi = np.nonzero(progress >= high)[0]
    if len(lo) == 0 or len(hi) == 0:
        return math.inf
    return float(t[hi[0]] - t[lo[0]])


def lag_time(t, reference, response, max_lag=0.5):
    """Delay [s] by which ``response`` best matches ``reference`` (least squares over
    shifts of 0 .. max_lag on the uniform time grid t)."""
    dt = float(t[1] - t[0])
    best, best_err = 0, math.inf
    for k in range(int(max_lag / dt) + 1):
        err = np.mean(np.square(response[k:] - reference[:len(reference) - k]))
        if err < best_err:
            best, best_err = k, err
    return best * dt

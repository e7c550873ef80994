"""Pins the reference trajectory (vsa_arm_control.trajectory, ruckig underneath).

A target is reached at rest, within the velocity, acceleration and jerk
limits, all axes arriving together; a new target mid-motion continues from
the present position, velocity and acceleration (no jump); a streamed sine
(setpoints with velocity) is followed with a small lag, and when the stream
stops the reference brakes to rest instead of running on.
"""

import math

import numpy as np
import pytest

from vsa_arm_control.trajectory import PREDICTION_HORIZON_S, Limits, Reference

LIMITS = Limits(velocity=(2.0, 3.0), acceleration=(10.0, 20.0), jerk=(80.0, 300.0),
                stiffness_rate=(10.0, 10.0), stiffness_acceleration=(60.0, 60.0),
                stiffness_jerk=(600.0, 600.0))
DT = 1e-3


def trace(ref, t0, t1):
    """Positions, velocities, accelerations over the 4 axes, sampled every DT."""
    rows = [ref.sample_axes(t) for t in np.arange(t0, t1, DT)]
    return [np.array([r[i] for r in rows]) for i in range(3)]


def test_reaches_the_target_at_rest_within_the_limits_all_axes_together():
    ref = Reference(LIMITS, 0.0, (0.0, 0.0), (5.0, 5.0))
    assert ref.set_target(0.0, (0.6, -0.3), (8.0, 4.0))
    pos, vel, acc = trace(ref, 0.0, 2.0)
    np.testing.assert_allclose(pos[-1], [0.6, -0.3, 8.0, 4.0], atol=1e-9)
    np.testing.assert_allclose(vel[-1], 0.0, atol=1e-9)
    vmax, amax, jmax = (np.array(v) for v in LIMITS.axes())
    assert np.all(np.abs(vel) <= vmax + 1e-9) and np.all(np.abs(acc) <= amax + 1e-9)
    jerk = np.diff(acc, axis=0) / DT
    assert np.all(np.abs(jerk) <= jmax * 1.01)
    arrival = [np.argmax(np.all(np.abs(pos[:, i:i + 1] - pos[-1, i]) < 1e-9, axis=1))
               for i in range(4)]
    assert max(arrival) - min(arrival) <= 2                  # time synchronised
    assert ref.done(2.0)


def test_a_new_target_mid_motion_does_not_jump():
    ref = Reference(LIMITS, 0.0, (0.0, 0.0), (5.0, 5.0))
    ref.set_target(0.0, (1.0, 0.0), (5.0, 5.0))
    before = ref.sample_axes(0.2)
    ref.set_target(0.2, (-0.5, 0.0), (5.0, 5.0))
    after = ref.sample_axes(0.2)
    for a, b in zip(before, after):
        np.testing.assert_allclose(a, b, atol=1e-9)
    pos, vel, acc = trace(ref, 0.2, 3.0)
    assert pos[-1][0] == pytest.approx(-0.5)
    assert np.all(np.abs(np.diff(vel[:, 0])) <= 10.0 * DT * 1.01)   # acceleration-limited


def test_a_streamed_sine_is_followed_and_a_stopped_stream_brakes_to_rest():
    ref = Reference(LIMITS, 0.0, (0.0, 0.0), (5.0, 5.0))
    w = 2.0 * math.pi / 4.0
    errors = []
    for k in range(int(6.0 / 0.002)):
        t = k * 0.002
        ref.set_target(t, (math.sin(w * t), 0.0), (5.0, 5.0), (w * math.cos(w * t), 0.0))
        if t > 4.0:
            errors.append(ref.sample(t + 0.002)[0][0][0] - math.sin(w * (t + 0.002)))
    assert math.sqrt(np.mean(np.square(errors))) < 0.01
    t_stop = 6.0
    pos, vel, _ = trace(ref, t_stop, t_stop + 2.0)
    assert abs(vel[-1][0]) < 1e-9 and not ref._moving
    # it came to rest where braking from the stream's speed (1.57 rad/s) within the
    # limits ends, a prediction horizon past the last sample: it did not run on
    v, a, j = w, LIMITS.acceleration[0], LIMITS.jerk[0]
    braking = v * v / (2 * a) + v * a / j + v * PREDICTION_HORIZON_S
    assert abs(pos[-1][0] - math.sin(w * (t_stop - 0.002))) < braking
    assert ref.done(t_stop + 2.0)


def test_velocity_beyond_the_limit_is_clipped():
    ref = Reference(LIMITS, 0.0, (0.0, 0.0), (5.0, 5.0))
    ref.set_target(0.0, (0.1, 0.0), (5.0, 5.0), (50.0, 0.0))
    _, vel, _ = trace(ref, 0.0, 0.5)
    assert np.max(np.abs(vel[:, 0])) <= 2.0 + 1e-9


def test_a_replan_to_where_the_reference_already_rests_succeeds():
    """ruckig fails on a zero-length move with 1e-16 residues; such an axis is snapped."""
    ref = Reference(LIMITS, 0.0, (-0.03133833160102066, 1.767645189111237),
                    (6.771324979747642, 6.667332795261049))
    assert ref.set_target(0.0, (-0.03133833160102073, 1.767645189111238),
                          (6.771324979747642, 6.667332795261048))
    assert ref.sample_axes(1.0)[0] == pytest.approx(
        [-0.03133833160102073, 1.767645189111238, 6.771324979747642, 6.667332795261048])


def test_a_failed_plan_leaves_the_previous_one_usable():
    ref = Reference(LIMITS, 0.0, (0.0, 0.0), (5.0, 5.0))
    ref.set_target(0.0, (1.0, 0.0), (5.0, 5.0))
    before = ref.sample_axes(0.3)
    from ruckig import Result
    ref._otg = type('Failing', (), {'calculate': lambda self, inp, out: Result.Error})()
    assert not ref.set_target(0.1, (-1.0, 0.0), (5.0, 5.0))
    after = ref.sample_axes(0.3)
    for a, b in zip(before, after):
        np.testing.assert_allclose(a, b)
    assert all(math.isfinite(v) for v in after[0])

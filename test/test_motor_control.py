"""Pins one motor's control rules (vsa_arm_control.motor_control, pure).

Zero torque before the first setpoint; dt from the state stamps; a repeated
stamp is answered with the same torque and no new sample; a stale setpoint is
held without its velocity; a stale state makes the watchdog report once and
the next state restart dt and the derivative with the integral kept; a
decreasing stamp keeps the last torque and says why; state_fresh judges the
last state's receipt against the timeout or a given age.
"""

import pytest

from vsa_arm_control.motor_control import MotorController
from vsa_arm_control.pid import Gains, Pid

MS = 1_000_000


def test_zero_torque_until_a_setpoint_then_the_pid_with_stamp_dt():
    c = MotorController()
    assert c.on_state(1 * MS, 1 * MS, 0.0, 0.0).torque == 0.0
    c.set_setpoint(1 * MS, 0.1, 0.2, 0.5)
    mirror = Pid(Gains())
    for k, stamp in enumerate((2, 4, 5)):
        got = c.on_state(stamp * MS, stamp * MS, 0.01 * k, 0.0)
        dt = 1e-3 if k == 0 else (stamp - (2, 4, 5)[k - 1]) * 1e-3
        assert got.torque == pytest.approx(mirror.update(0.1, 0.01 * k, dt, 0.2, 0.0, 0.5))
        assert got.stamp_ns == stamp * MS


def test_a_repeated_stamp_gets_the_same_torque_without_a_new_sample():
    c = MotorController()
    c.set_setpoint(0, 0.1)
    first = c.on_state(1 * MS, 5 * MS, 0.0, 0.0)
    i_term = c.pid.i_term
    again = c.on_state(2 * MS, 5 * MS, 0.05, 0.0)
    assert again == first and c.pid.i_term == i_term


def test_a_stale_setpoint_is_held_without_its_velocity():
    c = MotorController(setpoint_timeout=0.01)
    c.set_setpoint(0, 0.3, 2.0)
    got = c.on_state(20 * MS, 20 * MS, 0.1, 0.0)
    assert got.torque == pytest.approx(Pid(Gains()).update(0.3, 0.1, 1e-3, 0.0, 0.0))
    assert [k for k, _ in c.problems] == ['stale_setpoint']
    c.on_state(21 * MS, 21 * MS, 0.1, 0.0)
    assert len(c.problems) == 1                           # reported once


def test_a_stale_state_is_reported_once_and_restarts_dt_keeping_the_integral():
    c = MotorController(state_timeout=0.01)
    c.set_setpoint(0, 0.01)
    for k in range(1, 4):
        c.on_state(k * MS, k * MS, 0.0, 0.0)
    i_term = c.pid.i_term
    assert c.on_watchdog(5 * MS) is None                  # still fresh
    assert 'not commanding' in c.on_watchdog(50 * MS)
    assert c.on_watchdog(60 * MS) is None                 # once
    mirror = Pid(Gains())
    mirror._i_term = i_term
    got = c.on_state(100 * MS, 100 * MS, 0.0, 0.0)        # dt nominal, not 97 ms
    assert got.torque == pytest.approx(mirror.update(0.01, 0.0, 1e-3, 0.0, 0.0))
    assert c.input_ages(100 * MS) == (0.0, pytest.approx(0.1))


def test_state_fresh_against_the_timeout_or_a_given_age():
    c = MotorController(state_timeout=0.01)
    assert not c.state_fresh(0)                           # no state yet
    c.on_state(1 * MS, 1 * MS, 0.0)
    assert c.state_fresh(11 * MS) and not c.state_fresh(12 * MS)
    assert c.state_fresh(3 * MS, 2 * MS) and not c.state_fresh(4 * MS, 2 * MS)


def test_decreasing_stamps_keep_the_last_torque_and_say_why():
    c = MotorController()
    c.set_setpoint(0, 0.1)
    first = c.on_state(1 * MS, 5 * MS, 0.0, 0.0)
    got = c.on_state(2 * MS, 4 * MS, 0.05, 0.0)
    assert got.torque == first.torque
    assert c.problems and c.problems[-1][0] == 'sample' and 'stamps must increase' in \
        c.problems[-1][1]

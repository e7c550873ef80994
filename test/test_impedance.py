"""Pins the per-joint impedance law (vsa_arm_control.impedance, pure).

The commanded spring torque is clipped to the taut window; beyond what the
motors hold the equilibrium yields to the link; the bounded damping keeps the
damping torque below M phi''_max whatever the oscillation's phase, phi''_max
being the reserve of the motor's torque over its inertia or of the drives'
acceleration limit, whichever is lower; the load
integral learns a load at rest, not a swing, a push beyond its band or a joint
held outside its limits, and never shifts the equilibrium faster than its
rate limit; the motor feed-forward is the spring load at the commanded
equilibrium plus the inertia and damping terms.
"""

import math

import pytest

from vsa_arm_control import model
from vsa_arm_control.equilibrium import JointSprings, decouple, min_stretch, taut_window, \
    tension_window
from vsa_arm_control.impedance import INTEGRAL_SHIFT_RATE, bounded_damping, \
    equilibrium_acceleration_max, load_integral_rate, motor_feedforward, spring_command
from vsa_arm_control.model import ArmParams

P = ArmParams()
K = 6.0
DL_MIN, DL_MAX = min_stretch(P, 3.0), 0.06
SPRINGS = JointSprings(P, DL_MIN, DL_MAX)


def test_a_commanded_torque_inside_the_windows_moves_the_equilibrium_by_torque_over_k():
    tau, phi, saturated, slip = spring_command(SPRINGS, K, 0.49, 0.5, 0.3)
    assert phi == pytest.approx(0.5 + 0.3 / K) and not saturated and slip is None
    assert tau == pytest.approx(K * 0.01 + 0.3)


def test_the_commanded_torque_is_clipped_to_the_taut_window():
    w = taut_window(P, K, DL_MIN)
    tau, phi, saturated, slip = spring_command(SPRINGS, K, 0.5, 0.5, 10.0)
    assert saturated and slip is None and phi == pytest.approx(0.5 + w / K)
    th1, th2 = decouple(P, phi, K, 0.0)
    assert min(model.tendon_stretch(P.actuator, 0.5, th1, th2)) == pytest.approx(DL_MIN)


def test_beyond_what_the_motors_hold_the_equilibrium_yields_and_the_reference_slips():
    w = tension_window(P, K, DL_MAX)
    tau, phi, saturated, slip = spring_command(SPRINGS, K, -1.5, 0.5, 0.2)
    assert saturated and tau == pytest.approx(w) and phi == pytest.approx(-1.5 + w / K)
    # From the slipped reference the same command is exactly the held torque.
    assert K * (slip - -1.5) + 0.2 == pytest.approx(w)


@pytest.mark.parametrize('phase', [0.0, 0.7, 1.5, 3.0])
def test_bounded_damping_never_exceeds_what_the_motors_follow(phase):
    m, d_inj, acc = 0.06, 0.7, equilibrium_acceleration_max(P, 0.3)
    omega = math.sqrt(K / m)
    for amplitude in (0.01, 1.0, 20.0):             # velocity amplitude [rad/s]
        e, de = amplitude / omega * math.sin(phase), amplitude * math.cos(phase)
        d = bounded_damping(d_inj, K, m, e, de, acc)
        assert 0.0 <= d <= d_inj
        assert d * amplitude <= m * acc * (1 + 1e-9) or d == d_inj
    assert bounded_damping(d_inj, K, m, 0.0, 0.01, acc) == d_inj


def test_the_equilibrium_acceleration_is_the_reserve_of_the_slower_motor_limit():
    act = P.actuator
    gear = act.motor_pulley_radius / act.joint_pulley_radius          # 0.5
    torque_bound = act.motor_torque_limit / act.motor_inertia        # 96 rad/s^2
    assert equilibrium_acceleration_max(P, 0.3) == pytest.approx(0.3 * torque_bound * gear)
    # the drives' target shaping (the bridge's limits.acceleration) is slower: it bounds
    assert equilibrium_acceleration_max(P, 0.3, 40.0) == pytest.approx(0.3 * 40.0 * gear)
    # a limit above what the torque gives changes nothing
    assert equilibrium_acceleration_max(P, 0.3, 500.0) == pytest.approx(
        0.3 * torque_bound * gear)


def test_the_load_integral_learns_a_load_not_a_swing_nor_a_push():
    args = dict(k=K, m_jj=0.06, damping_total=0.7, integral_time=0.25)
    assert load_integral_rate(e=-0.1, de=0.0, inside_limits=True, **args) > 0.0
    assert load_integral_rate(e=-0.1, de=1.0, inside_limits=True, **args) == 0.0
    assert load_integral_rate(e=-0.6, de=0.0, inside_limits=True, **args) == 0.0
    assert load_integral_rate(e=-0.1, de=0.0, inside_limits=False, **args) == 0.0
    assert load_integral_rate(e=-0.45, de=0.0, inside_limits=True,
                              **{**args, 'integral_time': 1e-3}) \
        == pytest.approx(INTEGRAL_SHIFT_RATE * K)
    assert load_integral_rate(e=-0.1, de=0.0, inside_limits=True,
                              **{**args, 'integral_time': 0.0}) == 0.0


def test_motor_feedforward_is_the_spring_load_at_rest():
    th1, th2 = decouple(P, 0.5, K, 0.4)
    f1, f2 = model.tendon_tensions(P, 0.5, th1, th2)
    rs = P.actuator.motor_pulley_radius
    assert motor_feedforward(SPRINGS, K, 0.4, 0.0, 0.0, (0.0, 0.0)) == \
        pytest.approx((rs * f1, rs * f2))
    moving = motor_feedforward(SPRINGS, K, 0.4, 0.0, 2.0, (1.0, -1.0))
    j, rj = P.actuator.motor_inertia, P.actuator.joint_pulley_radius
    dm = P.actuator.motor_damping
    assert moving[0] - rs * f1 == pytest.approx(j * (rj / rs) * 2.0 + dm)
    assert moving[1] - rs * f2 == pytest.approx(-j * (rj / rs) * 2.0 - dm)

"""Pins the pure decoupler: eq. 15 inverts eqs. 12-13, feasibility bounds, policy, slew.

Decoupling then evaluating eqs. 12-13 returns (q_d, K_d); the spring torque at
q_d equals the load; the stiffness interval is right on analytic cases (the
Table I shoulder link at q = 1 rad needs K >= 3.30 N m/rad); the stateful
Decoupler starts where the arm is and slews.
"""

from dataclasses import replace
import math

import numpy as np
from numpy.testing import assert_allclose
import pytest

from vsa_arm_control import model
from vsa_arm_control.decoupler import Decoupler, DecouplerConfig, FLAG_INFEASIBLE, \
    FLAG_STIFFNESS_ADJUSTED, decouple, feasible_stiffness, nearest_feasible, slew, \
    stiffness_rejection, taut_stiffness_min, tension_stiffness_interval
from vsa_arm_control.model import ArmParams, LinkParams

P = ArmParams()
SHOULDER_ALONE = replace(P, forearm=LinkParams(mass=0.0, length=0.25, com=0.125, inertia=0.0))


def cases():
    """(q_d, K_d, T) spread over the feasible range."""
    out = []
    for q_d in (-1.2, 0.0, 0.4, 1.0):
        for load in (-0.8, 0.0, 0.3, 1.0):
            lo, hi = feasible_stiffness(P, load)
            for frac in (0.0, 0.3, 1.0):
                out.append((q_d, lo + frac * (hi - lo), load))
    return out


@pytest.mark.parametrize('q_d,k_d,load', cases())
def test_decouple_inverts_eqs_12_13(q_d, k_d, load):
    th1, th2 = decouple(P, q_d, k_d, load)
    assert model.stiffness_from_sum(P, th1 + th2) == pytest.approx(k_d, abs=1e-9)
    assert model.equilibrium_offset(P, th1, th2) - load / k_d == pytest.approx(q_d, abs=1e-9)
    assert model.joint_torque(P, q_d, th1, th2) == pytest.approx(load, abs=1e-9)
    assert model.equilibrium(P, th1, th2, load) == pytest.approx(q_d, abs=1e-9)
    dl1, dl2 = model.tendon_stretch(P.actuator, q_d, th1, th2)
    assert min(dl1, dl2) >= -1e-12                        # both taut inside the interval
    assert th1 + th2 <= P.actuator.theta_sum_max + 1e-12


def test_table1_shoulder_at_one_radian_needs_3_3():
    load = model.gravity_torques(SHOULDER_ALONE, 1.0, 0.0)[0]
    assert load == pytest.approx(0.750, abs=1e-3)
    lo, hi = feasible_stiffness(SHOULDER_ALONE, load)
    assert lo == pytest.approx(3.30, abs=0.01)
    assert hi == pytest.approx(P.stiffness_max)
    # At the bound the unloaded tendon sits exactly at dl = 0 ...
    th1, th2 = decouple(P, 1.0, lo, load)
    dl1, dl2 = model.tendon_stretch(P.actuator, 1.0, th1, th2)
    assert min(dl1, dl2) == pytest.approx(0.0, abs=1e-12)
    # ... and just below it goes slack.
    th1, th2 = decouple(P, 1.0, lo - 0.05, load)
    assert min(model.tendon_stretch(P.actuator, 1.0, th1, th2)) < 0.0


def test_forearm_raises_the_shoulder_bound():
    load = model.gravity_torques(P, 1.0, 0.0)[0]
    assert taut_stiffness_min(P, load) > 3.4


def test_unloaded_interval_is_the_model_range():
    assert feasible_stiffness(P, 0.0) == pytest.approx((P.stiffness_min, P.stiffness_max))


def test_bound_is_symmetric_in_load_sign():
    assert feasible_stiffness(P, 0.7) == pytest.approx(feasible_stiffness(P, -0.7))


def test_tension_limit_bites_for_huge_loads():
    strong = replace(P, actuator=replace(P.actuator, theta_sum_max=40.0))
    lo, hi = tension_stiffness_interval(strong, 50.0)
    k = 0.5 * (lo + hi)
    th1, th2 = decouple(strong, 0.0, k, 50.0)
    dl = max(model.tendon_stretch(strong.actuator, 0.0, th1, th2))
    assert model.spring_force(P.spring, dl) <= P.spring.max_tension * (1 + 1e-9)
    th1, th2 = decouple(strong, 0.0, hi * 1.01, 50.0)
    dl = max(model.tendon_stretch(strong.actuator, 0.0, th1, th2))
    assert model.spring_force(P.spring, dl) > P.spring.max_tension
    assert math.isnan(tension_stiffness_interval(P, 1e4)[0])


def test_infeasible_load_gives_an_empty_interval():
    lo, hi = feasible_stiffness(P, 8.0)                   # more than 10 N m/rad can carry
    assert lo > hi


@pytest.mark.parametrize('k,interval,expected', [
    (5.0, (3.3, 10.0), 5.0), (1.0, (3.3, 10.0), 3.3), (12.0, (3.3, 10.0), 10.0),
    (5.0, (11.0, 10.0), 10.0)])
def test_nearest_policy(k, interval, expected):
    assert nearest_feasible(k, interval) == expected


def test_stiffness_rejection_reasons():
    assert stiffness_rejection(P, 5.0) is None
    assert 'outside the model range' in stiffness_rejection(P, 20.0)
    assert 'outside the model range' in stiffness_rejection(P, 0.1)
    assert 'finite' in stiffness_rejection(P, math.nan)
    assert 'infeasible' in stiffness_rejection(P, 2.0, load_torque=0.75)
    assert stiffness_rejection(P, 2.0, load_torque=0.0) is None


def test_slew_limits_each_step():
    assert_allclose(slew(np.array([0.0, 1.0]), np.array([1.0, 0.0]), 2.0, 0.1), [0.2, 0.8])
    assert_allclose(slew(np.array([0.0]), np.array([0.05]), 2.0, 0.1), [0.05])


def test_config_validation():
    assert DecouplerConfig().validate() == []
    problems = DecouplerConfig(stiffness_policy='soft', max_position_rate=0.0).validate()
    assert any('stiffness_policy' in p for p in problems)
    assert any('max_position_rate' in p for p in problems)


def test_decoupler_starts_where_the_arm_is():
    core = Decoupler(P)
    q0 = np.array([0.3, -0.2])
    core.reset(q0, [4.0, 4.0])
    out = core.update(0.002, q0, [4.0, 4.0])
    load = model.gravity_torques(P, *q0)
    for j in range(2):
        assert_allclose(out.theta[2 * j:2 * j + 2], decouple(P, q0[j], 4.0, load[j]), atol=1e-12)
        assert model.equilibrium(P, *out.theta[2 * j:2 * j + 2], load[j]) == \
            pytest.approx(q0[j], abs=1e-9)
    assert_allclose(out.theta_rate, 0.0)


def test_decoupler_slews_position_and_stiffness():
    cfg = DecouplerConfig(max_position_rate=1.0, max_stiffness_rate=5.0)
    core = Decoupler(P, cfg)
    core.reset([0.0, 0.0], [2.0, 2.0])
    dt = 0.01
    out = core.update(dt, [1.0, 0.0], [6.0, 2.0])
    assert_allclose(out.q_command, [0.01, 0.0])
    assert_allclose(out.stiffness_effective, [2.05, 2.0])
    for _ in range(200):
        out = core.update(dt, [1.0, 0.0], [6.0, 2.0])
    assert_allclose(out.q_command, [1.0, 0.0])
    assert out.stiffness_effective[0] == pytest.approx(6.0)
    # The motor-angle rate is the derivative of the slewed commands: zero once settled.
    assert_allclose(out.theta_rate, 0.0, atol=1e-9)


def test_decoupler_raises_infeasible_stiffness_and_flags_it():
    core = Decoupler(P)
    core.reset([1.0, 0.0], [1.0, 5.0])
    out = core.update(0.002, [1.0, 0.0], [1.0, 5.0])
    lo = feasible_stiffness(P, model.gravity_torques(P, 1.0, 0.0)[0])[0]
    assert out.stiffness_effective[0] == pytest.approx(lo)
    assert out.flags[0] & FLAG_STIFFNESS_ADJUSTED and not out.flags[0] & FLAG_INFEASIBLE
    assert out.flags[1] == 0


def test_gravity_compensation_off_uses_no_load():
    core = Decoupler(P, DecouplerConfig(gravity_compensation=False))
    core.reset([1.0, 0.5], [5.0, 5.0])
    out = core.update(0.002, [1.0, 0.5], [5.0, 5.0])
    assert_allclose(out.load_torque, 0.0)
    assert model.equilibrium_offset(P, out.theta[0], out.theta[1]) == pytest.approx(1.0)


def test_motor_load_torque_is_the_spring_load_at_equilibrium():
    core = Decoupler(P)
    core.reset([0.8, 0.3], [6.0, 3.0])
    out = core.update(0.002, [0.8, 0.3], [6.0, 3.0])
    q = out.q_command
    for j in range(2):
        expected = model.motor_load_torques(P, q[j], out.theta[2 * j], out.theta[2 * j + 1])
        assert_allclose(out.motor_load_torque[2 * j:2 * j + 2], expected, rtol=1e-12)


def test_position_correction_integrates_the_error_and_is_clamped():
    cfg = DecouplerConfig(position_correction_gain=2.0, position_correction_limit=0.05)
    core = Decoupler(P, cfg)
    core.reset([0.5, 0.0], [5.0, 5.0])
    core.update(0.01, [0.5, 0.0], [5.0, 5.0], q_measured=[0.49, 0.0])
    assert_allclose(core.correction, [2.0 * 0.01 * 0.01, 0.0])
    for _ in range(1000):
        core.update(0.01, [0.5, 0.0], [5.0, 5.0], q_measured=[0.4, 0.0])
    assert_allclose(core.correction, [0.05, 0.0])


def test_mass_matrix_matches_the_two_link_formula():
    m = model.mass_matrix(P, 0.0)
    u, f = P.upper_arm, P.forearm
    m22 = f.inertia + f.mass * f.com ** 2
    assert m[1, 1] == pytest.approx(m22)
    assert m[0, 1] == pytest.approx(m22 + f.mass * u.length * f.com)
    assert m[0, 0] == pytest.approx(u.inertia + u.mass * u.com ** 2 + f.inertia
                                    + f.mass * (u.length + f.com) ** 2)
    assert_allclose(model.mass_matrix(P, 0.7), model.mass_matrix(P, 0.7).T)


@pytest.mark.parametrize('zeta', [0.3, 0.5, 1.0])
def test_damping_shift_adds_the_damping_for_the_target_ratio(zeta):
    core = Decoupler(P, DecouplerConfig(damping_ratio=zeta))
    k = np.array([6.0, 4.0])
    q, dq = np.array([0.5, 0.3]), np.array([0.8, -0.4])
    shift = core.damping_shift(k, q, dq)
    inertia = np.diag(model.mass_matrix(P, 0.3))
    added = 2 * zeta * np.sqrt(k * inertia) - np.array([0.04, 0.04])
    # Spring torque change K * shift is the added viscous torque -D_add * dq.
    assert_allclose(k * shift, -added * dq, rtol=1e-12)


def test_damping_off_or_without_velocity_shifts_nothing():
    assert_allclose(Decoupler(P, DecouplerConfig(damping_ratio=0.0)).damping_shift(
        np.array([5.0, 5.0]), [0.1, 0.1], [1.0, 1.0]), 0.0)
    assert_allclose(Decoupler(P).damping_shift(np.array([5.0, 5.0]), [0.1, 0.1], None), 0.0)


def test_theta_rate_is_differenced_over_at_least_a_millisecond():
    """An update right after another (dt = 20 us) must not blow up theta_dot_d."""
    core = Decoupler(P, DecouplerConfig(damping_ratio=0.5))
    core.reset([0.4, 0.2], [5.0, 5.0])
    before = core.update(0.002, [0.4, 0.2], [5.0, 5.0], [0.4, 0.2], [0.0, 0.0])
    out = core.update(2e-5, [0.4, 0.2], [5.0, 5.0], [0.4, 0.2], [0.01, 0.0])
    step = np.subtract(out.theta, before.theta)
    assert_allclose(out.theta_rate, step / 1e-3, rtol=1e-12)
    # 50x less than differencing over the 20 us itself would give
    assert np.max(np.abs(out.theta_rate)) <= np.max(np.abs(step)) / 2e-5 / 50 * (1 + 1e-12)

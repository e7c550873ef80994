"""Pins eq. 15 and the feasible set (vsa_arm_control.equilibrium, pure).

Decoupling then evaluating eqs. 12-13 returns (q_d, K_d); the spring torque at
q_d equals the load; the stiffness interval is right on analytic cases (the
Table I shoulder link at q = 1 rad needs K >= 3.30 N m/rad); a minimum stretch
raises the bound as its closed form says; the torque windows are the loads
at which a tendon reaches its minimum / maximum stretch; JointSprings, the
control loop's form with its constants worked out once, gives the functions'
results to the last bit.
"""

from dataclasses import replace
import math
import random

import pytest

from vsa_arm_control import model
from vsa_arm_control.equilibrium import JointSprings, decouple, feasible_stiffness, half_stretch, \
    min_stretch, nearest_feasible, stiffness_of_motors, stiffness_rejection, taut_stiffness_min, \
    taut_window, tension_stiffness_interval, tension_window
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
    interval = feasible_stiffness(P, 0.75)
    assert 'infeasible' in stiffness_rejection(P, 2.0, interval)
    assert stiffness_rejection(P, 2.0, feasible_stiffness(P, 0.0)) is None


def test_a_minimum_stretch_keeps_the_unloaded_tendon_that_far_stretched():
    dl_min = min_stretch(P, 3.0)
    assert model.spring_force(P.spring, dl_min) == pytest.approx(3.0)
    load = 0.75
    k = taut_stiffness_min(P, load, dl_min)
    assert k > taut_stiffness_min(P, load)
    th1, th2 = decouple(P, 1.0, k, load)
    assert min(model.tendon_stretch(P.actuator, 1.0, th1, th2)) == pytest.approx(dl_min, abs=1e-12)
    assert min_stretch(P, 0.0) == 0.0                 # below the preload: the fit's edge


@pytest.mark.parametrize('k', [2.0, 5.0, 9.0])
def test_torque_windows_are_where_a_tendon_reaches_its_bound(k):
    dl_min, dl_max = 0.002, 0.05
    w = taut_window(P, k, dl_min)
    th1, th2 = decouple(P, 0.0, k, w)
    assert min(model.tendon_stretch(P.actuator, 0.0, th1, th2)) == pytest.approx(dl_min)
    w = tension_window(P, k, dl_max)
    th1, th2 = decouple(P, 0.0, k, w)
    assert max(model.tendon_stretch(P.actuator, 0.0, th1, th2)) == pytest.approx(dl_max)
    assert half_stretch(P, k) == pytest.approx(0.5 * P.actuator.motor_pulley_radius *
                                               model.sum_from_stiffness(P, k))


def test_stiffness_of_motors_is_eq12_clipped():
    assert stiffness_of_motors(P, 0.5, 0.5) == pytest.approx(model.stiffness_from_sum(P, 1.0))
    assert stiffness_of_motors(P, -1.0, -1.0) == P.stiffness_min
    assert stiffness_of_motors(P, 9.0, 9.0) == P.stiffness_max


def test_joint_springs_equal_the_module_functions_to_the_last_bit():
    """JointSprings (the control loop's form) gives exactly what the functions give."""
    rng = random.Random(5)
    params = (P, model.with_overrides(P, {'spring.a': 3.9e4,
                                          'actuator.joint_pulley_radius': 0.035}))
    for p in params:
        for dl_min, dl_max in ((0.0, None), (min_stretch(p, 3.0), 0.05)):
            springs = JointSprings(p, dl_min, dl_max)
            for _ in range(500):
                k, load, q_d = rng.uniform(0.3, 11.0), rng.uniform(-40.0, 40.0), rng.uniform(-2, 2)
                assert springs.interval(load) == feasible_stiffness(p, load, dl_min, dl_max)
                assert springs.half_stretch(k) == half_stretch(p, k)
                assert springs.taut_window(k) == taut_window(p, k, dl_min)
                assert springs.windows(k) == (taut_window(p, k, dl_min),
                                              tension_window(p, k, dl_max))
                assert springs.motor_angles(q_d, k) == decouple(p, q_d, k, 0.0)
    lo, hi = JointSprings(P).interval(1e6)                    # no K holds that load
    assert lo > hi and hi == -math.inf

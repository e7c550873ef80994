"""Pins the decoupler's behaviour (vsa_arm_control.decoupler, pure).

It starts holding the measured position at the stiffness the motors give; at
rest its motor targets are eq. 15 for the reference and the gravity load, with
the spring load Rs F as feed-forward torque; setpoints outside the joint
limits are refused; an infeasible K_d is raised (and flagged) into the
interval that keeps both tendons at the minimum tension, and a later higher
K_d is used as it is (the load's floor does not add to it); a load it does not
model is learnt by the integral, clamped, and not during a swing; the damping
it injects follows the design rule and is bounded (by the motors' torque, or
the drives' acceleration limit when lower); a push the motors cannot
hold makes the reference slip with the arm, and a long one is given way to; a
setpoint timeout holds the reference where it is; new settings take effect
in what it derives from them (the feasible interval).
"""

from dataclasses import replace
import math

import pytest

from vsa_arm_control import model
from vsa_arm_control.decoupler import CONFIG_SCHEMA, FLAG_HOLDING, FLAG_STIFFNESS_ADJUSTED, \
    Decoupler, DecouplerConfig
from vsa_arm_control.impedance import damping_limit
from vsa_arm_control.equilibrium import decouple, feasible_stiffness, max_tension, min_stretch, \
    stiffness_of_motors, taut_stiffness_min
from vsa_arm_control.model import ArmParams

P = ArmParams()


def started(q=(0.3, -0.2), theta=(0.6, 0.5, 0.4, 0.45), config=DecouplerConfig()):
    core = Decoupler(P, config)
    core.start(0.0, q, theta)
    return core


def settle(core, seconds=3.0, t0=0.0, dt=0.002):
    """Update with the arm following the reference exactly, for ``seconds``."""
    t = t0
    while t < t0 + seconds:
        (q, dq, _), _ = core.reference.sample(t)
        out = core.update(t, q, dq)
        t += dt
    return out, t


def test_starts_holding_the_measured_position_and_motor_stiffness():
    core = started()
    (targets, status, _) = core.update(0.0, (0.3, -0.2), (0.0, 0.0))
    assert [s.q_command for s in status] == pytest.approx([0.3, -0.2])
    k0 = stiffness_of_motors(P, 0.6, 0.5)
    assert status[0].stiffness_requested == pytest.approx(k0)


def test_a_setpoint_before_the_start_is_kept_and_planned_to_from_the_measured_start():
    core = Decoupler(P, DecouplerConfig())
    core.set_joint_setpoint(0.0, [0.5, None])        # the shoulder only; nothing measured yet
    core.start(0.0, (0.3, -0.2), (0.6, 0.5, 0.4, 0.45))
    assert core.reference.target[:2] == pytest.approx([0.5, -0.2])   # elbow keeps its q
    (q, _, _), _ = core.reference.sample(0.0)
    assert list(q) == pytest.approx([0.3, -0.2])       # it starts where the arm is
    _, t = settle(core, 4.0)
    (q, _, _), _ = core.reference.sample(t)
    assert list(q) == pytest.approx([0.5, -0.2])


def test_at_rest_the_targets_are_eq15_for_the_gravity_load():
    core = started()
    core.set_stiffness(0.0, (6.0, 4.0))
    core.set_joint_setpoint(0.0, (0.5, 0.2))
    (targets, status, _), t = settle(core)
    load = model.gravity_torques(P, 0.5, 0.2)
    for j, k in enumerate((6.0, 4.0)):
        th1, th2 = decouple(P, 0.5 if j == 0 else 0.2, k, float(load[j]))
        assert targets.theta[2 * j:2 * j + 2] == pytest.approx((th1, th2), abs=1e-6)
        # feed-forward: the spring load on each motor at that equilibrium
        f1, f2 = model.tendon_tensions(P, 0.5 if j == 0 else 0.2, th1, th2)
        rs = P.actuator.motor_pulley_radius
        assert targets.effort[2 * j:2 * j + 2] == pytest.approx((rs * f1, rs * f2), abs=1e-6)
    assert targets.theta_rate == pytest.approx((0.0,) * 4, abs=1e-9)


def test_setpoint_outside_the_joint_limits_is_refused_with_the_range():
    core = started()
    reason = core.setpoint_rejection({'shoulder': 2.5}, ('shoulder', 'elbow'))
    assert 'shoulder 2.5 rad outside the joint limits [-2, 2] rad' == reason
    assert core.setpoint_rejection({'elbow': 1e9}, ('shoulder', 'elbow'))
    assert core.setpoint_rejection({'shoulder': 1.9, 'elbow': -1.9},
                                   ('shoulder', 'elbow')) is None


def test_infeasible_stiffness_is_raised_to_keep_the_minimum_tension():
    config = DecouplerConfig(torque_margin=0.0)
    core = started(config=config)
    core.set_stiffness(0.0, (2.0, 5.0))
    core.set_joint_setpoint(0.0, (1.2, 0.0))
    (targets, status, _), _ = settle(core, seconds=6.0)
    load = float(model.gravity_torques(P, 1.2, 0.0)[0])
    need = taut_stiffness_min(P, load, min_stretch(P, config.min_tension))
    assert status[0].stiffness_effective == pytest.approx(need, rel=1e-3)
    assert status[0].flags & FLAG_STIFFNESS_ADJUSTED
    assert status[0].tension_margin == pytest.approx(0.0, abs=0.05)
    th = targets.theta[:2]
    assert min(model.tendon_tensions(P, 1.2, *th)) == pytest.approx(3.0, abs=0.05)


def test_a_higher_stiffness_after_a_raise_is_used_as_it_is_not_on_top_of_the_raise():
    core = started()
    core.set_stiffness(0.0, (1.0, 5.0))
    core.set_joint_setpoint(0.0, (1.2, 0.0))
    (_, status, _), t = settle(core, seconds=6.0)
    assert status[0].stiffness_effective > 1.5                  # raised for the load
    core.set_stiffness(t, (7.0, 5.0))
    used = []
    t_end = t + 4.0
    while t < t_end:
        (q, dq, _), _ = core.reference.sample(t)
        _, status, _ = core.update(t, q, dq)
        used.append(status[0].stiffness_effective)
        t += 0.002
    assert max(used) <= 7.0 + 1e-6 and used[-1] == pytest.approx(7.0)


def _held(core, t, q, seconds, dt=0.002):
    """Update with the arm held still at q (a push) for ``seconds``."""
    for _ in range(int(round(seconds / dt))):
        out = core.update(t, q, (0.0, 0.0))
        t += dt
    return out, t


def test_a_push_beyond_what_the_motors_hold_makes_the_reference_slip_with_the_arm():
    core = started(q=(0.5, 0.0), theta=(1.0, 1.0, 1.0, 1.0))
    core.set_stiffness(0.0, (4.0, 5.0))
    _, t = settle(core, seconds=3.0)
    (targets, status, _), t = _held(core, t, (-1.5, 0.0), 0.01)
    # the reference has left the setpoint towards the arm
    assert -1.5 < status[0].q_command < 0.4
    # ... and the longer the push, the less the spring is wound up (the clutch gives
    # way): the spring torque K (phi_d - q) asked of the motors falls
    early = status[0].stiffness_effective * (_equilibrium_of(targets, 0) + 1.5)
    (targets, status, _), t = _held(core, t, (-1.5, 0.0), 1.0)
    late = status[0].stiffness_effective * (_equilibrium_of(targets, 0) + 1.5)
    assert late < 0.5 * early
    # released (the arm follows its reference again) it plans back to the setpoint
    (_, status, _), t = settle(core, seconds=4.0, t0=t)
    assert status[0].q_command == pytest.approx(0.5, abs=1e-6)


def test_an_unknown_load_is_learnt_by_the_clamped_integral():
    core = started(q=(0.5, 0.0), theta=(1.0, 1.0, 1.0, 1.0))
    t = 0.0
    for _ in range(500):   # held 0.05 rad low by a load it does not know
        _, status, _ = core.update(t, (0.45, 0.0), (0.0, 0.0))
        t += 0.002
    assert status[0].load_estimate > 0.1
    for _ in range(20000):
        _, status, _ = core.update(t, (0.2, 0.0), (0.0, 0.0))
        t += 0.002
    assert status[0].load_estimate == pytest.approx(DecouplerConfig().load_integral_limit)


def test_the_integral_does_not_learn_during_a_swing():
    core = started(q=(0.5, 0.0), theta=(1.0, 1.0, 1.0, 1.0))
    _, status, _ = core.update(0.0, (0.4, 0.0), (3.0, 0.0))
    _, status, _ = core.update(0.002, (0.4, 0.0), (3.0, 0.0))
    assert status[0].load_estimate == 0.0


@pytest.mark.parametrize('ratio,expected', [(0.0, 0.8), (0.2, 0.58), (0.5, 0.25), (2.0, 0.1)])
def test_damping_limit_follows_the_cascade_analysis(ratio, expected):
    assert damping_limit(ratio) == pytest.approx(expected)


def _equilibrium_of(targets, j):
    th1, th2 = targets.theta[2 * j:2 * j + 2]
    return model.equilibrium_offset(P, th1, th2)


def test_injected_damping_moves_the_equilibrium_against_the_velocity_and_is_bounded():
    core = started(q=(0.0, 0.0), theta=(1.0, 1.0, 1.0, 1.0))
    rest, _, _ = core.update(0.0, (0.0, 0.0), (0.0, 0.0))
    slow, _, _ = core.update(0.002, (0.0, 0.0), (0.1, 0.0))
    k = stiffness_of_motors(P, 1.0, 1.0)
    m = model.mass_matrix(P, 0.0)[0][0]
    zeta = min(0.7, damping_limit(math.sqrt(k / m) / DecouplerConfig().motor_bandwidth))
    d_inj = 2 * zeta * math.sqrt(k * m) - P.upper_arm.damping
    shift = _equilibrium_of(slow, 0) - _equilibrium_of(rest, 0)
    assert shift == pytest.approx(-d_inj * 0.1 / k, rel=1e-3)
    fast, _, _ = core.update(0.004, (0.0, 0.0), (50.0, 0.0))
    fast_more, _, _ = core.update(0.006, (0.0, 0.0), (100.0, 0.0))
    # beyond the motors' reach the damping torque stops growing
    assert abs(_equilibrium_of(fast, 0) - _equilibrium_of(fast_more, 0)) < 1e-9


def test_setpoint_timeout_holds_where_the_reference_is():
    core = started(q=(0.0, 0.0), theta=(1.0, 1.0, 1.0, 1.0),
                   config=DecouplerConfig(setpoint_timeout=0.1))
    core.set_joint_setpoint(0.0, (1.0, 0.0))
    timed_out = False
    t = 0.0
    while not timed_out:
        t += 0.002
        _, status, timed_out = core.update(t, (0.0, 0.0), (0.0, 0.0))
    assert t == pytest.approx(0.1, abs=0.005)
    _, status, _ = core.update(3.0, (0.0, 0.0), (0.0, 0.0))
    assert status[0].flags & FLAG_HOLDING
    assert status[0].q_command < 0.5                   # it did not go on to 1.0 rad
    core.set_joint_setpoint(3.0, (0.2, 0.0))
    _, status, _ = core.update(3.002, (0.0, 0.0), (0.0, 0.0))
    assert not status[0].flags & FLAG_HOLDING


def test_config_comes_from_the_schema_and_refuses_bad_values():
    assert DecouplerConfig.from_values({}) == DecouplerConfig()
    config = DecouplerConfig.from_values({'trajectory.max_velocity': [1.0, 1.5]})
    assert config.limits.velocity == (1.0, 1.5)
    with pytest.raises(ValueError, match='damping_ratio'):
        DecouplerConfig.from_values({'damping_ratio': -1.0})
    with pytest.raises(ValueError, match='stiffness_policy'):
        DecouplerConfig.from_values({'stiffness_policy': 'soft'})
    assert {p.name for p in CONFIG_SCHEMA} >= {'damping_ratio', 'min_tension'}


def test_gravity_compensation_off_holds_no_gravity_load():
    core = started(config=replace(DecouplerConfig(), gravity_compensation=False,
                                  inertia_feedforward=False, load_integral_time=0.0))
    core.set_stiffness(0.0, (6.0, 6.0))
    core.set_joint_setpoint(0.0, (0.5, 0.0))
    (targets, _, _), _ = settle(core)
    assert _equilibrium_of(targets, 0) == pytest.approx(0.5, abs=1e-6)


def test_stiffness_the_path_needed_is_given_back_at_the_target():
    core = started(q=(1.2, 0.0), theta=(1.0, 1.0, 1.0, 1.0))
    core.set_stiffness(0.0, (2.0, 5.0))
    core.set_joint_setpoint(0.0, (0.0, 0.0))
    assert core.reference.target[2] > 4.0                 # raised for the start of the path
    (_, status, _), _ = settle(core, seconds=8.0)
    at_target = max(2.0, core.feasible_interval(0.0)[0])     # hanging: only the margins
    assert status[0].stiffness_effective == pytest.approx(at_target, abs=1e-3)
    assert at_target < 3.0


def test_motor_targets_stay_bounded_whatever_the_measured_state():
    core = started(q=(0.5, 0.0), theta=(1.0, 1.0, 1.0, 1.0))
    for q, dq in (((40.0, -30.0), (100.0, -100.0)), ((-3.0, 3.0), (0.0, 0.0))):
        targets, _, _ = core.update(0.01, q, dq)
        assert all(abs(th) < 10.0 for th in targets.theta), targets.theta


def test_a_jump_of_the_measured_arm_never_asks_more_than_the_motors_top_speed():
    """theta_dot_d is clipped to MOTOR_SETPOINT_RATE (what the PIDs accept): a restart
    that finds the arm elsewhere must not produce a setpoint every PID refuses."""
    from vsa_arm_control.inputs import MOTOR_SETPOINT_RATE
    dec = Decoupler(ArmParams(), DecouplerConfig())
    dec.start(0.0, (0.5, 0.2), (2.2, -0.4, 1.0, 0.1))
    dec.set_stiffness(0.0, (6.0, 4.0))
    dec.update(0.002, (0.5, 0.2), (0.0, 0.0))
    targets, _, _ = dec.update(0.004, (-1.5, -2.0), (-20.0, -30.0))   # the arm fell
    assert max(abs(v) for v in targets.theta_rate) <= MOTOR_SETPOINT_RATE.high


def test_new_settings_change_the_feasible_interval_as_the_functions_say():
    """What the decoupler works out once from its settings follows a configure."""
    core = started()
    cfg = replace(DecouplerConfig(), min_tension=12.0, torque_margin=0.4,
                  motor_torque_reserve=0.6)
    before = core.feasible_interval(1.0)
    core.configure(cfg, 0.1)
    dl_max = model.spring_stretch(P.spring, max_tension(P, 0.6))
    expected = feasible_stiffness(P, 1.4, min_stretch(P, 12.0), dl_max)
    assert core.feasible_interval(1.0) == expected != before
    assert expected[0] > before[0]              # more margin: a stiffer least K


def test_a_drive_acceleration_limit_scales_the_bounded_damping_and_configure_applies_it():
    """A fast swing (q_dot = 3 rad/s at K = 5, where the damping is bounded): the motor
    targets move from their rest values by the bounded damping torque over K, so a
    motor_acceleration_limit of 40 rad/s^2 scales that move by 0.3 * 40 * Rs / RJ over
    0.3 * tau_max / J * Rs / RJ; configure() applies it as the constructor does."""
    def targets(config, q_dot, configure=None):
        core = Decoupler(P, config)
        if configure is not None:
            core.configure(configure)
        core.stiffness_requested = [5.0, 5.0]
        core.start(0.0, [0.3, -0.2], [0.6, 0.4, 0.5, 0.5])
        core.update(0.002, [0.3, -0.2], [0.0, 0.0])
        return core.update(0.004, [0.3, -0.2], [q_dot, 0.0])[0].theta
    plain = DecouplerConfig()
    limited = replace(plain, motor_acceleration_limit=40.0)
    act = P.actuator
    ratio = 40.0 / (act.motor_torque_limit / act.motor_inertia)
    move = [a - b for a, b in zip(targets(plain, 3.0), targets(plain, 0.0))]
    move_limited = [a - b for a, b in zip(targets(limited, 3.0), targets(limited, 0.0))]
    assert abs(move[0]) > 0.1                          # the swing moves the shoulder motors
    assert move_limited == pytest.approx([ratio * m for m in move], abs=1e-9)
    assert targets(plain, 3.0, configure=limited) == targets(limited, 3.0)

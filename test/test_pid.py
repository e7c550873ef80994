"""The pure motor PID (vsa_arm_control.pid), against hand-computed outputs.

Pins: the P, PI, PID and feed-forward terms of the control law in the module
docstring; derivative on measurement (no kick on a setpoint step) from the
measured velocity or the filtered difference; the integral clamp and each
anti-windup strategy (the integral stops growing while the output is
saturated); dt <= 0 and non-finite input keep the last output and the state;
gain validation with a reason; bumpless gain changes and bumpless reset.
"""

import math

from numpy.testing import assert_allclose
import pytest

from vsa_arm_control.pid import Gains, Pid, gains_errors, gains_with

# Plain gains so the arithmetic is easy to follow; defaults elsewhere.
PLAIN = Gains(p=2.0, i=0.0, d=0.0, i_clamp_max=100.0, i_clamp_min=-100.0,
              u_clamp_max=100.0, u_clamp_min=-100.0, antiwindup_strategy='none',
              tracking_time_constant=0.0, derivative_filter_tau=0.0,
              velocity_feedforward=0.0, proportional_error_limit=0.0)


def pid_with(**changes):
    return Pid(gains_with(PLAIN, changes))


@pytest.mark.parametrize('setpoint, measurement, expected', [
    (1.0, 0.25, 1.5),       # 2 * 0.75
    (0.0, 0.5, -1.0),
    (0.3, 0.3, 0.0),
])
def test_p_step(setpoint, measurement, expected):
    pid = pid_with()
    assert_allclose(pid.update(setpoint, measurement, 0.01), expected, rtol=1e-15)
    assert pid.terms.error == pytest.approx(setpoint - measurement)


def test_the_p_term_error_is_clamped_so_large_errors_close_at_a_bounded_speed():
    pid = pid_with(p=800.0, d=13.0, proportional_error_limit=0.05, braking_deceleration=0.0)
    assert pid.update(1.0, 0.0, 1e-3, 0.0, 0.0) == pytest.approx(800.0 * 0.05)
    assert pid.terms.error == 1.0                         # the error itself is reported
    # at the clamp the P term balances the D term at p e_max / d = 3.08 rad/s
    assert pid.update(1.0, 0.0, 1e-3, 0.0, 40.0 / 13.0) == pytest.approx(0.0)
    assert pid_with(p=800.0, proportional_error_limit=0.05).update(0.01, 0.0, 1e-3) == \
        pytest.approx(8.0)                                # inside it: plain P


@pytest.mark.parametrize('error', [0.06, 1.0, -3.0])
def test_beyond_the_linear_range_a_large_error_closes_at_a_speed_it_can_brake_from(error):
    a, v0 = 40.0, 800.0 * 0.05 / 13.0
    pid = pid_with(p=800.0, d=13.0, proportional_error_limit=0.05, braking_deceleration=a)
    speed = math.sqrt(v0 ** 2 + 2.0 * a * (abs(error) - 0.05))    # v^2 = v0^2 + 2 a s
    # the P term balances the D term at that closing speed (towards the target)
    assert pid.update(error, 0.0, 1e-3, 0.0, math.copysign(speed, error)) == \
        pytest.approx(0.0, abs=1e-9)
    assert abs(pid.terms.p) > 800.0 * 0.05                   # more than the clamp alone
    # continuous where the linear range ends
    edge = pid_with(p=800.0, d=13.0, proportional_error_limit=0.05, braking_deceleration=a)
    assert edge.update(0.05 + 1e-9, 0.0, 1e-3) == pytest.approx(40.0, rel=1e-6)


def test_pi_step_integrates_after_each_sample():
    # p = 2, i = 10, e = 1, dt = 0.1: I_0 = 0, I_k+1 = I_k + 10 * 1 * 0.1 -> 2, 3, 4
    pid = pid_with(i=10.0)
    outputs = [pid.update(1.0, 0.0, 0.1) for _ in range(3)]
    assert_allclose(outputs, [2.0, 3.0, 4.0], rtol=1e-12)
    assert_allclose(pid.i_term, 3.0, rtol=1e-12)
    assert_allclose(pid.terms.i, 2.0, rtol=1e-12)     # the term the last output used


def test_pid_step_with_measured_velocity():
    # e = 1, theta_dot = 2: 2 * 1 + 0 - 0.5 * 2 = 1.0; then I = 10 * 0.1 = 1 -> 2.0
    pid = pid_with(i=10.0, d=0.5)
    assert_allclose(pid.update(1.0, 0.0, 0.1, measured_velocity=2.0), 1.0, rtol=1e-12)
    assert_allclose(pid.update(1.0, 0.0, 0.1, measured_velocity=2.0), 2.0, rtol=1e-12)
    assert pid.terms._asdict() == pytest.approx(
        dict(error=1.0, p=2.0, i=1.0, d=-1.0, output=2.0, feedforward=0.0, unsaturated=2.0))


@pytest.mark.parametrize('tau, expected_velocity', [
    (0.0, 1.0),      # raw difference (0.1 - 0) / 0.1
    (0.1, 0.5),      # dt / (tau + dt) = 0.5 of the raw difference
])
def test_filtered_difference_when_no_velocity(tau, expected_velocity):
    pid = pid_with(p=0.0, d=2.0, derivative_filter_tau=tau)
    assert pid.update(0.0, 0.0, 0.1) == 0.0          # first sample: nothing to difference
    assert_allclose(pid.update(0.0, 0.1, 0.1), -2.0 * expected_velocity, rtol=1e-12)


def test_velocity_feedforward():
    pid = pid_with(p=0.0, velocity_feedforward=3.0)
    assert_allclose(pid.update(0.0, 0.0, 0.01, setpoint_velocity=0.5), 1.5, rtol=1e-15)
    assert pid.terms.feedforward == pytest.approx(1.5)


@pytest.mark.parametrize('measured', [True, False])
def test_no_derivative_kick_on_setpoint_step(measured):
    pid = pid_with(p=1.0, d=5.0)
    velocity = 0.0 if measured else None
    for _ in range(3):
        pid.update(0.0, 0.2, 0.001, measured_velocity=velocity)
    out = pid.update(1.0, 0.2, 0.001, measured_velocity=velocity)   # setpoint step 0 -> 1
    assert pid.terms.d == 0.0
    assert_allclose(out, 0.8, rtol=1e-12)             # p e only


def test_output_clamp():
    pid = pid_with(p=10.0, u_clamp_max=1.0, u_clamp_min=-0.5)
    assert pid.update(1.0, 0.0, 0.01) == 1.0
    assert pid.update(-1.0, 0.0, 0.01) == -0.5
    assert pid.terms.unsaturated == pytest.approx(-10.0)


# Saturated for good: p = 1, e = 5 -> p e = 5 against |u| <= 1, i = 10, dt = 0.01.
# none: I climbs 0.5 per sample to the integral clamp 2.0 and stops there;
# back_calculation, T_t = 0.1: fixed point 10*5*0.01 + 0.1 (1 - (5 + I)) = 0 -> I = 1.0;
# conditional_integration: saturated and e pushes further -> I frozen at 0.
@pytest.mark.parametrize('strategy, bounded_i', [
    ('none', 2.0),
    ('back_calculation', 1.0),
    ('conditional_integration', 0.0),
])
def test_windup_integral_stops_growing_while_saturated(strategy, bounded_i):
    pid = pid_with(p=1.0, i=10.0, u_clamp_max=1.0, u_clamp_min=-1.0, i_clamp_max=2.0,
                   i_clamp_min=-2.0, antiwindup_strategy=strategy,
                   tracking_time_constant=0.1)
    for _ in range(300):
        assert pid.update(5.0, 0.0, 0.01) == 1.0
    after_300 = pid.i_term
    for _ in range(300):
        pid.update(5.0, 0.0, 0.01)
    assert_allclose([after_300, pid.i_term], [bounded_i, bounded_i], atol=1e-9)


@pytest.mark.parametrize('strategy, first_output_after', [
    ('none', 1.0),                      # wound up to the clamp: still saturated, u = 2 -> 1
    ('back_calculation', 1.0),          # I = 1.0: u = 1.0, at the limit, not beyond
    ('conditional_integration', 0.0),   # nothing stored: no overshoot push at all
])
def test_windup_recovery(strategy, first_output_after):
    pid = pid_with(p=1.0, i=10.0, u_clamp_max=1.0, u_clamp_min=-1.0, i_clamp_max=2.0,
                   i_clamp_min=-2.0, antiwindup_strategy=strategy,
                   tracking_time_constant=0.1)
    for _ in range(300):
        pid.update(5.0, 0.0, 0.01)
    assert_allclose(pid.update(0.0, 0.0, 0.01), first_output_after, atol=1e-9)


def test_conditional_integration_integrates_out_of_saturation():
    # saturated high by the integral term, error negative: integrate (unwind)
    pid = pid_with(p=1.0, i=10.0, u_clamp_max=1.0, u_clamp_min=-1.0, i_clamp_max=5.0,
                   i_clamp_min=-5.0, antiwindup_strategy='none')
    for _ in range(40):
        pid.update(1.0, 0.0, 0.01)            # I = 4.0 (0.1 per sample)
    pid.set_gains(gains_with(pid.gains, {'antiwindup_strategy': 'conditional_integration'}))
    pid.update(-0.5, 0.0, 0.01)               # u* = -0.5 + 4 = 3.5 > 1, e < 0
    assert_allclose(pid.i_term, 4.0 - 0.05, rtol=1e-12)


def test_back_calculation_correction_never_overshoots():
    # T_t = 0.001 s < dt = 0.01 s: the correction is capped at the full excess
    pid = pid_with(p=1.0, i=0.0001, u_clamp_max=1.0, u_clamp_min=-1.0,
                   antiwindup_strategy='back_calculation', tracking_time_constant=0.001)
    pid.update(3.0, 0.0, 0.01)                # u* = 3, u = 1: I = 0 + 3e-6 + (1 - 3)
    assert_allclose(pid.i_term, -2.0 + 3e-6, rtol=1e-12)


def test_integral_clamp():
    pid = pid_with(i=100.0, i_clamp_max=0.3, i_clamp_min=-0.2)
    for _ in range(10):
        pid.update(1.0, 0.0, 0.01)
    assert pid.i_term == 0.3
    for _ in range(10):
        pid.update(-1.0, 0.0, 0.01)
    assert pid.i_term == -0.2


@pytest.mark.parametrize('kwargs, field', [
    (dict(dt=0.0), 'dt'),
    (dict(dt=-0.001), 'dt'),
    (dict(dt=math.nan), 'dt'),
    (dict(dt=math.inf), 'dt'),
    (dict(setpoint=math.nan), 'setpoint'),
    (dict(measurement=math.inf), 'measurement'),
    (dict(setpoint_velocity=math.nan), 'setpoint_velocity'),
    (dict(measured_velocity=math.nan), 'measured_velocity'),
])
def test_bad_sample_keeps_output_and_state(kwargs, field):
    pid = pid_with(i=10.0, d=1.0, derivative_filter_tau=0.01)
    pid.update(1.0, 0.0, 0.01)
    pid.update(1.0, 0.01, 0.01)
    before = (pid.output, pid.terms, pid.i_term)
    sample = dict(setpoint=1.0, measurement=0.02, dt=0.01, setpoint_velocity=0.0,
                  measured_velocity=None)
    sample.update(kwargs)
    assert pid.update(**sample) == before[0]
    assert (pid.output, pid.terms, pid.i_term) == before
    assert pid.rejected.startswith(field)
    # the next good sample continues as if the bad one never came
    reference = pid_with(i=10.0, d=1.0, derivative_filter_tau=0.01)
    reference.update(1.0, 0.0, 0.01)
    reference.update(1.0, 0.01, 0.01)
    assert pid.update(1.0, 0.02, 0.01) == reference.update(1.0, 0.02, 0.01)
    assert pid.rejected is None


@pytest.mark.parametrize('changes, field', [
    (dict(i_clamp_min=0.5), 'i_clamp_min: 0.5 N m outside [-1000, 0]'),
    (dict(i_clamp_max=-0.1), 'i_clamp_max: -0.1 N m outside [0, 1000]'),
    (dict(u_clamp_min=1.0), 'u_clamp_min: 1 N m outside [-1000, 0]'),
    (dict(u_clamp_max=0.0, u_clamp_min=0.0), 'u_clamp_min < u_clamp_max'),
    (dict(p=-1.0), 'p: -1 N m/rad outside [0, 100000]'),
    (dict(d=math.nan), 'd: must be finite'),
    (dict(i=math.inf), 'i: must be finite'),
    (dict(derivative_filter_tau=-0.001), 'derivative_filter_tau'),
    (dict(tracking_time_constant=-1.0), 'tracking_time_constant'),
    (dict(antiwindup_strategy='bogus'), 'antiwindup_strategy: must be one of'),
    (dict(p='1.0'), 'p: must be a floating-point number'),
])
def test_gain_validation(changes, field):
    bad = gains_with(Gains(), changes)
    assert any(field in e for e in gains_errors(bad))
    with pytest.raises(ValueError, match=field.split(':')[0]):
        bad.validate()
    pid = Pid()
    with pytest.raises(ValueError):
        pid.set_gains(bad)
    assert pid.gains == Gains()                   # nothing changed
    with pytest.raises(ValueError):
        Pid(bad)


def test_defaults_are_valid():
    assert gains_errors(Gains()) == []
    assert Gains().u_clamp_max == 6.0 and Gains().u_clamp_min == -6.0   # motor torque limit


def test_gains_with_rejects_unknown_names():
    with pytest.raises(KeyError, match='kp'):
        gains_with(Gains(), {'kp': 1.0})


def test_automatic_tracking_time_constant():
    assert Gains(p=4.0, i=2.0, d=8.0).effective_tracking_time_constant() == 2.0   # sqrt(d/i)
    assert Gains(p=4.0, i=2.0, d=0.0).effective_tracking_time_constant() == 2.0   # p/i
    assert Gains(tracking_time_constant=0.3).effective_tracking_time_constant() == 0.3
    assert Gains(i=0.0).effective_tracking_time_constant() == math.inf


def test_gain_change_is_bumpless():
    pid = pid_with(i=10.0)
    pid.update(1.0, 0.0, 0.1)                 # u = 2, I -> 1
    pid.set_gains(gains_with(pid.gains, {'i': 50.0}))
    # the stored integral term (1.0) is kept: u = 2 + 1, not 2 + 50 * (sum e dt)
    assert_allclose(pid.update(1.0, 0.0, 0.1), 3.0, rtol=1e-12)
    assert_allclose(pid.i_term, 1.0 + 5.0, rtol=1e-12)


def test_setting_i_to_zero_drops_the_integral():
    pid = pid_with(i=10.0)
    pid.update(1.0, 0.0, 0.1)
    pid.set_gains(gains_with(pid.gains, {'i': 0.0}))
    assert pid.i_term == 0.0
    assert_allclose(pid.update(1.0, 0.0, 0.1), 2.0, rtol=1e-12)


def test_bumpless_reset_continues_the_output():
    pid = pid_with(i=10.0, d=0.5)
    pid.update(1.0, 0.0, 0.1, measured_velocity=1.0)
    last = pid.update(0.8, 0.1, 0.1, measured_velocity=1.0)
    pid.bumpless_reset()
    # same inputs again: the same output (the integral absorbed P + D + F)
    assert_allclose(pid.update(0.8, 0.1, 0.1, measured_velocity=1.0), last, rtol=1e-12)
    pid.bumpless_reset(output=0.25)            # take over from a controller giving 0.25 N m
    assert_allclose(pid.update(0.8, 0.1, 0.1, measured_velocity=1.0), 0.25, rtol=1e-12)


def test_bumpless_reset_respects_the_integral_clamp():
    pid = pid_with(i=10.0, i_clamp_max=0.5, i_clamp_min=-0.5)
    pid.update(1.0, 0.0, 0.1)                  # P = 2
    pid.bumpless_reset(output=3.0)             # needs I = 1.0, clamp allows 0.5
    assert pid.i_term == 0.5


def test_reset_zeroes_everything_or_keeps_the_integral():
    pid = pid_with(i=10.0)
    for _ in range(3):
        pid.update(1.0, 0.0, 0.1)
    pid.reset(save_i_term=True)
    assert pid.output == 0.0 and pid.i_term == pytest.approx(3.0)
    pid.reset()
    assert pid.output == 0.0 and pid.i_term == 0.0


@pytest.mark.parametrize('sample, field', [
    (dict(setpoint=math.inf, measurement=-math.inf), 'setpoint'),     # opposite infinities
    (dict(feedforward=math.nan), 'feedforward'),
    (dict(measured_velocity=-math.inf), 'measured_velocity'),
    (dict(setpoint=True), 'setpoint'),                                 # a bool is no number
    (dict(dt=0), 'dt'),
    (dict(setpoint='1.0'), 'setpoint'),
])
def test_a_sample_is_refused_whatever_the_types_of_its_values(sample, field):
    pid = pid_with()
    values = dict(setpoint=1.0, measurement=0.0, dt=0.01, setpoint_velocity=0.0,
                  measured_velocity=None, feedforward=0.0)
    values.update(sample)
    assert pid.update(**values) == 0.0 and pid.rejected.startswith(field)


def test_finite_values_are_accepted_whatever_their_types_or_their_sum():
    # ints, numpy floats and values whose sum overflows are finite numbers all the same
    import numpy as np
    assert pid_with().update(1, 0, 1) == 2.0                              # p = 2
    assert pid_with().update(np.float64(1.0), 0.0, 0.01) == 2.0
    big = pid_with()
    assert big.update(1e308, 1e308 - 1e292, 0.01, 0.0, 1e308) == 100.0       # u_clamp_max
    assert big.rejected is None

"""Pins the scenarios' ``--ros`` path: the node suite (in this process, joint_sim in
lockstep, simulated time) driven through ArmClient agrees with the pure loop.

Tolerances (docs/experiments.md): a command reaches the suite a step or two
after its time, through DDS, while the pure loop applies it at the step; the
plant, the decoupler and the PIDs are the same code at the same rates.
* impact_load (payload topic): shoulder trace within 0.01 rad at every
  step (0.003 rad RMS), max_deflection within 2 %, settling_time within 0.05 s;
* position_tracking's sine (a setpoint streamed at 500 Hz with its rate): the
  same trace bounds, rms_error within 5 %;
* collision (contact parameters of joint_sim, RK4 sub-steps of 0.25 ms): impact
  speed within 3 %, contact start within 5 ms, duration within 3 ms (the suite
  counts whole 2 ms steps in contact, the pure loop sub-steps), and the peak
  force within 3 % (both the largest at the RK4 sub-step ends of a ~6 ms pulse).
"""

import numpy as np
import pytest

from vsa_arm_bringup.scenarios import collision, impact_load, position_tracking
from vsa_arm_bringup.scenarios.runner import run_scenario


def both(module, runs):
    headless = run_scenario(module, runs=runs, progress=False)
    ros = run_scenario(module, 'ros', runs=runs, progress=False, timeout=120.0)
    return headless, ros


def close_traces(h, r):
    assert r.trace.source == 'ros' and len(r.trace.t) == len(h.trace.t)
    assert np.allclose(r.trace.t, h.trace.t, atol=1e-6)
    diff = r.trace.q[:, 0] - h.trace.q[:, 0]
    assert np.max(np.abs(diff)) < 0.01
    assert np.sqrt(np.mean(diff ** 2)) < 0.003


def test_impact_load_through_the_suite_agrees_with_the_pure_loop():
    (h,), (r,) = both(impact_load, impact_load.runs(quick=True))
    close_traces(h, r)
    assert r.metrics['max_deflection'] == pytest.approx(h.metrics['max_deflection'], rel=0.02)
    assert r.metrics['settling_time'] == pytest.approx(h.metrics['settling_time'], abs=0.05)
    assert r.metrics['stiffness_used'] == pytest.approx(h.metrics['stiffness_used'], rel=0.01)


def test_streamed_sine_through_the_suite_agrees_with_the_pure_loop():
    (h,), (r,) = both(position_tracking, position_tracking.runs(quick=True,
                                                                waveforms=('sine',)))
    close_traces(h, r)
    assert r.metrics['rms_error'] == pytest.approx(h.metrics['rms_error'], rel=0.05)


def test_collision_through_the_suite_agrees_with_the_pure_loop():
    (h,), (r,) = both(collision, collision.runs(quick=True, stiffness=(4.0,), duration=0.6))
    hm, rm = h.metrics, r.metrics
    assert hm['peak_contact_force'] > 100.0
    assert rm['impact_speed'] == pytest.approx(hm['impact_speed'], rel=0.03)
    assert rm['contact_time'] == pytest.approx(hm['contact_time'], abs=0.005)
    assert rm['contact_duration'] == pytest.approx(hm['contact_duration'], abs=0.003)
    assert rm['peak_contact_force'] == pytest.approx(hm['peak_contact_force'], rel=0.03)

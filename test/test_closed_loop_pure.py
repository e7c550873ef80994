"""Pins the control targets on the pure loop (decoupler -> 4 PIDs -> plant, no ROS).

Default config, both joints controlled, gravity on (vsa_arm_sim.experiments):

* a 0.6 rad shoulder step at K = 4, 6, 10 N m/rad: overshoot <= 5 %, within
  2 % in <= 0.8 s and within 0.01 rad in <= 1.0 s (K = 4 is raised by the
  decoupler to keep the tendons taut with margin at 0.6 rad: the targets apply
  to the K it uses, which the test reads back);
* a 1 rad, 4 s sine at K >= 4: RMS error <= 0.03 rad after the first period;
* 0.5 kg released onto the upper-arm tip at 80 deg: back within 0.01 rad in
  <= 2 s at K = 4 and 8;
* an 8 N m, 50 ms shoulder pulse, and a 20 N m push for 1 s (the arm is held
  at its end stop), anywhere in the feasible stiffness range: the arm comes
  back to rest at its setpoint (no limit cycle) and both tendons are taut
  again within 1 s of the end of the push; after the long push it returns no
  faster than its reference velocity limit allows (no fling);
* a 2 N m, 50 ms kick on the light elbow with one or two loop periods of
  extra actuation delay (a torque computed from one SYNC's states reaches
  the drives at the next on the rig): at rest afterwards, no motor limit cycle;
* with the damping switched off the arm rings, which is why it exists.
"""

import math

import numpy as np
import pytest

from vsa_arm_control.decoupler import DecouplerConfig
from vsa_arm_sim import experiments as ex


@pytest.mark.parametrize('stiffness', [4.0, 6.0, 10.0])
def test_shoulder_step_is_well_damped_and_fast(stiffness):
    r = ex.step(0, (0.0, 0.0), 0.6, (stiffness, 5.0))
    q = r.q[:, 0]
    assert ex.overshoot(r.t, q, 0.0, 0.6) <= 0.05
    assert ex.settling_time(r.t, q, 0.6, 0.02 * 0.6) <= 0.8
    assert ex.settling_time(r.t, q, 0.6, 0.01) <= 1.0
    assert r.stiffness_used[0] >= stiffness - 1e-9
    assert np.max(np.abs(r.q[:, 1])) <= 0.01                 # the elbow holds meanwhile


@pytest.mark.parametrize('joint,stiffness', [(0, 4.0), (0, 10.0), (1, 4.0)])
def test_sine_is_tracked_within_3_centiradians(joint, stiffness):
    k = [5.0, 5.0]
    k[joint] = stiffness
    r = ex.sine(joint, 1.0, 4.0, tuple(k), cycles=2.0)
    after = r.t >= 4.0
    wanted = np.sin(2 * math.pi * r.t[after] / 4.0)
    assert ex.rms(r.q[after, joint] - wanted) <= 0.03


@pytest.mark.parametrize('stiffness', [4.0, 8.0])
def test_unknown_tip_load_is_rejected_within_2_s(stiffness):
    q = (math.radians(80), 0.0)
    r = ex.load(0.5, q, (stiffness, 5.0))
    assert np.max(np.abs(r.q[:, 0] - q[0])) > 0.05           # it did sag first
    assert ex.settling_time(r.t, r.q[:, 0], q[0], 0.01) <= 2.0


@pytest.mark.parametrize('stiffness', [0.6, 4.0, 10.0])
@pytest.mark.parametrize('torque,duration', [(8.0, 0.05), (-8.0, 0.05), (20.0, 1.0),
                                             (-20.0, 1.0)])
def test_shoulder_push_ends_at_rest_with_taut_tendons(stiffness, torque, duration):
    q = (0.5, 0.0)
    r = ex.pulse(0, torque, duration, q, (stiffness, 5.0), seconds=5.0)
    tail = r.t >= r.t[-1] - 1.0
    assert np.max(np.abs(r.q[tail] - q)) <= 0.01
    assert np.max(np.abs(r.dq[tail])) <= 0.05
    assert ex.time_taut_again(r.t, r.tension_min, duration) <= 1.0


@pytest.mark.parametrize('torque', [20.0, -20.0])
def test_a_long_push_is_given_way_to_and_the_arm_comes_back_without_a_fling(torque):
    q = (0.5, 0.0)
    r = ex.pulse(0, torque, 1.0, q, (4.0, 5.0), seconds=3.0)
    pushed = r.t < 1.0
    assert np.max(np.abs(r.q[pushed, 0] - q[0])) > 1.4      # it reached the end stop
    after = r.t >= 1.0
    # The spring gave way during the push: released, the arm comes back at a few rad/s
    # (not the 10-13 rad/s of a wound-up spring) and stops at its setpoint.
    assert np.max(np.abs(r.dq[after, 0])) < 6.0
    assert np.max(np.sign(torque) * (q[0] - r.q[after, 0])) < 0.05


@pytest.mark.parametrize('delay_steps', [1, 2])
@pytest.mark.parametrize('torque', [2.0, -2.0])
def test_an_elbow_kick_with_actuation_delay_ends_at_rest(delay_steps, torque):
    from vsa_arm_sim.headless import HeadlessArm
    q = (-1.0, 0.6)
    arm = HeadlessArm(command_delay=delay_steps)
    arm.set_stiffness((4.0, 4.0))
    arm.set_setpoint(q)
    arm.run(4.0)
    arm.external = (0.0, torque)
    arm.run(0.05)
    arm.external = (0.0, 0.0)
    arm.run(4.0)
    tail = []
    for _ in range(round(1.0 / arm.dt)):
        arm.step()
        tail.append((*arm.q, *arm.dq, *arm._torques[-1]))
    tail = np.array(tail)
    assert np.max(np.abs(tail[:, 0:2] - q)) <= 0.01
    assert np.max(np.abs(tail[:, 2:4])) <= 0.05
    assert np.max(np.ptp(tail[:, 4:8], axis=0)) < 1.0      # no motor banging between limits


def test_without_damping_the_arm_rings():
    config = DecouplerConfig(damping_ratio=0.0, load_integral_time=0.0)
    r = ex.pulse(0, 8.0, 0.05, (0.5, 0.0), (6.0, 5.0), seconds=3.0, config=config)
    tail = r.t >= r.t[-1] - 1.0
    assert np.max(np.abs(r.q[tail, 0] - 0.5)) > 0.05


def test_metrics_on_known_curves():
    t = np.linspace(0.0, 1.0, 101)
    x = np.where(t < 0.5, t * 2.2, 1.0)            # overshoots to 1.1, settles at 0.5 s
    x[50:] = 1.0
    assert ex.overshoot(t, x, 0.0, 1.0) == pytest.approx(0.078, abs=1e-9)
    assert ex.settling_time(t, x, 1.0, 0.01) == pytest.approx(0.5)
    assert ex.settling_time(t, t, 2.0, 0.01) == math.inf
    assert ex.rms(np.array([3.0, -3.0])) == 3.0

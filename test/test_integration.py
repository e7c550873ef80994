"""Pins the closed loop end to end: the whole suite in-process, and as processes.

In-process (SuiteHarness, what users' own integration tests do), in lockstep
(real time is not the point here): for several feasible (q_d, K_d) on both
joints with gravity compensation the arm settles with |q - q_d| <= 0.01 rad
and joint_stiffness within 2 % of K_d; a stiffness change through the
parameter service mid-motion is slewed, never a jump (durations in simulated
time, the joint_states stamps). As processes (vsa_arm_launch --lockstep
--layout two: control and plant processes on the simulator's clock, so a
loaded machine slows the run instead of delaying the loop): an ArmClient in
this process waits for the suite, sets stiffness, sends setpoints and sees
the arm get there (and the decoupler report the stiffness); SIGINT stops
every process, none left. The free-running default is test_launch.py's.
"""

import os
import signal
import subprocess
import sys
import time

import pytest

from procfs import children
from vsa_arm_bringup.testing import RosHarness, SuiteHarness
from vsa_arm_control.decoupler_node import STATUS_FIELDS

CASES = [  # q_d [rad], K_d [N m/rad] for (shoulder, elbow)
    ((0.6, 0.3), (6.0, 4.0)),
    ((1.0, -0.4), (8.0, 3.0)),
    ((-0.5, 0.8), (4.5, 6.0)),
]


def test_suite_in_process_reaches_position_and_stiffness():
    with SuiteHarness(lockstep=True) as arm:
        assert arm.spin_until(arm.positions, timeout=20.0), 'no joint_states'
        for q_d, k_d in CASES:
            results = arm.set_stiffness(shoulder=k_d[0], elbow=k_d[1])
            assert all(r.successful for r in results), [r.reason for r in results]
            arm.send_setpoint(shoulder=q_d[0], elbow=q_d[1])
            target = {'shoulder': q_d[0], 'elbow': q_d[1]}
            assert arm.wait_until_at(target, tol=0.01, stiffness=k_d, k_rtol=0.02,
                                     hold=0.5, timeout=20.0), \
                f'not at {q_d}, {k_d}: q = {arm.positions()}, K = {arm.stiffness()}'


def test_stiffness_change_mid_motion_is_slewed_not_a_jump():
    rate_k = 4.0                          # N m/rad/s: 5 -> 9 takes 1 s of slew
    overrides = {'decoupler': {'trajectory.max_velocity': [1.0, 3.0],
                               'trajectory.max_stiffness_rate': [rate_k, rate_k]}}
    n = len(STATUS_FIELDS)
    with SuiteHarness(overrides=overrides, lockstep=True) as arm:
        assert arm.spin_until(arm.positions, timeout=20.0)
        assert arm.wait_until_at({'shoulder': 0.0, 'elbow': 0.0}, stiffness=(5.0, 5.0),
                                 timeout=20.0)
        arm.send_setpoint(shoulder=0.8)
        samples = []                      # (sim time, |q - q_command|, actual K) shoulder

        def record(until):
            def step():
                if arm.status and arm.stiffness():
                    q_cmd = arm.status[-1].data[0]
                    samples.append((arm.sim_time(), abs(arm.positions()['shoulder'] - q_cmd),
                                    arm.stiffness()[0]))
                return until()
            return step
        assert arm.spin_until(record(lambda: arm.positions()['shoulder'] > 0.3), timeout=10.0)
        baseline = max(e for _, e, _ in samples)      # tracking error while moving, before
        changed_at = len(samples)
        assert arm.set_stiffness(shoulder=9.0)[0].successful          # mid-motion
        assert arm.spin_until(record(lambda: abs(arm.status[-1].data[2] - 9.0) < 1e-6
                                     and abs(arm.positions()['shoulder'] - 0.8) < 0.01),
                              timeout=20.0)
        after = samples[changed_at:]
        # q never leaves the slew-limited command by more than it did before the change ...
        assert max(e for _, e, _ in after) <= max(1.5 * baseline, 0.02)
        # ... and the actual stiffness ramps at the slew limit: 5.5 -> 8.5 N m/rad takes
        # at least half of 3 / rate_k (a step would be done in the ~0.1 s the motors need).
        t_lo = next(t for t, _, k in after if k > 5.5)
        t_hi = next(t for t, _, k in after if k > 8.5)
        assert t_hi - t_lo >= 0.5 * 3.0 / rate_k
        assert arm.wait_until_at({'shoulder': 0.8}, stiffness=(9.0, 5.0), timeout=20.0)
        assert arm.status[-1].data[n + 2] == pytest.approx(5.0)


def _alive(pid):
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except OSError:
        return False


def test_launcher_processes_follow_a_client_and_stop_on_sigint():
    with RosHarness() as ros:
        env = dict(os.environ, ROS_DOMAIN_ID=str(ros.domain_id),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        launcher = subprocess.Popen(
            [sys.executable, '-m', 'vsa_arm_bringup.launch', '--quiet', '--lockstep',
             '--layout', 'two'], env=env,
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        node_procs = []
        try:
            arm = ros.client                   # an ArmClient on the harness' executor
            arm.wait_until_ready(timeout=60.0)   # bounds a failure only
            node_procs = children(launcher.pid)
            assert len(node_procs) == 2                    # control + plant
            result = arm.set_stiffness(shoulder=7.0, elbow=3.5)
            assert all(r.successful for r in result), [r.reason for r in result]
            arm.send_setpoint(shoulder=0.7, elbow=-0.3)
            assert arm.wait_until_at({'shoulder': 0.7, 'elbow': -0.3}, tol=0.01,
                                     stiffness={'shoulder': 7.0, 'elbow': 3.5}, hold=0.2,
                                     timeout=30.0), \
                f'arm at {arm.positions()}, K {arm.stiffness()}'
            status = arm.spin_until(arm.decoupler_status, timeout=10.0)
            assert status['shoulder']['stiffness_effective'] == pytest.approx(7.0, rel=0.02)
            assert status['elbow']['stiffness_effective'] == pytest.approx(3.5, rel=0.02)
        finally:
            launcher.send_signal(signal.SIGINT)
            try:
                code = launcher.wait(timeout=15.0)
            except subprocess.TimeoutExpired:
                launcher.kill()
                raise
            end = time.monotonic() + 5.0
            while time.monotonic() < end and any(_alive(c) for c in node_procs):
                time.sleep(0.05)
            left = [c for c in node_procs if _alive(c)]
            for c in left:
                os.kill(c, signal.SIGKILL)
        assert code == 0, launcher.stderr.read()[-2000:]
        assert not left, f'processes left behind: {left}'

#!/usr/bin/env python3
"""Print the control targets table: shoulder steps, a sine, a tip load, pushes.

    python tools/control_targets.py            # the pure loop (no ROS), ~1 min
    python tools/control_targets.py --ros      # through vsa_arm_launch (processes), ~2 min

Both use the default config; the pure loop runs vsa_arm_sim.experiments, the
--ros run launches the suite, drives it with ArmClient (a setpoint, the
``payload`` and ``external_torque`` topics of joint_sim) and judges
joint_states with the same metrics. Targets (docs/control.md):

    0.6 rad shoulder step, K = 4, 6, 10: overshoot <= 5 %, 2 % band <= 0.8 s,
        0.01 rad <= 1.0 s
    1 rad, 4 s sine, K >= 4: RMS error <= 0.03 rad after the first period
    0.5 kg at the upper-arm tip at 80 deg, K = 4, 8: within 0.01 rad in <= 2 s
    8 N m for 50 ms and 20 N m for 1 s on the shoulder: back at rest (no limit
        cycle), tendons taut <= 1 s after the push
"""

import argparse
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np

from vsa_arm_sim import experiments as ex

STEP_K = (4.0, 6.0, 10.0)
SINE_K = (4.0, 7.0, 10.0)
LOAD_K = (4.0, 8.0)
PUSHES = ((8.0, 0.05), (-8.0, 0.05), (20.0, 1.0), (-20.0, 1.0))
PUSH_K = (0.6, 4.0, 10.0)


def step_row(r, k):
    q = r.q[:, 0]
    return (f'step 0.6 rad, K_d {k:g} (used {r.stiffness_used[0]:.2f})',
            f'overshoot {100 * ex.overshoot(r.t, q, 0.0, 0.6):.2f} %, '
            f'2 % in {ex.settling_time(r.t, q, 0.6, 0.012):.3f} s, '
            f'0.01 rad in {ex.settling_time(r.t, q, 0.6, 0.01):.3f} s')


def sine_row(r, k):
    after = r.t >= 4.0
    err = r.q[after, 0] - np.sin(2 * math.pi * r.t[after] / 4.0)
    return (f'sine 1 rad 4 s, K_d {k:g} (used {r.stiffness_used[0]:.2f})',
            f'RMS {ex.rms(err):.4f} rad, max {np.max(np.abs(err)):.4f} rad')


def load_row(r, k, q0):
    return (f'0.5 kg at 80 deg, K_d {k:g} (used {r.stiffness_used[0]:.2f})',
            f'max deflection {np.max(np.abs(r.q[:, 0] - q0)):.3f} rad, '
            f'within 0.01 rad in {ex.settling_time(r.t, r.q[:, 0], q0, 0.01):.3f} s')


def push_row(r, k, torque, duration, q0):
    tail = r.t >= r.t[-1] - 1.0
    return (f'{torque:+g} N m for {duration:g} s, K_d {k:g}',
            f'last 1 s: |q - q_d| <= {np.max(np.abs(r.q[tail] - q0)):.4f} rad, '
            f'|q_dot| <= {np.max(np.abs(r.dq[tail])):.4f} rad/s; taut again '
            f'{ex.time_taut_again(r.t, r.tension_min, duration):.3f} s after the push')


def pure():
    rows = []
    for k in STEP_K:
        rows.append(step_row(ex.step(0, (0.0, 0.0), 0.6, (k, 5.0)), k))
    for k in SINE_K:
        rows.append(sine_row(ex.sine(0, 1.0, 4.0, (k, 5.0)), k))
    q80 = math.radians(80.0)
    for k in LOAD_K:
        rows.append(load_row(ex.load(0.5, (q80, 0.0), (k, 5.0)), k, q80))
    for k in PUSH_K:
        for torque, duration in PUSHES:
            r = ex.pulse(0, torque, duration, (0.5, 0.0), (k, 5.0), seconds=5.0)
            rows.append(push_row(r, k, torque, duration, np.array([0.5, 0.0])))
    return rows


class Launched:
    """vsa_arm_launch --quiet as processes, and an ArmClient recording joint_states."""

    def __init__(self):
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from vsa_arm_bringup.client import ArmClient
        self.proc = subprocess.Popen([sys.executable, '-m', 'vsa_arm_bringup.launch', '--quiet'],
                                     stderr=subprocess.DEVNULL)
        self.arm = ArmClient()
        self.arm.wait_until_ready(timeout=60.0)
        self.arm.stream('decoupler/status', Float64MultiArray)
        self.rows = []
        self.tension_min = math.inf               # N, the least spring tension of the newest
        self.arm.node.create_subscription(JointState, 'joint_states', self._on_state, 100)
        self.arm.node.create_subscription(Float64MultiArray, 'spring_tension',
                                          self._on_tension, 100)
        self.Float64MultiArray, self.JointState = Float64MultiArray, JointState

    def _on_state(self, msg):
        self.rows.append((time.monotonic(), *msg.position[:2], *msg.velocity[:2],
                          self.tension_min))

    def _on_tension(self, msg):
        self.tension_min = min(msg.data)

    def go(self, q, k, settle=4.0):
        self.arm.set_stiffness(shoulder=k[0], elbow=k[1])
        self.arm.send_setpoint(shoulder=q[0], elbow=q[1])
        self.arm.wait_until_at({'shoulder': q[0], 'elbow': q[1]}, tol=0.01, hold=0.5,
                               timeout=30.0)
        self.arm.spin_for(settle)

    def record(self, seconds, during=None):
        self.rows.clear()
        t0 = time.monotonic()
        if during is not None:
            during(t0)
        self.arm.spin_until(lambda: time.monotonic() - t0 >= seconds, timeout=seconds + 5.0)
        r = np.array(self.rows)
        status = self.arm.decoupler_status() or {}
        used = tuple(status.get(j, {}).get('stiffness_effective', math.nan)
                     for j in ('shoulder', 'elbow'))
        return ex.Record(r[:, 0] - t0, r[:, 1:3], r[:, 3:5], r[:, 5], used)

    def topic(self, name, data):
        self.arm.publish(name, self.Float64MultiArray(data=[float(v) for v in data]))

    def close(self):
        self.arm.close()
        self.proc.send_signal(signal.SIGINT)
        self.proc.wait(timeout=20.0)


def through_ros():
    suite, rows = Launched(), []
    try:
        for k in STEP_K:
            suite.go((0.0, 0.0), (k, 5.0))
            r = suite.record(3.0, lambda _t0: suite.arm.send_setpoint(shoulder=0.6, elbow=0.0))
            rows.append(step_row(r, k))
        q80 = math.radians(80.0)
        for k in LOAD_K:
            suite.go((q80, 0.0), (k, 5.0))
            r = suite.record(4.0, lambda _t0: suite.topic('payload', (0.5, 0.0)))
            suite.topic('payload', (0.0, 0.0))
            rows.append(load_row(r, k, q80))
        for k in PUSH_K:
            for torque, duration in PUSHES:
                suite.go((0.5, 0.0), (k, 5.0))

                def push(_t0, torque=torque, duration=duration):
                    suite.topic('external_torque', (torque, 0.0))
                    suite.arm.spin_for(duration)
                    suite.topic('external_torque', (0.0, 0.0))
                r = suite.record(5.0, push)
                rows.append(push_row(r, k, torque, duration, np.array([0.5, 0.0])))
    finally:
        suite.close()
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--ros', action='store_true', help='through vsa_arm_launch processes')
    args = parser.parse_args(argv)
    if args.ros:
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    rows = through_ros() if args.ros else pure()
    width = max(len(a) for a, _ in rows)
    print(f'{"case":<{width}}  result ({"vsa_arm_launch" if args.ros else "pure loop"})')
    for a, b in rows:
        print(f'{a:<{width}}  {b}')


if __name__ == '__main__':
    main()

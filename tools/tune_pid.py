#!/usr/bin/env python3
"""Step responses of the motor PID on the default arm model, and the loop latency.

    python tools/tune_pid.py                  # 0.2 rad motor steps, K = 1, 5, 10 N m/rad
    python tools/tune_pid.py --p 150 --d 6    # try other gains (any Gains field)
    python tools/tune_pid.py latency          # state -> command latency of the node

Plants (pure, from vsa_arm_control.model, eqs. 1-4, 8 and docs/design.md, the physics):

* held:  one motor on its spring, joint clamped at q = 0:
         J th'' + D_m th' = tau_M - Rs F(Rs th)
* joint: one joint, both motors under their own PID,
         M q'' + D q' + m g L sin q = tau_E = RJ (F1 - F2),
         J th_i'' + D_m th_i' = tau_M,i - Rs F_i;
         motor 1 steps +step, motor 2 -step (a joint position step at constant
         stiffness, q0 moves by Rs step / RJ).

The PID samples at 1 kHz with the measured velocity (as the sim provides it)
and its torque acts one sample later (zero-order hold), like the
sim -> PID -> sim round trip. Integration: RK4, 10 substeps per sample.
Pretension: theta1 = theta2 = (theta1 + theta2)/2 from eq. 12 at K.
"""

import argparse
from dataclasses import fields
import math
import sys
import time

from vsa_arm_control.model import ArmParams, GRAVITY, spring_force, sum_from_stiffness
from vsa_arm_control.pid import Gains, Pid, gains_with

RATE_HZ = 1000.0
SUBSTEPS = 10


def shoulder_only(params):
    """Single-joint constants of the paper's shoulder: M = I + m L^2, m g L."""
    u = params.upper_arm
    return u.inertia + u.mass * u.com ** 2, u.damping, u.mass * GRAVITY * u.com


def simulate(params, gains, stiffness, step, duration, plant='held', delay_samples=1,
             measured_velocity=True):
    """Return (times [s], theta1 [rad], torque1 [N m], theta1_0 [rad])."""
    act, spring = params.actuator, params.spring
    rs, rj, jm, dm = (act.motor_pulley_radius, act.joint_pulley_radius,
                      act.motor_inertia, act.motor_damping)
    mass_matrix, joint_damping, mgl = shoulder_only(params)
    theta0 = sum_from_stiffness(params, stiffness) / 2.0
    # state: q, q', th1, th1', th2, th2'
    state = [0.0, 0.0, theta0, 0.0, theta0, 0.0]
    targets = (theta0 + step, theta0 - step if plant == 'joint' else theta0)

    def deriv(s, tau1, tau2):
        q, qd, t1, t1d, t2, t2d = s
        if plant == 'held':
            q = qd = 0.0
        f1 = spring_force(spring, rs * t1 - rj * q)
        f2 = spring_force(spring, rs * t2 + rj * q)
        qdd = 0.0 if plant == 'held' else \
            (rj * (f1 - f2) - joint_damping * qd - mgl * math.sin(q)) / mass_matrix
        return [qd, qdd, t1d, (tau1 - dm * t1d - rs * f1) / jm,
                t2d, (tau2 - dm * t2d - rs * f2) / jm]

    pids = [Pid(gains), Pid(gains)]
    holding = [rs * spring_force(spring, rs * theta0)] * 2
    for pid, hold in zip(pids, holding):      # start in steady state: I = spring load
        pid.update(theta0, theta0, 1.0 / RATE_HZ, 0.0, 0.0)
        pid.bumpless_reset(hold)
    queue = [tuple(holding)] * delay_samples
    dt = 1.0 / RATE_HZ
    h = dt / SUBSTEPS
    times, theta1, torque1 = [], [], []
    for k in range(int(round(duration * RATE_HZ))):
        velocities = (state[3], state[5]) if measured_velocity else (None, None)
        command = (pids[0].update(targets[0], state[2], dt, 0.0, velocities[0]),
                   pids[1].update(targets[1], state[4], dt, 0.0, velocities[1]))
        queue.append(command)
        tau1, tau2 = queue.pop(0)
        times.append(k * dt)
        theta1.append(state[2])
        torque1.append(tau1)
        for _ in range(SUBSTEPS):
            k1 = deriv(state, tau1, tau2)
            k2 = deriv([x + 0.5 * h * y for x, y in zip(state, k1)], tau1, tau2)
            k3 = deriv([x + 0.5 * h * y for x, y in zip(state, k2)], tau1, tau2)
            k4 = deriv([x + h * y for x, y in zip(state, k3)], tau1, tau2)
            state = [x + h / 6.0 * (a + 2 * b + 2 * c + d)
                     for x, a, b, c, d in zip(state, k1, k2, k3, k4)]
    return times, theta1, torque1, theta0


def step_metrics(times, values, start, step, band=0.02):
    """Rise 10-90 % [s], overshoot [%], settling to +-band of the step [s], final error [rad]."""
    rel = [(v - start) / step for v in values]
    t10 = next((t for t, r in zip(times, rel) if r >= 0.1), math.nan)
    t90 = next((t for t, r in zip(times, rel) if r >= 0.9), math.nan)
    overshoot = max(0.0, (max(rel) - 1.0) * 100.0)
    settle = 0.0
    for t, r in zip(times, rel):
        if abs(r - 1.0) > band:
            settle = t + (times[1] - times[0])
    return t90 - t10, overshoot, settle, (1.0 - rel[-1]) * step


def step_table(args, gains):
    params = ArmParams()
    print(f'gains: {gains}')
    print(f'step {args.step} rad at the motor output shaft, PID at {RATE_HZ:.0f} Hz, '
          f'{args.delay} sample delay, J = {params.actuator.motor_inertia:.4f} kg m^2')
    print(f'{"plant":6} {"K N m/rad":>9} {"rise10-90 ms":>12} {"overshoot %":>11} '
          f'{"settle2% ms":>11} {"final err mrad":>14} {"peak |tau| N m":>14} '
          f'{"sat ms":>6}')
    for plant in ('held', 'joint'):
        for stiffness in args.stiffness:
            t, th, tau, th0 = simulate(params, gains, stiffness, args.step, args.duration,
                                       plant, args.delay)
            rise, over, settle, err = step_metrics(t, th, th0, args.step)
            sat_ms = sum(1 for u in tau if abs(u) >= gains.u_clamp_max - 1e-12) / RATE_HZ * 1e3
            print(f'{plant:6} {stiffness:9.1f} {rise * 1e3:12.1f} {over:11.2f} '
                  f'{settle * 1e3:11.1f} {err * 1e3:14.3f} {max(map(abs, tau)):14.2f} '
                  f'{sat_ms:6.0f}')


def latency(args):
    """Round trip motor_states -> motor_pid -> motor_command, both triggers.

    The node runs in its own process (as deployed, executor from
    VSA_ARM_EXECUTOR); a probe here publishes motor_states at 1 kHz stamped
    with its clock. The node stamps each command with the state it used, so
    the probe matches them: latency = receive time - send time of that state.
    """
    import os
    import signal
    import subprocess

    from sensor_msgs.msg import JointState
    from vsa_arm_control.ros_common import joint_state
    from vsa_arm_bringup.testing import RosHarness, isolate_environment

    isolate_environment()
    motors = ['shoulder_m1', 'shoulder_m2', 'elbow_m1', 'elbow_m2']
    print(f'{"executor":8} {"trigger":11} {"states":>6} {"answered":>8} {"commands":>8} '
          f'{"median ms":>9} {"p90 ms":>7} {"p99 ms":>7} {"max ms":>7}')
    for executor_kind in args.executors:
        for trigger in ('motor_state', 'timer'):
            env = dict(os.environ, VSA_ARM_EXECUTOR=executor_kind)
            node = subprocess.Popen(
                [sys.executable, '-m', 'vsa_arm_control.motor_pid_node', '--ros-args',
                 '-r', '__ns:=/vsa_arm', '-p', f'trigger:={trigger}',
                 '-p', f'rate:={RATE_HZ}', '-p', 'setpoint_timeout:=3600.0',
                 '--log-level', 'error'],
                env=env, stdout=subprocess.DEVNULL)
            try:
                with RosHarness(domain_id=int(os.environ['ROS_DOMAIN_ID'])) as ros:
                    print(f'{executor_kind:8} {trigger:11}', _latency_run(ros, args, motors,
                                                                          JointState,
                                                                          joint_state))
            finally:
                node.send_signal(signal.SIGINT)
                try:
                    node.wait(timeout=5)
                except subprocess.TimeoutExpired:    # see the report: EventsExecutor + SIGINT
                    node.kill()
                    node.wait()


def _latency_run(ros, args, motors, JointState, joint_state):
    probe = ros.probe()
    arrivals = {}
    count = [0]

    def on_command(msg):
        count[0] += 1
        arrivals.setdefault((msg.header.stamp.sec, msg.header.stamp.nanosec),
                            time.perf_counter())
    probe.create_subscription(JointState, 'motor_command', on_command, 1000)
    setpoint_pub = probe.publisher('motor_setpoint', JointState)
    state_pub = probe.publisher('motor_states', JointState)
    ros.wait_for_subscribers(setpoint_pub, timeout=30.0)
    ros.wait_for_subscribers(state_pub, timeout=30.0)
    ros.wait_for_publishers(probe, '/vsa_arm/motor_command', timeout=30.0)
    setpoint_pub.publish(joint_state(motors, [0.1] * 4, [0.0] * 4))
    ros.spin_for(0.3)
    clock = probe.get_clock()
    sent = {}
    period = 1.0 / RATE_HZ
    next_send = time.perf_counter()
    end = next_send + args.seconds
    while time.perf_counter() < end:
        now = time.perf_counter()
        if now >= next_send:
            stamp = clock.now().to_msg()
            sent[(stamp.sec, stamp.nanosec)] = time.perf_counter()
            state_pub.publish(joint_state(motors, [0.0] * 4, [0.0] * 4, [0.0] * 4,
                                          stamp=stamp))
            if len(sent) % 100 == 0:     # the PIDs read it best effort: repeat it
                setpoint_pub.publish(joint_state(motors, [0.1] * 4, [0.0] * 4))
            next_send += period
            if next_send < now:          # fell behind: do not burst
                next_send = now + period
        ros.executor.spin_once(timeout_sec=max(0.0, next_send - time.perf_counter()))
    ros.spin_for(0.2)
    lat = sorted((arrivals[k] - t) * 1e3 for k, t in sent.items() if k in arrivals)
    if not lat:
        return f'no commands matched ({count[0]} commands, e.g. {list(arrivals)[:2]}, ' \
               f'sent e.g. {list(sent)[:2]})'

    def pct(q):
        return lat[min(len(lat) - 1, int(q * len(lat)))]
    return (f'{len(sent):6d} {len(lat):8d} {count[0]:8d} {pct(0.5):9.3f} {pct(0.9):7.3f} '
            f'{pct(0.99):7.3f} {lat[-1]:7.3f}')


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('mode', nargs='?', default='step', choices=('step', 'latency'))
    parser.add_argument('--step', type=float, default=0.2, help='motor step [rad]')
    parser.add_argument('--duration', type=float, default=1.0, help='simulated time [s]')
    parser.add_argument('--stiffness', type=float, nargs='+', default=[1.0, 5.0, 10.0],
                        help='joint stiffness of the pretension [N m/rad]')
    parser.add_argument('--delay', type=int, default=1, help='command delay [samples]')
    parser.add_argument('--seconds', type=float, default=5.0, help='latency run per design [s]')
    parser.add_argument('--executors', nargs='+', default=['single'],
                        help='VSA_ARM_EXECUTOR values for the node process')
    for f in fields(Gains):
        parser.add_argument(f'--{f.name}', type=str if f.name == 'antiwindup_strategy' else float)
    args = parser.parse_args(argv)
    changes = {f.name: getattr(args, f.name) for f in fields(Gains)
               if getattr(args, f.name) is not None}
    gains = gains_with(Gains(), changes)
    gains.validate()
    if args.mode == 'step':
        step_table(args, gains)
    else:
        latency(args)
    return 0


if __name__ == '__main__':
    sys.exit(main())

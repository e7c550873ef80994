#!/usr/bin/env python3
"""Start-up time of the nodes and the suite.

    python benchmarks/startup_study.py imports [--reps 3]
        python -X importtime per node module: total and the big packages
        (cumulative us of the first import of rclpy, numpy, scipy, scipy.optimize,
        numba, sensor_msgs.msg, yaml), best of reps; and the numba kernel load.
    python benchmarks/startup_study.py first [--reps 3]
        each node as its own process (python -m MODULE, as vsa_arm_launch runs
        it): seconds from Popen to its first message at a probe that is already
        up (the probe feeds the states a node needs).
    python benchmarks/startup_study.py suite [--reps 3]
        vsa_arm_launch --quiet (6 processes) and --single-process: seconds from
        Popen to the first motor_states, the first motor_setpoint, and
        "holding": every motor has a motor_command received after the first
        motor_setpoint (+ 5 ms, the PIDs' next state), i.e. all four PIDs run on
        a real setpoint.
"""

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
BIN = os.path.dirname(sys.executable)
MODULES = ['vsa_arm_control.decoupler_node', 'vsa_arm_control.motor_pid_node',
           'vsa_arm_sim.joint_sim_node', 'vsa_arm_bringup.launch', 'vsa_arm_bringup.cli']
PACKAGES = ['rclpy', 'numpy', 'scipy', 'scipy.optimize', 'numba', 'sensor_msgs.msg', 'yaml',
            'vsa_arm_control.model', 'vsa_arm_sim.integrator']
LINE = re.compile(r'import time:\s+(\d+) \|\s+(\d+) \|(\s*)(\S+)')


def importtime(code):
    p = subprocess.run([sys.executable, '-X', 'importtime', '-c', code], capture_output=True,
                       text=True, check=True)
    first = {}
    for line in p.stderr.splitlines():
        m = LINE.match(line)
        if m:
            name = m.group(4)
            first.setdefault(name, int(m.group(2)))
    total = sum(int(m.group(2)) for m in map(LINE.match, p.stderr.splitlines())
                if m and len(m.group(3)) == 1)
    return total, {k: first.get(k) for k in PACKAGES if k in first}


def wall(code, reps):
    out = []
    for _ in range(reps):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, '-c', code], check=True, capture_output=True)
        out.append(time.perf_counter() - t0)
    return min(out)


def imports(reps):
    res = {'python -c pass wall_s': wall('pass', reps)}
    for mod in MODULES:
        best = None
        for _ in range(reps):
            total, parts = importtime(f'import {mod}')
            if best is None or total < best[0]:
                best = (total, parts)
        res[mod] = {'import_total_ms': best[0] / 1e3,
                    'parts_ms': {k: v / 1e3 for k, v in best[1].items()},
                    'wall_s': wall(f'import {mod}', reps)}
    code = ('import time; t = time.perf_counter(); from vsa_arm_sim.integrator import jit_kernel;'
            ' k = jit_kernel(); print(time.perf_counter() - t)')
    vals = [float(subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                                 check=True).stdout.split()[-1]) for _ in range(reps)]
    res['numba kernel import+load s (best)'] = min(vals)
    for mod in ('rclpy', 'numpy', 'scipy.optimize', 'numba', 'scipy.optimize, numpy, rclpy'):
        res[f'wall import {mod} s'] = wall(f'import {mod}', reps)
    return res


def first_messages(reps):
    from harness import Ros, params_files
    from sensor_msgs.msg import JointState
    from vsa_arm_control.config import NAMESPACE
    from vsa_arm_bringup.suite import suite
    from vsa_arm_control.model import JOINTS, MOTORS
    from vsa_arm_control.ros_common import joint_state
    files = params_files({})
    specs = {s.name: s for s in suite()}
    outputs = {'decoupler': 'motor_setpoint', 'shoulder_m1_pid': 'motor_command',
               'joint_sim': 'motor_states'}
    res = {name: [] for name in outputs}
    ros = Ros('events')
    probe = ros.node('startup_probe')
    seen = {}
    for topic in set(outputs.values()):
        probe.create_subscription(JointState, topic, lambda raw, t=topic: seen.setdefault(
            t, time.monotonic()), 10, raw=True)
    js = probe.create_publisher(JointState, 'joint_states', 10)
    ms = probe.create_publisher(JointState, 'motor_states', 10)
    feeding = [True]     # off while joint_sim starts: it publishes motor_states itself
    probe.create_timer(0.01, lambda: feeding[0] and (
        js.publish(joint_state(JOINTS, [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])),
        ms.publish(joint_state(MOTORS, [0.0] * 4, [0.0] * 4, [0.0] * 4,
                               stamp=probe.get_clock().now().to_msg()))))
    try:
        for _ in range(reps):
            for name, topic in outputs.items():
                feeding[0] = name != 'joint_sim'
                seen.clear()
                ros.spin_for(0.3)
                seen.clear()
                t0 = time.monotonic()
                p = subprocess.Popen(specs[name].command(NAMESPACE, files),
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                ok = ros.spin_until(lambda: topic in seen and seen[topic] > t0, 30.0)
                res[name].append(seen[topic] - t0 if ok else None)
                p.send_signal(2)
                p.wait(10)
    finally:
        ros.close()
        os.unlink(files[1])
    return {k: {'s': v, 'median_s': statistics.median(x for x in v if x is not None)}
            for k, v in res.items()}


def suite_hold(reps):
    from harness import Ros
    from sensor_msgs.msg import JointState
    from vsa_arm_control.wire import decode_joint_state
    out = {}
    for rep in range(reps):
        for mode in ('multi', 'single'):
            ros = Ros('events')
            probe = ros.node('startup_probe')
            first = {}
            cmds = []
            probe.create_subscription(JointState, 'motor_states', lambda raw: first.setdefault(
                'motor_states', time.monotonic()), 10, raw=True)
            probe.create_subscription(JointState, 'motor_setpoint', lambda raw: first.setdefault(
                'motor_setpoint', time.monotonic()), 10, raw=True)
            probe.create_subscription(JointState, 'motor_command', lambda raw: cmds.append(
                (time.monotonic(), decode_joint_state(raw).name)), 100, raw=True)
            ros.spin_for(0.5)
            t0 = time.monotonic()
            argv = [os.path.join(BIN, 'vsa_arm_launch'), '--quiet'] + (
                ['--single-process'] if mode == 'single' else [])
            p = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

            def holding():
                if 'motor_setpoint' not in first:
                    return False
                after = first['motor_setpoint'] + 0.005
                names = set()
                for t, ns in cmds:
                    if t > after:
                        names.update(ns)
                        if len(names) == 4:
                            first['holding'] = t
                            return True
                return False
            ok = ros.spin_until(holding, 60.0)
            p.send_signal(2)
            p.wait(20)
            ros.close()
            out.setdefault(mode, []).append(
                {k: round(v - t0, 3) for k, v in first.items()} if ok else None)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument('mode', choices=('imports', 'first', 'suite'))
    parser.add_argument('--reps', type=int, default=3)
    a = parser.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    from harness import machine_state
    before = machine_state()['loadavg_1_5_15']
    res = {'imports': imports, 'first': first_messages, 'suite': suite_hold}[a.mode](a.reps)
    res['load_before'] = before
    res['load_after'] = machine_state()['loadavg_1_5_15']
    print(json.dumps(res, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())

#!/usr/bin/env python3
"""Does a Python CLI starting on the same machine starve the running suite?

    python benchmarks/starve_study.py VARIANT [--seconds 30] [--every 3]

Starts ``vsa_arm_launch --quiet`` (VARIANT decides layout and scheduling),
waits until the loop runs, then every ``--every`` s starts a CLI process,
alternating ``python -c "import rclpy, scipy.optimize"`` and ``vsa_arm
status`` (same domain). A probe records motor_states (stamps, applied torque).
Prints JSON: the largest gaps between consecutive motor_states stamps, steps
where a motor's applied torque was exactly 0 (a PID's safe output or the
sim's command timeout), the PIDs' 'older than state_timeout' warnings in the
log, and the load average.

Variants: default | suite_nice (suite at nice -10) | suite_fifo (suite
SCHED_FIFO 10, chrt) | cli_nice (CLI at nice 19) | single | single_fifo |
idle (no CLI: the reference) | fifo_status_only / fifo_import_only (suite
SCHED_FIFO, only one kind of CLI).
"""

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
BIN = os.path.dirname(sys.executable)

VARIANTS = {
    'idle': ([], [], False, False),
    'default': ([], [], False, True),
    'suite_nice': (['nice', '-n', '-10'], [], False, True),
    'suite_fifo': (['chrt', '-f', '10'], [], False, True),
    'cli_nice': ([], ['nice', '-n', '19'], False, True),
    'single': ([], [], True, True),
    'single_fifo': (['chrt', '-f', '10'], [], True, True),
    'fifo_status_only': (['chrt', '-f', '10'], [], False, 'status'),
    'fifo_import_only': (['chrt', '-f', '10'], [], False, 'import'),
}


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument('variant', choices=sorted(VARIANTS))
    parser.add_argument('--seconds', type=float, default=30.0)
    parser.add_argument('--every', type=float, default=3.0)
    a = parser.parse_args(argv)
    suite_prefix, cli_prefix, single, with_cli = VARIANTS[a.variant]
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    from harness import Ros, machine_state
    from sensor_msgs.msg import JointState
    from vsa_arm_control.wire import decode_joint_state
    before = machine_state()['loadavg_1_5_15']
    log_path = tempfile.mktemp(prefix='vsa_starve_', suffix='.log')
    log = open(log_path, 'wb')
    argv = suite_prefix + [os.path.join(BIN, 'vsa_arm_launch'), '--quiet'] + \
        (['--single-process'] if single else [])
    launcher = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)
    ros = Ros('events')
    probe = ros.node('starve_probe')
    rows = []
    probe.create_subscription(JointState, 'motor_states',
                              lambda raw: rows.append((time.monotonic(), raw)), 1000, raw=True)
    cli_runs = []
    starts = []     # (monotonic, which CLI)
    try:
        if not ros.spin_until(lambda: len(rows) > 500, 60.0):
            raise RuntimeError(f'suite not running (log {log_path})')
        from vsa_arm_control.model import JOINTS
        from vsa_arm_control.ros_common import joint_state
        setpoint = probe.create_publisher(JointState, 'joint_setpoint', 10)
        ros.spin_until(lambda: setpoint.get_subscription_count() > 0, 30.0)
        ros.spin_for(0.5)
        setpoint.publish(joint_state(JOINTS, [0.5, 0.2]))   # a pose that needs torque
        ros.spin_for(2.5)
        rows.clear()
        start = time.monotonic()
        window_wall = [time.time()]
        next_cli = start + 1.0
        k = 0
        running = []
        while time.monotonic() - start < a.seconds:
            ros.spin_for(0.05)
            now = time.monotonic()
            if with_cli and now >= next_cli:
                next_cli += a.every
                which = with_cli if isinstance(with_cli, str) else \
                    ('import' if k % 2 == 0 else 'status')
                cmd = [sys.executable, '-c', 'import rclpy, scipy.optimize'] \
                    if which == 'import' else [os.path.join(BIN, 'vsa_arm'), 'status']
                k += 1
                starts.append((now, which))
                running.append((now, subprocess.Popen(cli_prefix + cmd,
                                                      stdout=subprocess.DEVNULL,
                                                      stderr=subprocess.DEVNULL)))
            for t0, p in list(running):
                if p.poll() is not None:
                    cli_runs.append({'cmd': os.path.basename(p.args[-1]) if 'status' in
                                     p.args[-1] else 'import', 'wall_s': now - t0,
                                     'rc': p.returncode})
                    running.remove((t0, p))
        window_wall.append(time.time())
        for _t0, p in running:
            p.wait(30)
    finally:
        ros.close()
        launcher.send_signal(signal.SIGINT)
        try:
            launcher.wait(15)
        except subprocess.TimeoutExpired:
            launcher.kill()
        log.close()
    msgs = [(t, decode_joint_state(raw)) for t, raw in rows]
    stamps = [m.stamp_ns for _t, m in msgs]
    gaps = sorted(((b - a) * 1e-6 for a, b in zip(stamps, stamps[1:])), reverse=True)
    rx = sorted(((b[0] - a[0]) * 1e3 for a, b in zip(msgs, msgs[1:])), reverse=True)
    # the 5 largest stamp gaps: when (receive time of the late state), and the last CLI start
    # before it (which one, how long before)
    ranked = sorted(((b[1].stamp_ns - a[1].stamp_ns) * 1e-6, b[0]) for a, b in
                    zip(msgs, msgs[1:]))[-5:]
    gap_causes = []
    for g, t in reversed(ranked):
        prior = [(t - t0, c) for t0, c in starts if t0 <= t]
        gap_causes.append([round(g, 1), min(prior)[1] if prior else None,
                           round(min(prior)[0], 2) if prior else None])
    zero_steps = sum(1 for _t, m in msgs if any(e == 0.0 for e in m.effort))
    with open(log_path, errors='replace') as f:
        text = f.read()
    import re
    stamps_warn = [float(m.group(1)) for m in re.finditer(
        r'\[WARN\] \[(\d+\.\d+)\] \[[^\]]*\]: motor_states for \S+ older than state_timeout',
        text)]
    warnings = sum(1 for w in stamps_warn if window_wall[0] <= w <= window_wall[-1])
    warnings_outside = len(stamps_warn) - warnings
    out = {'variant': a.variant, 'seconds': a.seconds, 'steps': len(msgs),
           'stamp_gap_max_ms': gaps[0] if gaps else None,
           'stamp_gaps_top5_ms': [round(g, 1) for g in gaps[:5]],
           'gaps_over_10ms': sum(1 for g in gaps if g > 10),
           'gaps_over_50ms': sum(1 for g in gaps if g > 50),
           'gaps_over_100ms': sum(1 for g in gaps if g > 100),
           'rx_gap_max_ms': rx[0] if rx else None,
           'top_gaps_ms_last_cli_s_before': gap_causes,
           'zero_torque_steps': zero_steps, 'state_timeout_warnings': warnings,
           'state_timeout_warnings_outside_window': warnings_outside,
           'cli_runs': len(cli_runs),
           'cli_wall_s_median': sorted(c['wall_s'] for c in cli_runs)[len(cli_runs) // 2]
           if cli_runs else None,
           'load_before': before, 'load_after': machine_state()['loadavg_1_5_15'],
           'log': log_path}
    print(json.dumps(out))
    return 0


if __name__ == '__main__':
    shutil.which('chrt')
    sys.exit(main())

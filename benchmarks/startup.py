"""Start-up and starvation: how soon the suite works, and whether a CLI start hurts it.

startup: seconds from Popen to "working", each beside a bare rclpy node
process started the same way (its first message: Python, rclpy, a context,
discovery with this probe), in the same run:
  * plant: the plant process of the default layout, to its first motor_states;
  * control: the control process (decoupler + 4 PIDs), fed states by the
    probe, to the first command of the last of the four PIDs (all five nodes
    working: the PIDs command only once the decoupler's setpoint is in);
  * launch: ``vsa_arm_launch --quiet`` to "holding": every PID has commanded
    after the decoupler's first motor_setpoint;
  * the import time of each process's modules (python -X importtime).
starvation_cli: the default launch holding a pose while a Python CLI starts
every 3 s (``vsa_arm status`` and ``python -c 'import rclpy, scipy.optimize'``,
alternating): the largest motor_states stamp gap, steps where a motor's
applied torque is exactly 0 (limp), the PIDs' "older than state_timeout"
warnings and joint_sim's stale-command warnings, in the window.
"""

import os
import re
import subprocess
import sys
import time

from harness import CHILD_ENVIRONMENT, fmt, machine_state, node_proc_argv, raw_recorder, \
    register
from sensor_msgs.msg import JointState
from std_msgs.msg import Empty
from vsa_arm_bringup.suite import group_command, process_groups
from vsa_arm_control.config import NAMESPACE
from vsa_arm_control.model import JOINTS, MOTORS
from vsa_arm_control.rates import LOOP_RATE_HZ
from vsa_arm_control.ros_common import joint_state
from vsa_arm_control.wire import decode_joint_state

BIN = os.path.dirname(sys.executable)
LINE = re.compile(r'import time:\s+\d+ \|\s+(\d+) \|(\s*)(\S+)')


def import_seconds(modules):
    """Cumulative import time [s] of ``modules`` in a fresh interpreter (-X importtime)."""
    done = subprocess.run([sys.executable, '-X', 'importtime', '-c',
                           'import ' + ', '.join(modules)], capture_output=True, text=True,
                          check=True)
    return sum(int(m.group(1)) for m in map(LINE.match, done.stderr.splitlines())
               if m and len(m.group(2)) == 1) * 1e-6


def timed_start(ctx, ros, label, argv, done, timeout=60.0):
    """Popen ``argv``; seconds until ``done()``; the process is stopped afterwards."""
    procs = ctx.children()
    t0 = time.monotonic()
    procs.start(label, argv, {'VSA_ARM_EXECUTOR': ctx.executor})
    ok = ros.spin_until(done, timeout)
    seconds = time.monotonic() - t0 if ok else None
    procs.stop()
    return seconds


def startup(ctx):
    """Seconds from Popen to working: plant, control, vsa_arm_launch, beside a bare node."""
    ros = ctx.ros()
    probe = ros.node('bench_probe')
    files = ctx.files({s.name: s.parameters for specs in process_groups().values()
                       for s in specs})
    groups = process_groups()
    bare = []
    probe.create_subscription(Empty, 'bench/bare', bare.append, 10)
    states = raw_recorder(probe, JointState, 'motor_states')
    setpoints = raw_recorder(probe, JointState, 'motor_setpoint')
    commands = raw_recorder(probe, JointState, 'motor_command', depth=100)
    ros.spin_for(0.5)

    def clear():
        for rows in (states, setpoints, commands):
            rows.clear()

    def commanded_after_setpoint():
        if not setpoints:
            return False
        after = setpoints[0][0]
        return {n for t, raw in commands if t > after
                for n in decode_joint_state(raw).name} >= set(MOTORS)
    out = {'bare_s': timed_start(ctx, ros, 'bare', node_proc_argv('bare'), lambda: bare)}
    clear()
    out['plant_s'] = timed_start(ctx, ros, 'plant', group_command(
        groups['plant'], NAMESPACE, files), lambda: states)
    # the control process, fed the states a plant would send
    js = probe.create_publisher(JointState, 'joint_states', 10)
    ms = probe.create_publisher(JointState, 'motor_states', 10)

    def feed():
        stamp = probe.get_clock().now().to_msg()
        js.publish(joint_state(JOINTS, [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], stamp=stamp))
        ms.publish(joint_state(MOTORS, [0.0] * 4, [0.0] * 4, [0.0] * 4, stamp=stamp))
    feeder = probe.create_timer(1.0 / LOOP_RATE_HZ, feed)
    clear()
    out['control_s'] = timed_start(ctx, ros, 'control', group_command(
        groups['control'], NAMESPACE, files), commanded_after_setpoint)
    feeder.cancel()
    probe.destroy_publisher(js)
    probe.destroy_publisher(ms)
    ros.spin_for(0.3)
    clear()
    out['launch_holding_s'] = timed_start(
        ctx, ros, 'launch', [os.path.join(BIN, 'vsa_arm_launch'), '--quiet'],
        commanded_after_setpoint)
    out['imports_s'] = {label: import_seconds(sorted({s.module for s in specs}))
                        for label, specs in groups.items()}
    out['imports_s']['bare (rclpy, std_msgs)'] = import_seconds(['rclpy', 'std_msgs.msg'])
    for key in ('plant_s', 'control_s', 'launch_holding_s'):
        value = out[key]
        out[key.replace('_s', '_ratio_to_bare')] = None if value is None or not out['bare_s'] \
            else value / out['bare_s']
    out['table'] = [('bare rclpy node process', f'{fmt(out["bare_s"], 2)} s to its first message'),
                    ('plant process', f'{fmt(out["plant_s"], 2)} s to motor_states'),
                    ('control process', f'{fmt(out["control_s"], 2)} s to all four PIDs '
                                        f'commanding'),
                    ('vsa_arm_launch', f'{fmt(out["launch_holding_s"], 2)} s to holding')] + [
        (f'  imports: {k}', f'{fmt(v, 2)} s') for k, v in out['imports_s'].items()]
    return out


def starvation_cli(ctx, every=3.0, env=None):
    """The default launch holding a pose while Python CLIs start every ``every`` s
    (``env``: the launcher's environment on top; the CLIs get run.py's)."""
    seconds = 12.0 if ctx.quick else 30.0
    procs = ctx.children()
    procs.start('launch', [os.path.join(BIN, 'vsa_arm_launch'), '--quiet'],
                {'VSA_ARM_EXECUTOR': ctx.executor, **(env or {})})
    ros = ctx.ros()
    probe = ros.node('bench_probe')
    rows = raw_recorder(probe, JointState, 'motor_states', depth=5000)
    if not ros.spin_until(lambda: len(rows) > 500, 60.0):
        raise RuntimeError(f'suite not running (logs {ctx.log_dir})')
    setpoint = probe.create_publisher(JointState, 'joint_setpoint', 10)
    ros.spin_until(lambda: setpoint.get_subscription_count() > 0, 30.0)
    setpoint.publish(joint_state(JOINTS, [0.5, 0.2]))   # a pose that needs torque
    ros.spin_for(3.0)
    rows.clear()
    wall = [time.time()]
    start, next_cli, k, running = time.monotonic(), time.monotonic() + 1.0, 0, []
    while time.monotonic() - start < seconds:
        ros.spin_for(0.05)
        if time.monotonic() >= next_cli:
            next_cli += every
            cmd = [sys.executable, '-c', 'import rclpy, scipy.optimize'] if k % 2 else \
                [os.path.join(BIN, 'vsa_arm'), 'status']
            k += 1
            running.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL,
                                            stderr=subprocess.DEVNULL, env=CHILD_ENVIRONMENT))
    wall.append(time.time())
    for p in running:
        p.wait(60)
    procs.stop()
    msgs = [decode_joint_state(raw) for _t, raw in rows]
    gaps = sorted(((b.stamp_ns - a.stamp_ns) * 1e-6 for a, b in zip(msgs, msgs[1:])),
                  reverse=True)
    with open(os.path.join(ctx.log_dir, 'launch.log'), errors='replace') as f:
        text = f.read()

    def count(pattern):
        return sum(1 for m in re.finditer(r'\[(?:WARN|ERROR)\] \[(\d+\.\d+)\] [^\n]*' + pattern,
                                          text) if wall[0] <= float(m.group(1)) <= wall[1])
    out = {'seconds': seconds, 'cli_starts': k, 'steps': len(msgs),
           'stamp_gap_max_ms': gaps[0] if gaps else None,
           'stamp_gaps_top5_ms': [round(g, 1) for g in gaps[:5]],
           'zero_torque_steps': sum(1 for m in msgs if any(e == 0.0 for e in m.effort)),
           'stale_state_warnings': count('older than state_timeout'),
           'stale_command_warnings': count('answer a motor state older than'),
           'load': machine_state()['loadavg_1_5_15']}
    out['table'] = [('CLI starts / steps', f'{k} / {len(msgs)}'),
                    ('largest stamp gaps', f'{out["stamp_gaps_top5_ms"]} ms'),
                    ('zero-torque (limp) steps', str(out['zero_torque_steps'])),
                    ('warnings: stale state / stale command',
                     f'{out["stale_state_warnings"]} / {out["stale_command_warnings"]}')]
    return out


register('startup', startup)
register('starvation_cli', starvation_cli)
register('starvation_cli_shm', starvation_cli, quick=False, env={'VSA_ARM_TRANSPORT': 'shm'})

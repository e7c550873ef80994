"""Latency of one node against a bare rclpy relay in the same run (each in its own process).

latency_pid: motor_states -> motor_command of one motor_pid beside a relay with
its QoS (best effort, keep last 1 in), both fed the same stamped states at
the loop rate, and a relay of the serialized bytes (rclpy's own floor).
latency_decoupler: joint_setpoint -> motor_setpoint of the decoupler beside a
relay, setpoints toggling at ~213 Hz.
"""

import math

from harness import fmt, node_proc_argv, params_args, recorder, register, summary_us
from vsa_arm_bringup.suite import group_command, suite
from vsa_arm_control.config import NAMESPACE
from sensor_msgs.msg import JointState
from vsa_arm_control.model import JOINTS, MOTORS
from vsa_arm_control.rates import LOOP_RATE_HZ
from vsa_arm_control.ros_common import joint_state

SPECS = {s.name: s for s in suite()}


def latency_pid(ctx, executor=None):
    """motor_states -> motor_command of one motor_pid vs a bare relay, both fed the
    same motor_states messages at the loop rate, each in its own process. A third process,
    a relay of the serialized bytes (raw=True), shows rclpy's own floor."""

    executor = executor or ctx.executor
    env = {'VSA_ARM_EXECUTOR': executor}
    files = ctx.files({'shoulder_m1_pid': {'motor': 'shoulder_m1'}})
    ros_args = params_args(files)
    procs = ctx.children()
    procs.start('motor_pid', group_command([SPECS['shoulder_m1_pid']], NAMESPACE, files), env)
    # The PID's QoS: motor_states depth 1 best effort in, motor_command depth 10 out.
    procs.start('relay', node_proc_argv('relay', 'motor_states', 'relay/motor_states',
                                        '1', '10', 'best_effort', *ros_args), env)
    procs.start('raw relay', node_proc_argv('relay', 'motor_states', 'relay_raw/motor_states',
                                            '1', '10', 'raw', 'best_effort', *ros_args), env)
    ros = ctx.ros()
    probe = ros.node('bench_probe')
    node_out = recorder(probe, JointState, 'motor_command')
    relay_out = recorder(probe, JointState, 'relay/motor_states')
    raw_out = recorder(probe, JointState, 'relay_raw/motor_states')
    state_pub = probe.create_publisher(JointState, 'motor_states', 10)
    setpoint_pub = probe.create_publisher(JointState, 'motor_setpoint', 10)
    n = [0]
    sent = []       # send times [ns], for the count

    def publish_state():
        n[0] += 1
        th = 0.5 + 0.01 * math.sin(n[0] / LOOP_RATE_HZ)
        stamp = probe.get_clock().now()
        state_pub.publish(joint_state(MOTORS, [th] * 4, [0.0] * 4, [0.0] * 4,
                                      stamp=stamp.to_msg()))
        sent.append(stamp.nanoseconds)
        if n[0] % 100 == 1:
            setpoint_pub.publish(joint_state(MOTORS, [0.5] * 4, [0.0] * 4))
    probe.create_timer(1.0 / LOOP_RATE_HZ, publish_state)
    ok = ros.spin_until(lambda: node_out and relay_out and raw_out and
                        setpoint_pub.get_subscription_count() > 0, 60.0)
    procs.check_alive()
    if not ok:
        raise RuntimeError('no answer from the PID or the relay within 60 s')
    usage = ros.measure(procs, ctx.duration, clear=[node_out, relay_out, raw_out, sent])
    out = latency_figures('motor_states -> motor_command (motor_pid)', node_out, relay_out,
                          len(sent), executor, usage=usage)
    out['raw_relay'] = raw = summary_us([r[0] - r[1] for r in raw_out])
    out['table'].insert(3, ('raw relay p50/p90/p99 (floor)',
                            f'{fmt(raw["p50_us"])} / {fmt(raw["p90_us"])} / '
                            f'{fmt(raw["p99_us"])} us ({raw["n"]} of {len(sent)})'))
    return out


def latency_figures(label, node_rows, relay_rows, sent, executor, node_lat=None, usage=None):
    node = summary_us(node_lat if node_lat is not None else [r[0] - r[1] for r in node_rows])
    relay = summary_us([r[0] - r[1] for r in relay_rows])
    ratio50 = node['p50_us'] / relay['p50_us']
    ratio99 = node['p99_us'] / relay['p99_us']
    return {
        'path': label, 'executor': executor, 'sent': sent,
        'node': node, 'relay': relay,
        'ratio_p50': ratio50, 'ratio_p99': ratio99,
        'node_answered_fraction': node['n'] / max(sent, 1),
        'relay_answered_fraction': relay['n'] / max(sent, 1),
        'table': [
            ('path', label),
            ('node   p50/p90/p99', f'{fmt(node["p50_us"])} / {fmt(node["p90_us"])} / '
                                   f'{fmt(node["p99_us"])} us ({node["n"]} of {sent})'),
            ('relay  p50/p90/p99', f'{fmt(relay["p50_us"])} / {fmt(relay["p90_us"])} / '
                                   f'{fmt(relay["p99_us"])} us ({relay["n"]} of {sent})'),
            ('ratio node/relay p50, p99', f'{fmt(ratio50, 2)}, {fmt(ratio99, 2)}')] + [
            (f'  {name} process', f'CPU {fmt(u["cpu_core"], 3)} core, RSS {fmt(u["rss_mb"])} MB')
            for name, u in (usage or {}).items()],
        'processes': usage,
    }


def latency_decoupler(ctx, executor=None, update_on_setpoint=True):
    """joint_setpoint -> motor_setpoint of the decoupler vs a bare relay (own processes).

    The setpoint toggles between two values every 4.7 ms (~213 Hz, not a
    multiple of the decoupler's 2 ms period, so the phase walks); the
    decoupler's answer is the first motor_setpoint whose angles change after
    the send (the measured state is static and the load integral off, so
    nothing else changes them; the reference starts moving at the first
    update).
    """

    executor = executor or ctx.executor
    env = {'VSA_ARM_EXECUTOR': executor}
    files = ctx.files({'decoupler': {'load_integral_time': 0.0,
                                     'update_on_setpoint': update_on_setpoint}})
    ros_args = params_args(files)
    procs = ctx.children()
    procs.start('decoupler', group_command([SPECS['decoupler']], NAMESPACE, files), env)
    # The decoupler's QoS: joint_setpoint depth 10 in, motor_setpoint depth 10 out.
    procs.start('relay', node_proc_argv('relay', 'joint_setpoint', 'relay/joint_setpoint',
                                        '10', '10', *ros_args), env)
    ros = ctx.ros()
    probe = ros.node('bench_probe')
    node_out = recorder(probe, JointState, 'motor_setpoint')
    relay_out = recorder(probe, JointState, 'relay/joint_setpoint')
    sp_pub = probe.create_publisher(JointState, 'joint_setpoint', 10)
    js_pub = probe.create_publisher(JointState, 'joint_states', 10)
    ms_pub = probe.create_publisher(JointState, 'motor_states', 10)
    sends = []
    n = [0]

    def publish_state():
        js_pub.publish(joint_state(JOINTS, [0.3, -0.2], [0.0, 0.0], [0.0, 0.0]))
        ms_pub.publish(joint_state(MOTORS, [0.6, 0.4, 0.5, 0.5], [0.0] * 4, [0.0] * 4))

    def publish_setpoint():
        n[0] += 1
        stamp = probe.get_clock().now()
        sp_pub.publish(joint_state(JOINTS, [0.30 + 0.02 * (n[0] % 2), -0.2],
                                   stamp=stamp.to_msg()))
        sends.append(stamp.nanoseconds)
    probe.create_timer(0.1, publish_state)
    probe.create_timer(0.0047, publish_setpoint)
    ok = ros.spin_until(lambda: node_out and relay_out and len(sends) > 5, 60.0)
    procs.check_alive()
    if not ok:
        raise RuntimeError('no answer from the decoupler or the relay within 60 s')
    usage = ros.measure(procs, ctx.duration, clear=[sends, node_out, relay_out])
    ros.spin_for(0.1)       # the answers to the last sends
    # Match: each send's answer is the first change of the motor angles after it.
    lat = []
    prev = None
    si = 0
    answered = set()
    for recv, _stamp, msg in node_out:
        pos = tuple(msg.position)
        changed = prev is not None and max(abs(a - b) for a, b in zip(pos, prev)) > 1e-9
        prev = pos
        if not changed:
            continue
        while si + 1 < len(sends) and sends[si + 1] <= recv:
            si += 1
        if si < len(sends) and sends[si] <= recv and si not in answered:
            answered.add(si)
            lat.append(recv - sends[si])
    trigger = 'timer + on setpoint' if update_on_setpoint else 'timer only'
    return latency_figures(f'joint_setpoint -> motor_setpoint (decoupler, {trigger})', [],
                           relay_out, len(sends), executor, node_lat=lat, usage=usage)


register('latency_pid', latency_pid)
register('latency_decoupler', latency_decoupler)
register('latency_decoupler_timer_only', latency_decoupler, update_on_setpoint=False)

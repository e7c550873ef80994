#!/usr/bin/env python3
"""vsa_arm benchmarks: loop rate, jitter, latency against bare rclpy, simulator speed.

    python benchmarks/run.py --output bench.json            # everything (~4 min)
    python benchmarks/run.py --quick --output /tmp/b.json   # short runs (~1.5 min)
    python benchmarks/run.py --only loop_multi_500hz --only latency_pid
    python benchmarks/run.py --list

Prints a table and writes one JSON file: {"meta": machine, load, command;
"results": {name: figures}; "targets": [...]}. Speed and memory goals live
here, never in a timed test. Every ROS process runs on this script's
ROS_DOMAIN_ID (``--domain-id``, default $ROS_DOMAIN_ID or 180 + pid % 20)
with localhost discovery; figures from a shared machine are noisy, so the
load average before and after is recorded with them.

Extending: write ``def my_bench(ctx) -> dict`` and register it with
``@benchmark('name', quick=True)`` (quick=False: full runs only). It gets
``ctx.duration`` (seconds of measurement), ``ctx.quick``, ``ctx.executor``,
``ctx.children()`` (child processes stopped by PID afterwards) and
``ctx.ros()`` (a probe context in this process). Return plain JSON data; a
``'table'`` entry (rows of strings) is printed, and TARGETS below can judge
any figure. The hardware bridge adds its figures this way.
"""

import argparse
from dataclasses import dataclass, field
import json
import math
import os
import sys
import tempfile
import time
import timeit
import traceback

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(os.path.dirname(HERE), 'tools'))

BENCHMARKS = {}     # name -> (function, kwargs, quick)


def benchmark(name, quick=True, **kwargs):
    """Register ``fn(ctx, **kwargs) -> dict`` under ``name``."""
    def register(fn):
        BENCHMARKS[name] = (fn, kwargs, quick)
        return fn
    return register


def register(name, fn, quick=True, **kwargs):
    BENCHMARKS[name] = (fn, kwargs, quick)


@dataclass
class Context:
    duration: float
    quick: bool
    executor: str
    log_dir: str
    _cleanup: list = field(default_factory=list)

    def children(self):
        from harness import Children
        c = Children(self.log_dir)
        self._cleanup.append(c.stop)
        return c

    def ros(self, executor=None):
        from harness import Ros
        r = Ros(executor or self.executor)
        self._cleanup.append(r.close)
        return r

    def cleanup(self):
        while self._cleanup:
            try:
                self._cleanup.pop()()
            except Exception:  # noqa: BLE001 - keep cleaning up
                traceback.print_exc()


def fmt(v, digits=0):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return '-'
    return f'{v:.{digits}f}'


# --- the closed loop -------------------------------------------------------------

def loop(ctx, layout, rate, executor=None):
    """decoupler -> 4 PIDs -> joint_sim -> back, free-running at ``rate``."""
    from harness import params_args, params_files, node_proc_argv, period_stats, recorder
    from sensor_msgs.msg import JointState
    from vsa_arm_control.config import NAMESPACE
    from vsa_arm_bringup.suite import suite
    from vsa_arm_control.model import JOINTS
    from vsa_arm_control.ros_common import joint_state

    executor = executor or ctx.executor
    overrides = {'joint_sim': {'step_rate': float(rate)}}
    files = params_files(overrides)
    ros_args = params_args(files)
    env = {'VSA_ARM_EXECUTOR': executor}
    procs = ctx.children()
    try:
        if layout == 'single':
            procs.start('suite', node_proc_argv('suite', *ros_args), env)
        else:
            for spec in suite():
                procs.start(spec.name, spec.command(NAMESPACE, files), env)
        ros = ctx.ros()
        probe = ros.node('bench_probe')
        states = recorder(probe, JointState, 'motor_states')
        commands = recorder(probe, JointState, 'motor_command')
        setpoint = probe.create_publisher(JointState, 'joint_setpoint', 10)
        ok = ros.spin_until(lambda: len({c[2].name[0] for c in commands[-40:]}) == 4
                            and setpoint.get_subscription_count() > 0, 60.0)
        procs.check_alive()
        if not ok:
            raise RuntimeError('the loop did not close within 60 s')
        t0 = time.monotonic()
        last = [0.0]

        def move():      # a slow joint_setpoint sine at 20 Hz, as a user would send
            now = time.monotonic()
            if now - last[0] >= 0.05:
                last[0] = now
                s = math.sin(2 * math.pi * 0.5 * (now - t0))
                setpoint.publish(joint_state(JOINTS, [0.4 + 0.2 * s, 0.1 - 0.1 * s]))
        # motor_command (4 kHz) only proves the loop closed: stop recording it, so
        # the probe's own load on the machine stays at one 1 kHz subscription.
        probe.destroy_subscription(commands.subscription)
        usage = ros.measure(procs, ctx.duration, clear=[states], every=move,
                            extra_pids={'probe (run.py)': os.getpid()})
    finally:
        for f in files[1:]:
            os.unlink(f)
    figures = period_stats([s[1] for s in states], rate)
    recv = [r[0] for r in states]
    rx_err = [abs((b - a) - 1e9 / rate) for a, b in zip(recv, recv[1:])]
    from harness import percentile
    figures['receive_period_error_p99_us'] = percentile(rx_err, 99) * 1e-3
    suite_procs = {k: v for k, v in usage.items() if not k.startswith('probe')}
    figures['processes'] = usage
    figures['cpu_suite_total_core'] = sum(v['cpu_core'] for v in suite_procs.values())
    figures['rss_suite_total_mb'] = sum(v['rss_mb'] for v in suite_procs.values())
    figures['layout'] = layout
    figures['executor'] = executor
    table = [('rate', f'{fmt(figures["rate_achieved_hz"], 1)} Hz of {rate}'),
             ('on time (<0.5 ms)', f'{100 * figures["on_time_fraction"]:.2f} %'),
             ('period error p50/p99/max',
              f'{fmt(figures["period_error_p50_us"])} / {fmt(figures["period_error_p99_us"])} / '
              f'{fmt(figures["period_error_max_us"])} us'),
             ('lost cycles', f'{figures["lost_cycles"]} of {figures["steps_expected"]}'),
             ('CPU suite total', f'{fmt(figures["cpu_suite_total_core"], 2)} core'),
             ('RSS suite total', f'{fmt(figures["rss_suite_total_mb"])} MB')]
    for name, u in usage.items():
        table.append((f'  {name}', f'CPU {fmt(u["cpu_core"], 3)} core, RSS {fmt(u["rss_mb"])} MB'))
    figures['table'] = table
    return figures


for _layout in ('single', 'multi'):
    for _rate in (1000, 500):
        register(f'loop_{_layout}_{_rate}hz', loop, layout=_layout, rate=_rate)
register('loop_single_1000hz_ste', loop, quick=False, layout='single', rate=1000,
         executor='single')
register('loop_multi_500hz_ste', loop, quick=False, layout='multi', rate=500, executor='single')


# --- latency against a bare relay -------------------------------------------------------

def latency_pid(ctx, executor=None):
    """motor_states -> motor_command of one motor_pid vs a bare relay, both fed the
    same 1 kHz motor_states messages, each in its own process. A third process,
    a relay of the serialized bytes (raw=True), shows rclpy's own floor."""
    from harness import node_proc_argv, params_args, params_files, recorder
    from sensor_msgs.msg import JointState
    from vsa_arm_control.model import MOTORS
    from vsa_arm_control.ros_common import joint_state

    executor = executor or ctx.executor
    env = {'VSA_ARM_EXECUTOR': executor}
    files = params_files({'shoulder_m1_pid': {'motor': 'shoulder_m1'}})
    ros_args = params_args(files)
    procs = ctx.children()
    try:
        procs.start('motor_pid', node_proc_argv('pid', 'shoulder_m1', *ros_args), env)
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
            th = 0.5 + 0.01 * math.sin(n[0] * 1e-3)
            stamp = probe.get_clock().now()
            state_pub.publish(joint_state(MOTORS, [th] * 4, [0.0] * 4, [0.0] * 4,
                                          stamp=stamp.to_msg()))
            sent.append(stamp.nanoseconds)
            if n[0] % 100 == 1:
                setpoint_pub.publish(joint_state(MOTORS, [0.5] * 4, [0.0] * 4))
        probe.create_timer(1e-3, publish_state)
        ok = ros.spin_until(lambda: node_out and relay_out and raw_out and
                            setpoint_pub.get_subscription_count() > 0, 60.0)
        procs.check_alive()
        if not ok:
            raise RuntimeError('no answer from the PID or the relay within 60 s')
        usage = ros.measure(procs, ctx.duration, clear=[node_out, relay_out, raw_out, sent])
    finally:
        for f in files[1:]:
            os.unlink(f)
    out = latency_figures('motor_states -> motor_command (motor_pid)', node_out, relay_out,
                          len(sent), executor, usage=usage)
    from harness import summary_us
    out['raw_relay'] = raw = summary_us([r[0] - r[1] for r in raw_out])
    out['table'].insert(3, ('raw relay p50/p90/p99 (floor)',
                            f'{fmt(raw["p50_us"])} / {fmt(raw["p90_us"])} / '
                            f'{fmt(raw["p99_us"])} us ({raw["n"]} of {len(sent)})'))
    return out


def latency_figures(label, node_rows, relay_rows, sent, executor, node_lat=None, usage=None):
    from harness import summary_us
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
    multiple of the decoupler's 2 ms period, so the phase walks), with slew
    limits high enough that one update reaches the target; the decoupler's
    answer is the first motor_setpoint whose angles change after the send
    (the measured state is static, so nothing else changes them).
    """
    from harness import node_proc_argv, params_args, params_files, recorder
    from sensor_msgs.msg import JointState
    from vsa_arm_control.model import JOINTS, MOTORS
    from vsa_arm_control.ros_common import joint_state

    executor = executor or ctx.executor
    env = {'VSA_ARM_EXECUTOR': executor}
    files = params_files({'decoupler': {'max_position_rate': 100.0,
                                        'max_stiffness_rate': 1000.0,
                                        'update_on_setpoint': update_on_setpoint}})
    ros_args = params_args(files)
    procs = ctx.children()
    try:
        procs.start('decoupler', node_proc_argv('decoupler', *ros_args), env)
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
    finally:
        for f in files[1:]:
            os.unlink(f)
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


def bare_chain(ctx, rate=1000, relays=4, executor=None):
    """The issue's yardstick: four bare rclpy relays chained in one process at 1 kHz."""
    from harness import node_proc_argv, recorder, summary_us
    from sensor_msgs.msg import JointState
    from vsa_arm_control.model import MOTORS
    from vsa_arm_control.ros_common import joint_state
    executor = executor or ctx.executor
    procs = ctx.children()
    procs.start('chain', node_proc_argv('chain', str(relays)), {'VSA_ARM_EXECUTOR': executor})
    ros = ctx.ros()
    probe = ros.node('bench_probe')
    out = recorder(probe, JointState, 'chain/out')
    pub = probe.create_publisher(JointState, 'chain/in', 10)
    sent = []       # send times [ns], for the count

    def send():
        stamp = probe.get_clock().now()
        pub.publish(joint_state(MOTORS, [0.5] * 4, [0.0] * 4, [0.0] * 4, stamp=stamp.to_msg()))
        sent.append(stamp.nanoseconds)
    probe.create_timer(1.0 / rate, send)
    if not ros.spin_until(lambda: len(out) > 10, 60.0):
        raise RuntimeError('nothing came out of the relay chain within 60 s')
    usage = ros.measure(procs, ctx.duration, clear=[out, sent])['chain']
    lat = summary_us([r[0] - r[1] for r in out])
    legs = relays + 1      # probe -> relay0 -> ... -> relay3 -> probe
    return {'relays': relays, 'rate_hz': rate, 'executor': executor, 'sent': len(sent),
            'end_to_end': lat, 'hop_p50_us': lat['p50_us'] / legs,
            'hop_p99_us': lat['p99_us'] / legs,
            'cpu_core': usage['cpu_core'], 'rss_mb': usage['rss_mb'],
            'table': [('executor', executor),
                      ('end to end p50/p99', f'{fmt(lat["p50_us"])} / {fmt(lat["p99_us"])} us '
                                             f'({lat["n"]} of {len(sent)})'),
                      (f'per leg ({legs}) p50/p99', f'{fmt(lat["p50_us"] / legs)} / '
                                                    f'{fmt(lat["p99_us"] / legs)} us'),
                      ('process CPU', f'{fmt(usage["cpu_core"], 3)} core, '
                                      f'RSS {fmt(usage["rss_mb"])} MB')]}


register('bare_chain_1000hz', bare_chain)
register('bare_chain_1000hz_ste', bare_chain, quick=False, executor='single')
register('latency_pid', latency_pid)
register('latency_decoupler', latency_decoupler)
register('latency_decoupler_timer_only', latency_decoupler, update_on_setpoint=False)
register('latency_pid_ste', latency_pid, quick=False, executor='single')
register('latency_decoupler_ste', latency_decoupler, quick=False, executor='single')


# --- simulator ------------------------------------------------------------------------

@benchmark('sim_headless')
def sim_headless(ctx):
    """RTF of the 2-DOF arm at 1 ms steps (tools/sim_speed.py), plain Python and numba."""
    import subprocess
    import sim_speed
    from vsa_arm_sim.integrator import jit_kernel
    seconds, repeat = (2.0, 2) if ctx.quick else (10.0, 3)
    out = {'seconds_simulated': seconds, 'repeat': repeat,
           'python': sim_speed.headless_rtf(seconds, repeat, jit=False)}
    code = ('import time; t = time.perf_counter(); '
            'from vsa_arm_sim.integrator import jit_kernel; k = jit_kernel(); '
            'print(time.perf_counter() - t if k is not None else -1)')
    startup = float(subprocess.run([sys.executable, '-c', code], capture_output=True,
                                   text=True, check=True).stdout.split()[-1])
    table = [('plain Python', f'{fmt(out["python"]["us_per_step"], 1)} us/step, '
                              f'RTF {fmt(out["python"]["rtf"], 1)}')]
    if jit_kernel() is not None:
        import numba
        out['numba'] = sim_speed.headless_rtf(seconds, repeat, jit=True)
        out['numba_version'] = numba.__version__
        out['numba_startup_s'] = startup
        table.append(('numba', f'{fmt(out["numba"]["us_per_step"], 1)} us/step, '
                               f'RTF {fmt(out["numba"]["rtf"], 1)} (import + load '
                               f'{fmt(startup, 2)} s per process)'))
    else:
        table.append(('numba', 'not installed'))
    out['rtf_default'] = out.get('numba', out['python'])['rtf']
    out['table'] = table
    return out


def sim_node(ctx, jit):
    """joint_sim alone at 1 kHz in its own process: CPU, and the share spent stepping."""
    from harness import node_proc_argv, params_files
    files = params_files({})
    timing_path = os.path.join(ctx.log_dir, f'sim_timing_{jit}.json')
    procs = ctx.children()
    try:
        procs.start('joint_sim', node_proc_argv('joint_sim', '--timing', timing_path, '--ros-args',
                                                '--params-file', files[0]),
                    {'VSA_ARM_EXECUTOR': ctx.executor, 'VSA_ARM_JIT': jit})
        ros = ctx.ros()
        from sensor_msgs.msg import JointState
        from harness import recorder
        probe = ros.node('bench_probe')
        states = recorder(probe, JointState, 'motor_states')
        if not ros.spin_until(lambda: len(states) > 100, 60.0):
            raise RuntimeError('joint_sim did not publish within 60 s')
        usage = ros.measure(procs, ctx.duration, warm_up=0.5)['joint_sim']
        procs.stop()
        with open(timing_path) as f:
            timing = json.load(f)
    finally:
        os.unlink(files[1])
    step_us = timing['step_s'] / max(timing['steps'], 1) * 1e6
    callback_us = timing['callback_s'] / max(timing['steps'], 1) * 1e6
    step_core = step_us * 1e-6 * 1000.0
    return {'jit': timing['jit'], 'node_cpu_core': usage['cpu_core'], 'rss_mb': usage['rss_mb'],
            'step_us': step_us, 'step_callback_us': callback_us,
            'step_share_of_node_cpu': step_core / usage['cpu_core'],
            'table': [('stepper', 'numba' if timing['jit'] else 'plain Python'),
                      ('node CPU at 1 kHz', f'{fmt(usage["cpu_core"], 3)} core, '
                                            f'RSS {fmt(usage["rss_mb"])} MB'),
                      ('RK4 step / whole step callback',
                       f'{fmt(step_us, 1)} / {fmt(callback_us, 1)} us'),
                      ('sim share of node CPU', f'{100 * step_core / usage["cpu_core"]:.1f} %')]}


register('sim_node_1000hz', sim_node, jit='auto')
register('sim_node_1000hz_python', sim_node, jit='off')


# --- pure control code ------------------------------------------------------------------

@benchmark('pure_costs')
def pure_costs(ctx):
    """Cost per call of Decoupler.update, Pid.update and the JointState wire codec."""
    from vsa_arm_control.decoupler import Decoupler
    from vsa_arm_control.model import ArmParams
    from vsa_arm_control.pid import Gains, Pid
    core = Decoupler(ArmParams())
    core.reset([0.3, -0.2], [5.0, 5.0])
    pid = Pid(Gains())
    n_dec, n_pid = (1000, 10000) if ctx.quick else (5000, 50000)

    def best(fn, n):
        return min(timeit.repeat(fn, number=n, repeat=3)) / n * 1e6
    dec = best(lambda: core.update(0.002, [0.35, -0.2], [5.0, 5.0], [0.3, -0.2], [0.01, 0.0]),
               n_dec)
    p = best(lambda: pid.update(0.5, 0.49, 0.001, 0.1, 0.05), n_pid)
    # A motor_states message both ways: vsa_arm_control.wire vs rclpy's objects.
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState
    from vsa_arm_control.model import MOTORS
    from vsa_arm_control.ros_common import joint_state
    from vsa_arm_control.wire import JointStateEncoder, decode_joint_state
    encoder = JointStateEncoder(MOTORS)
    values = ([0.1, 0.2, 0.3, 0.4], [0.0] * 4, [0.5] * 4)
    raw = encoder.encode(1, 2, *values)
    wire = {'wire_decode_us': best(lambda: decode_joint_state(raw), n_pid),
            'wire_encode_us': best(lambda: encoder.encode(1, 2, *values), n_pid),
            'rclpy_deserialize_us': best(lambda: deserialize_message(raw, JointState), n_dec),
            'rclpy_build_serialize_us': best(
                lambda: serialize_message(joint_state(MOTORS, *values)), n_dec)}
    return {'decoupler_update_us': dec, 'pid_update_us': p, **wire,
            'table': [('Decoupler.update (2 joints)', f'{fmt(dec, 1)} us/call'),
                      ('Pid.update', f'{fmt(p, 1)} us/call'),
                      ('motor_states in: wire / rclpy', f'{fmt(wire["wire_decode_us"], 1)} / '
                       f'{fmt(wire["rclpy_deserialize_us"], 1)} us'),
                      ('motor_states out: wire / rclpy', f'{fmt(wire["wire_encode_us"], 1)} / '
                       f'{fmt(wire["rclpy_build_serialize_us"], 1)} us')]}


# --- hardware bridge (issue 12): benchmarks/bench_bridge.py ------------------------------

from bench_bridge import bridge_udp, echo_yardstick   # noqa: E402
register('bridge_udp_500hz', bridge_udp)
register('bridge_echo_yardstick', echo_yardstick)


# --- targets (issue 6) --------------------------------------------------------------------

def _get(results, name, *keys):
    v = results.get(name)
    for k in keys:
        if not isinstance(v, dict) or k not in v:
            return None
        v = v[k]
    return v


TARGETS = [
    ('single-process loop at 1 kHz: >= 99 % of cycles on time',
     'loop_single_1000hz', ('on_time_fraction',), lambda v: v >= 0.99),
    ('single-process loop at 1 kHz: CPU < 1 core in total',
     'loop_single_1000hz', ('cpu_suite_total_core',), lambda v: v < 1.0),
    ('multi-process loop at 500 Hz: >= 99 % of cycles on time',
     'loop_multi_500hz', ('on_time_fraction',), lambda v: v >= 0.99),
    ('multi-process loop at 500 Hz: CPU < 1 core in total',
     'loop_multi_500hz', ('cpu_suite_total_core',), lambda v: v < 1.0),
    ('motor_pid adds <= 30 % to a relay hop (p50 ratio <= 1.3)',
     'latency_pid', ('ratio_p50',), lambda v: v <= 1.3),
    ('decoupler adds <= 30 % to a relay hop (p50 ratio <= 1.3)',
     'latency_decoupler', ('ratio_p50',), lambda v: v <= 1.3),
    ('headless simulator RTF >= 100 (2-DOF, 1 ms steps, default stepper)',
     'sim_headless', ('rtf_default',), lambda v: v >= 100.0),
    ('bridge, 4 drives at 500 Hz over udp: >= 99.5 % of cycles with every reply',
     'bridge_udp_500hz', ('complete_fraction',), lambda v: v >= 0.995),
    ('bridge: SYNC -> all replies p99 < 1 ms',
     'bridge_udp_500hz', ('sync_to_replies_p99_us',), lambda v: v < 1000.0),
    ('bridge: CPU < 0.3 core', 'bridge_udp_500hz', ('cpu_bridge_core',), lambda v: v < 0.3),
    ('bridge: bus silence -> quick stop within 20 ms (bus time)',
     'bridge_udp_500hz', ('bridge_reaction_ms',), lambda v: v <= 20.0),
    ('drives: bridge silent -> quick stop (EMCY) within 20 ms (bus time)',
     'bridge_udp_500hz', ('drive_reaction_ms',), lambda v: v <= 20.0),
]


def judge(results):
    out = []
    for text, name, keys, ok in TARGETS:
        value = _get(results, name, *keys)
        out.append({'target': text, 'benchmark': name, 'value': value,
                    'met': None if value is None else bool(ok(value))})
    return out


# --- main ------------------------------------------------------------------------------

def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog=__doc__.split('\n\n', 1)[1])
    parser.add_argument('--output', help='JSON file to write')
    parser.add_argument('--quick', action='store_true', help='short runs (3 s each)')
    parser.add_argument('--only', action='append', metavar='NAME',
                        help='run only this benchmark (repeatable)')
    parser.add_argument('--list', action='store_true', help='list the benchmarks and exit')
    parser.add_argument('--duration', type=float,
                        help='seconds of measurement per ROS benchmark (default 10, quick 3)')
    parser.add_argument('--executor', choices=('events', 'single'), default='events',
                        help='executor of every node and the probe (default events)')
    parser.add_argument('--domain-id', type=int,
                        help='ROS_DOMAIN_ID (default $ROS_DOMAIN_ID or 180 + pid %% 20)')
    return parser.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    if args.list:
        for name, (fn, kwargs, quick) in BENCHMARKS.items():
            extra = ', '.join(f'{k}={v}' for k, v in kwargs.items())
            doc = (fn.__doc__ or '').split('\n')[0]
            print(f'{name:28s} {"" if quick else "(full only) "}{doc}'
                  f'{" [" + extra + "]" if extra else ""}')
        return 0
    domain = args.domain_id if args.domain_id is not None else \
        int(os.environ.get('ROS_DOMAIN_ID') or 180 + os.getpid() % 20)
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ['VSA_ARM_EXECUTOR'] = args.executor
    from harness import machine_state
    names = args.only or [n for n, (_f, _k, quick) in BENCHMARKS.items()
                          if quick or not args.quick]
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        print(f'unknown benchmark(s) {unknown}; --list shows them', file=sys.stderr)
        return 2
    duration = args.duration or (3.0 if args.quick else 10.0)
    log_dir = tempfile.mkdtemp(prefix='vsa_arm_bench_logs_')
    meta = {'command': ' '.join([os.path.relpath(sys.argv[0])] + sys.argv[1:]),
            'date': time.strftime('%Y-%m-%d %H:%M:%S %z'), 'domain_id': domain,
            'duration_s': duration, 'quick': args.quick, 'executor': args.executor,
            'logs': log_dir, 'before': machine_state()}
    print(f'vsa_arm benchmarks: {len(names)} to run, {duration:g} s each, domain {domain}, '
          f'load {meta["before"]["loadavg_1_5_15"]}, logs {log_dir}', flush=True)
    results = {}
    started = time.monotonic()
    for name in names:
        fn, kwargs, _quick = BENCHMARKS[name]
        ctx = Context(duration=duration, quick=args.quick, executor=args.executor,
                      log_dir=log_dir)
        t0 = time.monotonic()
        print(f'\n== {name}', flush=True)
        try:
            results[name] = fn(ctx, **kwargs)
        except Exception as exc:  # noqa: BLE001 - report and go on with the others
            traceback.print_exc()
            results[name] = {'error': f'{type(exc).__name__}: {exc}'}
        finally:
            ctx.cleanup()
        results[name]['wall_s'] = round(time.monotonic() - t0, 1)
        for label, value in results[name].get('table', [('error', results[name].get('error'))]):
            print(f'   {label:32s} {value}', flush=True)
    meta['after'] = machine_state()
    meta['total_wall_s'] = round(time.monotonic() - started, 1)
    targets = judge(results)
    print(f'\n== targets (load before {meta["before"]["loadavg_1_5_15"]}, '
          f'after {meta["after"]["loadavg_1_5_15"]})')
    for t in targets:
        mark = {True: 'met    ', False: 'NOT MET', None: 'not run'}[t['met']]
        value = '' if t['value'] is None else f' ({t["value"]:.3g})'
        print(f'   [{mark}] {t["target"]}{value}')
    if args.output:
        with open(args.output, 'w') as f:
            json.dump({'meta': meta, 'results': results, 'targets': targets}, f, indent=1,
                      default=str)
        print(f'\nwrote {args.output} ({meta["total_wall_s"]} s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())

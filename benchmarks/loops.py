"""Closed-loop benchmarks: the suite free-running and in lockstep, beside its mirror.

The suite runs exactly as vsa_arm_launch runs it (vsa_arm_bringup.suite:
process_groups + group_command, the installed config plus a file of
overrides); the mirror (node_proc.py mirror) is bare rclpy with the same
processes, topics, QoS, message sizes, rates and fan-out and trivial
callbacks: what rclpy and Fast DDS cost on this machine for the same
messages per cycle, measured in the same run.

Figures of a free-running loop (from the stamps of motor_states, recorded by
a probe in this process): achieved rate, period error, cycles on time
(|period error| < 0.5 ms; a lost cycle counts as late), lost cycles, CPU per
process (/proc, fraction of one core) and in total, CPU per cycle [us].
Lockstep: simulated seconds per wall second (real-time factor), CPU per step,
and a fingerprint of joint_states over a window of simulated time (compared
across repetitions by run.py: determinism).
"""

import hashlib
import json
import math
import os
import signal
import tempfile
import time

import callback_timing
from harness import fmt, node_proc_argv, period_stats, raw_recorder, recorder, register, \
    summary_us
from sensor_msgs.msg import JointState
from vsa_arm_bringup.suite import group_command, lockstep, process_groups, suite
from vsa_arm_bringup.supervise import set_realtime
from vsa_arm_control.config import NAMESPACE
from vsa_arm_control.model import JOINTS, MOTORS
from vsa_arm_control.rates import LOOP_RATE_HZ
from vsa_arm_control.ros_common import joint_state
from vsa_arm_control.wire import decode_joint_state

# s of simulated time whose joint_states are compared: late enough that the probe has
# discovered the plant (up to ~3 s wall) before the window starts, whatever the speed
FINGERPRINT_S = (10.0, 12.0)
MIN_COMPARED = 100     # states compared at least, for a verdict on determinism


def rate_overrides(rate):
    """Parameters that move the whole loop to ``rate`` [Hz] (nothing at the default)."""
    if rate == LOOP_RATE_HZ:
        return {}
    out = {'joint_sim': {'step_rate': float(rate)}, 'decoupler': {'update_rate': float(rate)}}
    out.update({f'{m}_pid': {'first_sample_dt': 1.0 / rate} for m in MOTORS})
    return out


def suite_processes(ctx, layout, rate, lockstep_mode=False, extra=None):
    """{label: argv} of the suite's processes in ``layout``."""
    specs = lockstep(suite()) if lockstep_mode else suite()
    overrides = {s.name: dict(s.parameters) for s in specs}
    for name, values in list(rate_overrides(rate).items()) + list((extra or {}).items()):
        overrides.setdefault(name, {}).update(values)
    files = ctx.files(overrides)
    return {label: group_command(group, NAMESPACE, files)
            for label, group in process_groups(layout, specs).items()}


def mirror_processes(layout, rate, lockstep_mode=False):
    control = ['decoupler'] + [f'pid:{m}' for m in MOTORS]
    groups = {'two': {'control': control, 'plant': ['sim']},
              'single': {'suite': control + ['sim']},
              'per-node': {n: [n] for n in control + ['sim']}}[layout]
    extra = ['--lockstep'] if lockstep_mode else []
    return {label: node_proc_argv('mirror', ','.join(names), '--rate', str(rate), *extra)
            for label, names in groups.items()}


def timed_argv(argv, timing_dir):
    """The same process under callback timing (node_proc.py timed, callback_timing.py)."""
    if argv[1:3] == ['-m', 'vsa_arm_bringup.node_group']:
        return node_proc_argv('timed', timing_dir, 'group', *argv[3:])
    return node_proc_argv('timed', timing_dir, *argv[2:])     # node_proc.py MODE ...


def start(ctx, graph, layout, rate, lockstep_mode=False, env=None, realtime=None,
          timing_dir=None, params=None):
    """The graph's processes, started; ``realtime``: each under SCHED_FIFO at that
    priority, as ``vsa_arm_launch --realtime`` runs them (needs root); ``timing_dir``:
    each with its callbacks timed (snapshots written there)."""
    procs = ctx.children()
    table = suite_processes(ctx, layout, rate, lockstep_mode, params) if graph == 'suite' \
        else mirror_processes(layout, rate, lockstep_mode)
    for label, argv in table.items():
        if timing_dir is not None:
            argv = timed_argv(argv, timing_dir)
        proc = procs.start(label, argv, {'VSA_ARM_EXECUTOR': ctx.executor, **(env or {})})
        if realtime is not None:
            refused = set_realtime(proc.pid, realtime)
            if refused:
                raise RuntimeError(f'SCHED_FIFO refused: {refused}')
    return procs


def timing_snapshots(ros, procs, timing_dir):
    """{label: snapshot} of every process (SIGUSR1, then spin until each has written)."""
    before = set(os.listdir(timing_dir))
    for proc in procs.procs.values():
        os.kill(proc.pid, signal.SIGUSR1)
    found = {}

    def written():
        for name in set(os.listdir(timing_dir)) - before:
            if name.endswith('.json'):
                found[int(name.split('-')[0])] = name
        return len(found) == len(procs.procs)
    if not ros.spin_until(written, 10.0):
        raise RuntimeError(f'callback timing: no snapshot from some process ({timing_dir})')
    by_pid = {p.pid: label for label, p in procs.procs.items()}
    out = {}
    for pid, name in found.items():
        with open(os.path.join(timing_dir, name)) as f:
            out[by_pid[pid]] = json.load(f)
    return out


def loop(ctx, graph='suite', layout='two', rate=LOOP_RATE_HZ, env=None, realtime=None,
         timing=False, params=None):
    """decoupler -> 4 PIDs -> joint_sim -> back, free-running (or its mirror).

    ``timing``: every callback's CPU timed too (callback_timing.py), which costs
    CPU itself: these runs say where the CPU per cycle goes, the untimed ones
    how much it is. ``params``: {node: {parameter: value}} over the params file."""
    timing_dir = tempfile.mkdtemp(prefix='timing_', dir=ctx.log_dir) if timing else None
    procs = start(ctx, graph, layout, rate, env=env, realtime=realtime, timing_dir=timing_dir,
                  params=params)
    ros = ctx.ros()
    probe = ros.node('bench_probe')
    states = recorder(probe, JointState, 'motor_states')
    commands = recorder(probe, JointState, 'motor_command')
    setpoint = probe.create_publisher(JointState, 'joint_setpoint', 10)
    ok = ros.spin_until(lambda: len({c[2].name[0] for c in commands[-40:]}) == 4, 60.0)
    procs.check_alive()
    if not ok:
        raise RuntimeError(f'the loop did not close within 60 s (logs {ctx.log_dir})')
    t0 = time.monotonic()
    last = [0.0]

    def move():      # a slow joint_setpoint sine at 20 Hz, as a user would send it
        now = time.monotonic()
        if now - last[0] >= 0.05:
            last[0] = now
            s = math.sin(2 * math.pi * 0.5 * (now - t0))
            setpoint.publish(joint_state(JOINTS, [0.4 + 0.2 * s, 0.1 - 0.1 * s]))
    probe.destroy_subscription(commands.subscription)   # it only proved the loop closed
    if timing:
        ros.spin_for(1.0, move)
        first = timing_snapshots(ros, procs, timing_dir)
    usage = ros.measure(procs, ctx.duration, clear=[states], every=move,
                        extra_pids={'probe (run.py)': os.getpid()},
                        warm_up=0.0 if timing else 1.0)
    last = timing_snapshots(ros, procs, timing_dir) if timing else None
    figures = period_stats([s[1] for s in states], rate)
    if 'error' in figures:
        raise RuntimeError(figures['error'])
    if timing:
        return timing_figures(figures, first, last, graph, layout)
    own = {k: v for k, v in usage.items() if not k.startswith('probe')}
    cpu = sum(v['cpu_core'] for v in own.values())
    figures.update(graph=graph, layout=layout, executor=ctx.executor, env=env or {},
                   realtime_priority=realtime,
                   processes=usage, cpu_total_core=cpu,
                   cpu_per_cycle_us=cpu / figures['rate_achieved_hz'] * 1e6,
                   rss_total_mb=sum(v['rss_mb'] for v in own.values()))
    figures['table'] = [
        ('rate', f'{fmt(figures["rate_achieved_hz"], 1)} Hz of {rate:g}'),
        ('on time (< 0.5 ms)', f'{100 * figures["on_time_fraction"]:.2f} %'),
        ('period error p50/p99/max', f'{fmt(figures["period_error_p50_us"])} / '
         f'{fmt(figures["period_error_p99_us"])} / {fmt(figures["period_error_max_us"])} us'),
        ('lost cycles', f'{figures["lost_cycles"]} of {figures["steps_expected"]}'),
        ('CPU total / per cycle', f'{fmt(cpu, 3)} core / {fmt(figures["cpu_per_cycle_us"])} us'),
        ('RSS total', f'{fmt(figures["rss_total_mb"])} MB')] + [
        (f'  {name}', f'CPU {fmt(u["cpu_core"], 3)} core, RSS {fmt(u["rss_mb"])} MB')
        for name, u in usage.items()]
    return figures


def timing_figures(figures, first, last, graph, layout):
    """Where the CPU per cycle goes, per process: callbacks (each one's self time) and
    the main thread outside them (the executor and the middleware below it)."""
    per_process = {}
    for label in first:
        cycles = (last[label]['t'] - first[label]['t']) * figures['rate_achieved_hz']
        per_process[label] = callback_timing.window(first[label], last[label], cycles)
    total = {key: sum(p[key] for p in per_process.values())
             for key in ('main_us', 'callbacks_us', 'outside_us')}
    figures.update(graph=graph, layout=layout, timing=per_process, **total)
    rows = [('main threads per cycle', f'{fmt(total["main_us"])} us: callbacks '
             f'{fmt(total["callbacks_us"])}, outside them {fmt(total["outside_us"])}')]
    for label, p in per_process.items():
        rows.append((f'  {label}', f'main {fmt(p["main_us"])} us, callbacks '
                     f'{fmt(p["callbacks_us"])}, outside {fmt(p["outside_us"])}'))
        rows += [(f'    {name}', f'{fmt(c["us"], 1)} us per cycle, {fmt(c["calls"], 2)} calls')
                 for name, c in p['per_callback'].items() if c['us'] >= 0.5]
    figures['table'] = rows
    return figures


def start_lockstep(ctx, graph, layout, rate):
    """The lockstep graph's processes, started (the arm off its equilibrium, so it moves)."""
    overrides = {'joint_sim': {'initial.joint_positions': [0.3, -0.2]}}
    procs = ctx.children()
    table = suite_processes(ctx, layout, rate, True, overrides) if graph == 'suite' else \
        mirror_processes(layout, rate, True)
    for label, argv in table.items():
        procs.start(label, argv, {'VSA_ARM_EXECUTOR': ctx.executor})
    return procs


def lockstep_run(ctx, graph='suite', layout='single', rate=LOOP_RATE_HZ):
    """The loop on the simulator's clock, as fast as it goes (or its mirror)."""
    ros = ctx.ros()          # the probe first: it must see the states from the start
    probe = ros.node('bench_probe')
    rows = raw_recorder(probe, JointState, 'joint_states', depth=10000)
    every = raw_recorder(probe, JointState, 'joint_states', depth=10000)   # never cleared
    procs = start_lockstep(ctx, graph, layout, rate)
    if not ros.spin_until(lambda: len(rows) > 50, 60.0):
        procs.check_alive()
        raise RuntimeError(f'no lockstep progress within 60 s (logs {ctx.log_dir})')
    usage = ros.measure(procs, ctx.duration, clear=[rows], warm_up=0.5)
    window = [(t, decode_joint_state(raw)) for t, raw in rows]
    stamps = [m.stamp_ns for _, m in window]
    rtf = (stamps[-1] - stamps[0]) / (window[-1][0] - window[0][0])
    steps_per_s = len(set(stamps)) / ((window[-1][0] - window[0][0]) * 1e-9)
    cpu = sum(v['cpu_core'] for v in usage.values())
    out = {'graph': graph, 'layout': layout, 'rate_hz': rate, 'real_time_factor': rtf,
           'steps_per_s': steps_per_s, 'cpu_total_core': cpu,
           'cpu_per_step_us': cpu / steps_per_s * 1e6, 'processes': usage}
    if graph == 'suite':
        out['fingerprint'] = fingerprint(ros, every)
    out['table'] = [('real-time factor', f'{fmt(rtf, 2)}x ({fmt(steps_per_s)} steps/s at '
                                         f'{rate:g} Hz)'),
                    ('CPU total / per step', f'{fmt(cpu, 3)} core / '
                                             f'{fmt(out["cpu_per_step_us"])} us')]
    if 'fingerprint' in out:
        out['table'].append(('fingerprint states', f'{len(out["fingerprint"])} in '
                                                   f'{FINGERPRINT_S} s simulated'))
    return out


def lockstep_twice(ctx, layout='single', rate=LOOP_RATE_HZ):
    """Determinism: two fresh lockstep runs, their joint_states compared to the bit."""
    prints = []
    for _ in range(2):
        ros = ctx.ros()
        rows = raw_recorder(ros.node('bench_probe'), JointState, 'joint_states', depth=10000)
        procs = start_lockstep(ctx, 'suite', layout, rate)
        prints.append(fingerprint(ros, rows))
        procs.check_alive()
        procs.stop()
        ros.close()
    a, b = prints
    common = sorted(set(a) & set(b), key=int)
    differ = [s for s in common if a[s] != b[s]]
    expected = int(round((FINGERPRINT_S[1] - FINGERPRINT_S[0]) * rate)) + 1
    out = {'rate_hz': rate, 'compared_states': len(common), 'expected_states': expected,
           'differing_states': len(differ),
           # A probe that falls behind (a loaded machine) misses states: the writer
           # keeps the last 10. The verdict needs MIN_COMPARED of them (else None).
           'deterministic': None if len(common) < MIN_COMPARED else not differ,
           'first_difference_s': int(differ[0]) * 1e-9 if differ else None}
    verdict = {True: 'yes', None: f'not judged (fewer than {MIN_COMPARED} compared)',
               False: f'no: {len(differ)} differ, first at {out["first_difference_s"]} s'}
    out['table'] = [('states compared', f'{len(common)} of {expected} in {FINGERPRINT_S} s '
                                        f'simulated at {rate:g} Hz'),
                    ('bit-identical', verdict[out['deterministic']])]
    return out


def fingerprint(ros, rows):
    """{stamp: sha1 of the joint_states bytes} over FINGERPRINT_S of simulated time (the
    rows recorded so far, then more until the window is passed)."""
    lo, hi = (int(t * 1e9) for t in FINGERPRINT_S)
    ros.spin_until(lambda: rows and decode_joint_state(rows[-1][1]).stamp_ns > hi, 60.0)
    out = {}
    for _t, raw in rows:
        stamp = decode_joint_state(raw).stamp_ns
        if lo <= stamp <= hi:
            out[str(stamp)] = hashlib.sha1(raw).hexdigest()[:16]
    return out


def chain(ctx, rate=1000, relays=4):
    """The load yardstick of the targets: four bare rclpy relays chained in one process at 1 kHz."""
    procs = ctx.children()
    procs.start('chain', node_proc_argv('chain', str(relays)), {'VSA_ARM_EXECUTOR': ctx.executor})
    ros = ctx.ros()
    probe = ros.node('bench_probe')
    out = recorder(probe, JointState, 'chain/out')
    pub = probe.create_publisher(JointState, 'chain/in', 10)

    def send():
        stamp = probe.get_clock().now()
        pub.publish(joint_state(MOTORS, [0.5] * 4, [0.0] * 4, [0.0] * 4, stamp=stamp.to_msg()))
    probe.create_timer(1.0 / rate, send)
    if not ros.spin_until(lambda: len(out) > 10, 60.0):
        raise RuntimeError('nothing came out of the relay chain within 60 s')
    usage = ros.measure(procs, ctx.duration, clear=[out])['chain']
    lat = summary_us([r[0] - r[1] for r in out])
    legs = relays + 1      # probe -> relay0 -> ... -> relay3 -> probe
    return {'relays': relays, 'rate_hz': rate, 'end_to_end': lat,
            'hop_p50_us': lat['p50_us'] / legs, 'hop_p99_us': lat['p99_us'] / legs,
            'cpu_total_core': usage['cpu_core'], 'rss_mb': usage['rss_mb'],
            'table': [('per hop p50/p99', f'{fmt(lat["p50_us"] / legs)} / '
                                          f'{fmt(lat["p99_us"] / legs)} us'),
                      ('process CPU', f'{fmt(usage["cpu_core"], 3)} core')]}


# The default launch and its mirror first: the figures the targets judge.
register('loop_default', loop)
register('mirror_default', loop, graph='mirror')
register('chain_1000hz', chain)
register('loop_default_realtime', loop, realtime=10)
register('mirror_default_realtime', loop, graph='mirror', realtime=10)
register('lockstep_single', lockstep_run)
register('mirror_lockstep_single', lockstep_run, graph='mirror')
register('lockstep_single_1000hz', lockstep_run, rate=1000.0)
register('mirror_lockstep_single_1000hz', lockstep_run, graph='mirror', rate=1000.0)
register('lockstep_deterministic', lockstep_twice)
register('loop_single', loop, layout='single')
register('mirror_single', loop, graph='mirror', layout='single')
register('loop_per_node', loop, quick=False, layout='per-node')
register('mirror_per_node', loop, quick=False, graph='mirror', layout='per-node')
register('callbacks_default', loop, timing=True)
register('callbacks_mirror_default', loop, graph='mirror', timing=True)
register('callbacks_single', loop, quick=False, layout='single', timing=True)
register('callbacks_mirror_single', loop, quick=False, graph='mirror', layout='single',
         timing=True)
register('loop_default_numba', loop, quick=False, params={'joint_sim': {'use_numba': True}})
register('loop_default_1000hz', loop, quick=False, rate=1000.0)
register('mirror_default_1000hz', loop, quick=False, graph='mirror', rate=1000.0)
register('lockstep_two', lockstep_run, quick=False, layout='two')
_XML = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'fastdds')
for _tag, _env in (('async', {'RMW_FASTRTPS_PUBLICATION_MODE': 'ASYNCHRONOUS'}),
                   ('no_intraprocess', {'FASTRTPS_DEFAULT_PROFILES_FILE':
                                        os.path.join(_XML, 'no_intraprocess.xml')})):
    register(f'loop_default_{_tag}', loop, quick=False, env=_env)
# Fast DDS's own localhost transports (shared memory and UDP: VSA_ARM_TRANSPORT=shm), and
# its mirror: what the suite ran on before its UDP-only default
register('loop_default_shm', loop, quick=False, env={'VSA_ARM_TRANSPORT': 'shm'})
register('mirror_default_shm', loop, quick=False, graph='mirror',
         env={'VSA_ARM_TRANSPORT': 'shm'})

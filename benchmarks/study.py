#!/usr/bin/env python3
"""Layout / transport / message-count study of the closed loop.

    python benchmarks/study.py matrix layouts --reps 3 --duration 10 --output /tmp/l.json
    python benchmarks/study.py matrix transport --reps 3 --output /tmp/t.json
    python benchmarks/study.py one '{"graph": "suite", "layout": "two", "rate": 1000}'

``matrix SET`` runs every configuration of SET once per repetition,
interleaved (A B C A B C ...), each in a fresh ``one`` subprocess on its own
ROS_DOMAIN_ID (201..230) with the configuration's environment (Fast DDS
transport variables apply to the probe too). A configuration:

  graph   suite (the real nodes) | pid4 (decoupler + one 4-motor PID node +
          joint_sim) | mirror (bare rclpy graph with the suite's topics, QoS,
          fan-out and rates: the yardstick) | chain (run.py's 4 bare relays)
  layout  multi (one process per node) | single (one process) | two
          (control nodes in one process, the plant in another)
  rate    joint_sim rate [Hz]
  env     extra environment {name: value}

Each run: start, wait until the loop closes, 1 s warm-up, ``duration`` s
window. Figures: rate, on-time fraction (|period error| < 0.5 ms, lost
cycles late), lost cycles, CPU per process and total, CPU per cycle [us],
load average before and after.
"""

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

CONTROL = ['decoupler', 'shoulder_m1_pid', 'shoulder_m2_pid', 'elbow_m1_pid', 'elbow_m2_pid']
MOTORS = ['shoulder_m1', 'shoulder_m2', 'elbow_m1', 'elbow_m2']
XML_DIR = os.path.join(HERE, 'fastdds')


def study_argv(*args):
    return [sys.executable, os.path.join(HERE, 'study_proc.py'), *args]


def process_table(cfg, files, ros_args):
    """{label: argv} of the processes of one configuration."""
    from vsa_arm_control.config import NAMESPACE
    from vsa_arm_bringup.suite import suite
    graph, layout, rate = cfg['graph'], cfg['layout'], cfg['rate']
    if graph == 'mirror':
        sim = ['mirror_sim']
        control = ['mirror_decoupler'] + [f'mirror_pid:{m}' for m in MOTORS]
        groups = {'multi': [[n] for n in control + sim], 'single': [control + sim],
                  'two': [control, sim]}[layout]
        return {','.join(g).replace('mirror_', ''): study_argv('mirror', ','.join(g),
                                                               '--rate', str(rate))
                for g in groups}
    control = CONTROL if graph == 'suite' else ['decoupler', 'pid4']
    groups = {'multi': [[n] for n in control + ['joint_sim']],
              'single': [control + ['joint_sim']], 'two': [control, ['joint_sim']]}[layout]
    specs = {s.name: s for s in suite()}
    out = {}
    for g in groups:
        if len(g) == 1 and g[0] in specs:      # exactly what vsa_arm_launch runs
            out[g[0]] = specs[g[0]].command(NAMESPACE, files)
        else:
            out['+'.join(g) if len(g) < 3 else f'{len(g)} nodes'] = study_argv(
                'specs', ','.join(g), *ros_args)
    return out


def run_one(cfg):
    """One configuration in this process (the probe) + its children."""
    from harness import Children, Ros, machine_state, params_args, params_files, \
        period_stats, recorder
    from sensor_msgs.msg import JointState
    from vsa_arm_bringup.suite import suite
    from vsa_arm_control.model import JOINTS
    from vsa_arm_control.ros_common import joint_state

    rate, duration = cfg['rate'], cfg.get('duration', 10.0)
    before = machine_state()['loadavg_1_5_15']
    overrides = {'joint_sim': {'rate': float(rate)}}
    for spec in suite():
        if spec.name.endswith('_pid'):
            overrides[spec.name] = {**spec.parameters, 'rate': float(rate)}
    files = params_files(overrides)
    log_dir = tempfile.mkdtemp(prefix='vsa_study_')
    procs = Children(log_dir)
    ros = None
    try:
        env = {'VSA_ARM_EXECUTOR': 'events'}
        if cfg['graph'] == 'chain':
            from harness import node_proc_argv
            procs.start('chain', node_proc_argv('chain', '4'), env)
        else:
            for label, argv in process_table(cfg, files, params_args(files)).items():
                procs.start(label, argv, env)
        ros = Ros('events')
        probe = ros.node('bench_probe')
        t_start = time.monotonic()
        if cfg['graph'] == 'chain':
            return chain_measure(ros, probe, procs, rate, duration, before)
        states = recorder(probe, JointState, 'motor_states')
        commands = recorder(probe, JointState, 'motor_command')
        setpoint = probe.create_publisher(JointState, 'joint_setpoint', 10)
        needs_setpoint = cfg['graph'] != 'mirror'
        ok = ros.spin_until(
            lambda: len({n for c in commands[-40:] for n in c[2].name}) == 4 and
            (setpoint.get_subscription_count() > 0 or not needs_setpoint), 60.0)
        procs.check_alive()
        if not ok:
            raise RuntimeError(f'the loop did not close within 60 s (logs {log_dir})')
        closed_s = time.monotonic() - t_start
        t0 = time.monotonic()
        last = [0.0]

        def move():
            now = time.monotonic()
            if now - last[0] >= 0.05:
                last[0] = now
                s = math.sin(2 * math.pi * 0.5 * (now - t0))
                setpoint.publish(joint_state(JOINTS, [0.4 + 0.2 * s, 0.1 - 0.1 * s]))
        probe.destroy_subscription(commands.subscription)
        usage = ros.measure(procs, duration, clear=[states], every=move,
                            extra_pids={'probe': os.getpid()})
        fig = period_stats([s[1] for s in states], rate)
        suite_cpu = sum(v['cpu_core'] for k, v in usage.items() if k != 'probe')
        fig.update(cpu_total=suite_cpu, cpu={k: round(v['cpu_core'], 4) for k, v in usage.items()},
                   cpu_per_cycle_us=suite_cpu / fig['rate_achieved_hz'] * 1e6,
                   closed_s=closed_s, load_before=before,
                   load_after=machine_state()['loadavg_1_5_15'])
        return fig
    finally:
        if ros is not None:
            ros.close()
        procs.stop()
        for f in files[1:]:
            os.unlink(f)


def chain_measure(ros, probe, procs, rate, duration, before):
    from harness import machine_state, recorder, summary_us
    from sensor_msgs.msg import JointState
    from vsa_arm_control.model import MOTORS as M
    from vsa_arm_control.ros_common import joint_state
    out = recorder(probe, JointState, 'chain/out')
    pub = probe.create_publisher(JointState, 'chain/in', 10)

    def send():
        pub.publish(joint_state(M, [0.5] * 4, [0.0] * 4, [0.0] * 4,
                                stamp=probe.get_clock().now().to_msg()))
    probe.create_timer(1.0 / rate, send)
    if not ros.spin_until(lambda: len(out) > 10, 60.0):
        raise RuntimeError('nothing came out of the relay chain')
    usage = ros.measure(procs, duration, clear=[out], extra_pids={'probe': os.getpid()})
    lat = summary_us([r[0] - r[1] for r in out])
    return {'cpu_total': usage['chain']['cpu_core'], 'cpu': {k: v['cpu_core'] for k, v in
                                                             usage.items()},
            'hop_p50_us': lat['p50_us'] / 5, 'hop_p99_us': lat['p99_us'] / 5,
            'received': lat['n'], 'load_before': before,
            'load_after': machine_state()['loadavg_1_5_15']}


# --- configuration sets ------------------------------------------------------------

def xml(name):
    return os.path.join(XML_DIR, name)


SETS = {
    'layouts': [dict(graph='chain', layout='single', rate=1000)] + [
        dict(graph=g, layout=lay, rate=r) for r in (1000, 500)
        for g in ('suite', 'mirror') for lay in ('multi', 'two', 'single')],
    'transport': [dict(graph='chain', layout='single', rate=1000)] + [
        dict(graph='suite', layout=lay, rate=1000, env=env, tag=tag)
        for lay in ('multi', 'single')
        for tag, env in (('default', {}),
                         ('SHM', {'FASTDDS_BUILTIN_TRANSPORTS': 'SHM'}),
                         ('UDPv4', {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}),
                         ('LARGE_DATA', {'FASTDDS_BUILTIN_TRANSPORTS': 'LARGE_DATA'}),
                         ('xml_shm', {'FASTRTPS_DEFAULT_PROFILES_FILE': xml('shm_only.xml')}),
                         ('xml_datasharing', {'FASTRTPS_DEFAULT_PROFILES_FILE':
                                              xml('data_sharing.xml'),
                                              'RMW_FASTRTPS_USE_QOS_FROM_XML': '1'}),
                         ('async', {'RMW_FASTRTPS_PUBLICATION_MODE': 'ASYNCHRONOUS'}))],
    'xml2': [dict(graph='chain', layout='single', rate=1000)] + [
        dict(graph='suite', layout=lay, rate=1000, env=env, tag=tag)
        for lay, tag, env in (
            ('single', 'default', {}),
            ('single', 'xml_no_intraprocess',
             {'FASTRTPS_DEFAULT_PROFILES_FILE': xml('no_intraprocess.xml')}),
            ('multi', 'default', {}),
            ('multi', 'xml_udp_only', {'FASTRTPS_DEFAULT_PROFILES_FILE': xml('udp_only.xml')}),
            ('multi', 'xml_shm', {'FASTRTPS_DEFAULT_PROFILES_FILE': xml('shm_only.xml')}))],
    'compact': [dict(graph='chain', layout='single', rate=1000)] + [
        dict(graph=g, layout=lay, rate=r) for g, r in (('suite', 1000), ('mirror', 1000),
                                                       ('pid4', 1000), ('suite', 500),
                                                       ('pid4', 500))
        for lay in ('multi', 'two', 'single')],
    'pid4': [dict(graph='chain', layout='single', rate=1000)] + [
        dict(graph=g, layout=lay, rate=r) for r in (1000, 500)
        for g in ('suite', 'pid4') for lay in ('multi', 'two', 'single')],
}


def label(cfg):
    return f'{cfg["graph"]}/{cfg["layout"]}/{cfg["rate"]}' + (f'/{cfg["tag"]}'
                                                              if cfg.get('tag') else '')


def matrix(name, reps, duration, output, only=None):
    configs = [c for c in SETS[name] if not only or any(o in label(c) for o in only)]
    results = []
    domain = 201
    for rep in range(reps):
        for cfg in configs:
            cfg = dict(cfg, duration=duration)
            env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                       ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', **cfg.get('env', {}))
            domain = 201 + (domain - 200) % 30
            t0 = time.monotonic()
            for attempt in range(2):    # a broken run (error, < 60 % of the rate): once more
                fig = run_subprocess(cfg, env)
                broken = 'error' in fig or fig.get('rate_achieved_hz', 1e9) < 0.6 * cfg['rate'] \
                    or fig.get('lost_cycles', 0) < 0      # < 0: another publisher (crosstalk)
                if not broken:
                    break
                fig['discarded'] = True
                results.append(dict(fig, config=label(cfg), rep=rep))
            if broken:
                continue            # already recorded as discarded
            if attempt:
                fig['retried'] = True
            fig.update(config=label(cfg), rep=rep, wall_s=round(time.monotonic() - t0, 1))
            results.append(fig)
            print(brief(fig), flush=True)
            if output:
                with open(output, 'w') as f:
                    json.dump(results, f, indent=1)
    print_summary(results)
    return results


FIFO = []     # e.g. ['chrt', '-f', '10']: the run (probe and children) under SCHED_FIFO


def run_subprocess(cfg, env):
    """``one`` in its own session; on a timeout the whole group goes (no orphans)."""
    import signal
    proc = subprocess.Popen(FIFO + [sys.executable, __file__, 'one', json.dumps(cfg)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=240)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
        return {'error': 'timeout'}
    try:
        return json.loads(stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        return {'error': (stderr or stdout)[-2000:]}


def brief(fig):
    if 'error' in fig:
        return f'{fig["config"]:32s} rep {fig["rep"]}: ERROR {fig["error"][-300:]}'
    if 'hop_p50_us' in fig:
        return (f'{fig["config"]:32s} rep {fig["rep"]}: cpu {fig["cpu_total"]:.3f} hop p50 '
                f'{fig["hop_p50_us"]:.0f} us, load {fig["load_before"][0]:.2f}')
    return (f'{fig["config"]:32s} rep {fig["rep"]}: {fig["rate_achieved_hz"]:7.1f} Hz, on time '
            f'{100 * fig["on_time_fraction"]:6.2f} %, lost {fig["lost_cycles"]:4d}, cpu '
            f'{fig["cpu_total"]:.3f} ({fig["cpu_per_cycle_us"]:.0f} us/cycle), p99 '
            f'{fig["period_error_p99_us"]:.0f} us, load {fig["load_before"][0]:.2f}, '
            f'procs {fig["cpu"]}')


def print_summary(results):
    by = {}
    for r in results:
        if 'error' not in r and not r.get('discarded') and \
                r.get('rate_achieved_hz', 1e9) >= 0.6 * r.get('rate_nominal_hz', 0) and \
                r.get('lost_cycles', 0) >= 0:
            by.setdefault(r['config'], []).append(r)
    print('\nconfig                            n  on-time% (min..max)    CPU core (min..max)  '
          'us/cycle  load1')
    for cfg, rs in by.items():
        if 'hop_p50_us' in rs[0]:
            cpu = [r['cpu_total'] for r in rs]
            print(f'{cfg:32s} {len(rs):2d}  {"":22s} {statistics.median(cpu):.3f} '
                  f'({min(cpu):.3f}..{max(cpu):.3f})  hop p50 '
                  f'{statistics.median(r["hop_p50_us"] for r in rs):.0f} us')
            continue
        on = [100 * r['on_time_fraction'] for r in rs]
        cpu = [r['cpu_total'] for r in rs]
        cyc = [r['cpu_per_cycle_us'] for r in rs]
        load = [r['load_before'][0] for r in rs]
        print(f'{cfg:32s} {len(rs):2d}  {statistics.median(on):6.2f} ({min(on):6.2f}..'
              f'{max(on):6.2f})  {statistics.median(cpu):.3f} ({min(cpu):.3f}..{max(cpu):.3f})  '
              f'{statistics.median(cyc):6.0f}  {statistics.median(load):.2f}')


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('mode', choices=('one', 'matrix', 'summary'))
    parser.add_argument('what', help='JSON configuration (one), set name (matrix) or file')
    parser.add_argument('--reps', type=int, default=3)
    parser.add_argument('--duration', type=float, default=10.0)
    parser.add_argument('--output')
    parser.add_argument('--only', action='append', help='substring of the labels to run')
    parser.add_argument('--fifo', type=int, help='run each configuration under SCHED_FIFO '
                        'at this priority (chrt -f; root)')
    args = parser.parse_args(argv)
    if args.fifo:
        FIFO[:] = ['chrt', '-f', str(args.fifo)]
    if args.mode == 'one':
        fig = run_one(json.loads(args.what))
        print(json.dumps(fig))
    elif args.mode == 'summary':
        with open(args.what) as f:
            print_summary(json.load(f))
    else:
        matrix(args.what, args.reps, args.duration, args.output, args.only)
    return 0


if __name__ == '__main__':
    sys.exit(main())

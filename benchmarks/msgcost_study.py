#!/usr/bin/env python3
"""CPU cost of a message in and out, in one process and across processes.

    python benchmarks/msgcost_study.py micro
        tight loops in one process, no executor: publish (bytes) with 0 / 1 / 4
        matched local readers, take (raw) of a waiting sample, take of nothing.
    python benchmarks/msgcost_study.py matrix [--reps 3] [--duration 10] [--output F]
        a publisher at 1 kHz sending M JointStates of E entries per tick (the
        PIDs' motor_command: M=4, E=1 today; M=1, E=4 as one node) to a
        subscriber that takes them as joint_sim does (polled at each 1 kHz step)
        or on an executor callback; both in one process or in two. CPU of each
        process over the window; M=0 (timers only) is the baseline.

Each matrix run is a fresh pair of processes on its own ROS_DOMAIN_ID.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
FIFO = []      # e.g. ['chrt', '-f', '10'] (--fifo)
MOTORS = ['shoulder_m1', 'shoulder_m2', 'elbow_m1', 'elbow_m2']


def dump(name, count):
    path = os.path.join(os.environ['COST_DIR'], name)
    with open(path + '.tmp', 'w') as f:
        f.write(str(count))
    os.replace(path + '.tmp', path)


def read_counts(d):
    out = {}
    for name in ('pub', 'sub'):
        try:
            with open(os.path.join(d, name)) as f:
                out[name] = int(f.read())
        except (OSError, ValueError):
            out[name] = 0
    return out


def make_nodes(role, m, e, sub_mode, rate, context):
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from vsa_arm_control.ros_common import PolledInputs, latest_value_qos
    from vsa_arm_control.wire import JointStateEncoder
    nodes = []
    if role in ('pub', 'both'):
        class Pub(Node):
            def __init__(self):
                super().__init__('cost_pub', context=context)
                self.pubs = [self.create_publisher(JointState, 'cost/cmd', 10)
                             for _ in range(max(m, 1))]
                self.msgs = [JointStateEncoder(MOTORS[i:i + e] if m > 1 else MOTORS[:e],
                                               fields=('effort',)).encode(1, 2, (0.5,) * e)
                             for i in range(max(m, 1))]
                self.n = m
                self.create_timer(1.0 / rate, self.tick)

                self.count = 0
                self.create_timer(0.25, lambda: dump('pub', self.count))

            def tick(self):
                for i in range(self.n):
                    self.pubs[i].publish(self.msgs[i])
                self.count += self.n
        nodes.append(Pub())
    if role in ('sub', 'both'):
        class Sub(PolledInputs, Node):
            def __init__(self):
                super().__init__('cost_sub', context=context)
                self.count = 0
                if sub_mode == 'polled':
                    self.sub = self.create_polled_subscription(
                        JointState, 'cost/cmd', self.on_msg, latest_value_qos(10), raw=True)
                    self.create_timer(1.0 / rate, lambda: self.take_polled(self.sub))
                else:
                    self.create_subscription(JointState, 'cost/cmd', self.on_msg,
                                             latest_value_qos(10), raw=True)
                    self.create_timer(1.0 / rate, lambda: None)

                self.create_timer(0.25, lambda: dump('sub', self.count))

            def on_msg(self, raw):
                self.count += 1
        nodes.append(Sub())
    return nodes


def run_pair(m, e, sub_mode, layout, rate, duration, domain, transport='default'):
    from harness import CpuWindow, machine_state
    import tempfile
    cost_dir = tempfile.mkdtemp(prefix='vsa_cost_')
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               VSA_ARM_EXECUTOR='events', COST_DIR=cost_dir)
    if transport != 'default':
        env['FASTDDS_BUILTIN_TRANSPORTS'] = transport
    me = FIFO + [sys.executable, __file__, 'proc']
    args = [str(m), str(e), sub_mode, str(rate)]
    if layout == 'one':
        procs = {'both': subprocess.Popen(me + ['both'] + args, env=env)}
    else:
        procs = {'pub': subprocess.Popen(me + ['pub'] + args, env=env),
                 'sub': subprocess.Popen(me + ['sub'] + args, env=env)}
    load = machine_state()['loadavg_1_5_15'][0]
    try:
        # start + discovery: until the subscriber counts (or 30 s), then 1 s warm-up
        end = time.monotonic() + 30.0
        while time.monotonic() < end and m and read_counts(cost_dir)['sub'] == 0:
            time.sleep(0.1)
        time.sleep(1.0 if m else 3.0)
        c0 = read_counts(cost_dir)
        w = CpuWindow({k: p.pid for k, p in procs.items()})
        time.sleep(duration)
        usage = w.finish()
        c1 = read_counts(cost_dir)
    finally:
        for p in procs.values():
            p.send_signal(2)
        for p in procs.values():
            p.wait(10)
    return {'m': m, 'e': e, 'sub_mode': sub_mode, 'layout': layout, 'transport': transport,
            'cpu': {k: v['cpu_core'] for k, v in usage.items()},
            'cpu_total': sum(v['cpu_core'] for v in usage.values()), 'load': load,
            'sent_per_s': (c1['pub'] - c0['pub']) / duration,
            'received_per_s': (c1['sub'] - c0['sub']) / duration}


def matrix(reps, duration, output):
    mes = ((0, 1), (4, 1), (1, 4))
    configs = [(m, e, 'polled', 'two', t) for t in ('default', 'SHM', 'UDPv4') for m, e in mes]
    configs += [(m, e, sm, lay, 'default') for lay, sm in (('one', 'polled'), ('two', 'callback'),
                                                           ('one', 'callback')) for m, e in mes]
    results = []
    domain = 201
    for rep in range(reps):
        for m, e, sm, lay, t in configs:
            r = run_pair(m, e, sm, lay, 1000, duration, domain, t)
            domain = 201 + (domain - 200) % 30
            r['rep'] = rep
            results.append(r)
            print(json.dumps(r), flush=True)
            if output:
                with open(output, 'w') as f:
                    json.dump(results, f, indent=1)
    summarize(results)


def summarize(results):
    by = {}
    for r in results:
        by.setdefault((r['layout'], r.get('transport', 'default'), r['sub_mode'], r['m'], r['e']),
                      []).append(r)
    print('\nlayout transport sub  M x E   CPU total  (pub / sub) [core]    '
          'extra vs M=0 per message [us]')
    for (lay, t, sm, m, e), rs in sorted(by.items()):
        base = by.get((lay, t, sm, 0, 1))
        cpu = statistics.median(r['cpu_total'] for r in rs)
        parts = {k: statistics.median(r['cpu'][k] for r in rs) for k in rs[0]['cpu']}
        extra = ''
        if m and base:
            b = statistics.median(r['cpu_total'] for r in base)
            bp = {k: statistics.median(r['cpu'][k] for r in base) for k in base[0]['cpu']}
            sent = statistics.median(r['sent_per_s'] for r in rs) or m * 1000
            recv = statistics.median(r['received_per_s'] for r in rs)
            per = (cpu - b) / sent * 1e6
            extra = f'{per:6.1f} total' + ''.join(
                f', {k} {(parts[k] - bp[k]) / sent * 1e6:5.1f}' for k in parts) + \
                f' (sent {sent:.0f}/s, received {recv:.0f}/s)'
        parts = {k: round(v, 3) for k, v in parts.items()}
        print(f'{lay:4s} {t:8s} {sm:9s} {m} x {e}   {cpu:.3f}  {parts}  {extra}')


def micro():
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from vsa_arm_control.ros_common import latest_value_qos
    from vsa_arm_control.wire import JointStateEncoder
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=232 - 1, signal_handler_options=SignalHandlerOptions.NO)
    node = Node('micro', context=context)
    out = {}
    raw1 = JointStateEncoder(MOTORS[:1], fields=('effort',)).encode(1, 2, (0.5,))
    raw4 = JointStateEncoder(MOTORS).encode(1, 2, (0.5,) * 4, (0.0,) * 4, (0.0,) * 4)
    n = 20000
    for readers in (0, 1, 4):
        topic = f'micro/t{readers}'
        pub = node.create_publisher(JointState, topic, 10)
        subs = [node.create_subscription(JointState, topic, lambda r: None,
                                         latest_value_qos(10), raw=True)
                for _ in range(readers)]
        deadline = time.monotonic() + 5
        while pub.get_subscription_count() < readers and time.monotonic() < deadline:
            time.sleep(0.01)
        for label, raw in (('1 entry', raw1), ('4 entries', raw4)):
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(n):
                pub.publish(raw)
                for s in subs:
                    with s.handle:
                        s.handle.take_message(s.msg_type, True)
            wall = (time.perf_counter() - t0) / n * 1e6
            cpu = (time.process_time() - c0) / n * 1e6
            out[f'publish+take x{readers}, {label}'] = {'wall_us': round(wall, 2),
                                                        'cpu_us': round(cpu, 2)}
    s = subs[0] if subs else None
    t0 = time.perf_counter()
    for _ in range(n):
        with s.handle:
            s.handle.take_message(s.msg_type, True)
    out['take of nothing'] = {'wall_us': round((time.perf_counter() - t0) / n * 1e6, 2)}
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    print(json.dumps(out, indent=1))


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if argv[0] == 'proc':
        role, m, e, sm, rate = argv[1], int(argv[2]), int(argv[3]), argv[4], float(argv[5])
        from vsa_arm_control.ros_common import spin_nodes
        if role == 'both':
            holder = {}

            def first(context):
                nodes = make_nodes('both', m, e, sm, rate, context)
                holder['second'] = nodes[1]
                return nodes[0]
            spin_nodes([first, lambda context: holder['second']])
        else:
            spin_nodes([lambda context: make_nodes(role, m, e, sm, rate, context)[0]])
        return 0
    parser = argparse.ArgumentParser()
    parser.add_argument('mode', choices=('micro', 'matrix', 'summary'))
    parser.add_argument('file', nargs='?')
    parser.add_argument('--reps', type=int, default=3)
    parser.add_argument('--duration', type=float, default=10.0)
    parser.add_argument('--output')
    parser.add_argument('--fifo', type=int, help='run the processes under SCHED_FIFO (chrt -f)')
    a = parser.parse_args(argv)
    if a.fifo:
        FIFO[:] = ['chrt', '-f', str(a.fifo)]
    if a.mode == 'micro':
        micro()
    elif a.mode == 'summary':
        with open(a.file) as f:
            summarize(json.load(f))
    else:
        matrix(a.reps, a.duration, a.output)
    return 0


if __name__ == '__main__':
    sys.exit(main())

#!/usr/bin/env python3
"""Lockstep real-time factor and determinism, three ways.

    python benchmarks/lockstep_study.py ros single|multi [--sim-time] [--seconds 10] \
        [--save FILE]
        the suite with joint_sim lockstep + publish_clock, over DDS; prints the
        real-time factor over the window and saves (stamp, q, dq bits) of the
        joint_states of the first simulated seconds to FILE (JSON).
    python benchmarks/lockstep_study.py compare A.json B.json
        how many joint_states of two runs are bit-identical at equal stamps.
    python benchmarks/lockstep_study.py direct [--steps N]
        the real node objects (decoupler, 4 x motor_pid, joint_sim) wired by
        direct calls instead of DDS (publish -> the subscriber's callback with
        the same bytes); no executor, no DDS: the cost of the node code alone.
    python benchmarks/lockstep_study.py pure [--steps N]
        the pure cores (Decoupler, 4 x Pid, Simulation) in one loop.

The arm starts off its equilibrium (initial.joint_positions [0.3, -0.2] rad)
so the run moves; no setpoint is sent (the decoupler holds the position it
measures at its first update), so nothing but the suite decides the motion.
"""

import argparse
import json
import os
import struct
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

INITIAL_Q = [0.3, -0.2]
KEEP_SIM_S = 5.0


def overrides(sim_time):
    from vsa_arm_bringup.suite import suite
    ov = {'joint_sim': {'lockstep': True, 'publish_clock': True,
                        'initial.joint_positions': INITIAL_Q}}
    for spec in suite():
        ov.setdefault(spec.name, {}).update(spec.parameters)
        if sim_time:
            ov[spec.name]['use_sim_time'] = True
    return ov


def run_ros(layout, seconds, sim_time, save):
    from harness import Children, Ros, machine_state, node_proc_argv, params_args, params_files
    from sensor_msgs.msg import JointState
    from vsa_arm_control.config import NAMESPACE
    from vsa_arm_bringup.suite import suite
    from vsa_arm_control.wire import decode_joint_state
    files = params_files(overrides(sim_time))
    log_dir = tempfile.mkdtemp(prefix='vsa_lockstep_')
    procs = Children(log_dir)
    before = machine_state()['loadavg_1_5_15']
    env = {'VSA_ARM_EXECUTOR': 'events'}
    try:
        if layout == 'single':
            procs.start('suite', node_proc_argv('suite', *params_args(files)), env)
        else:
            # joint_sim last: it starts stepping when the 4 PIDs answer
            for spec in suite():
                procs.start(spec.name, spec.command(NAMESPACE, files), env)
        ros = Ros('events')
        probe = ros.node('lockstep_probe')
        rows = []
        probe.create_subscription(JointState, 'joint_states',
                                  lambda raw: rows.append((time.monotonic(), raw)), 1000,
                                  raw=True)
        if not ros.spin_until(lambda: len(rows) > 50, 60.0):
            raise RuntimeError(f'no lockstep progress (logs {log_dir})')
        ros.spin_for(1.0)
        start = len(rows)
        usage = ros.measure(procs, seconds, warm_up=0.0)
        window = rows[start:]
        stamps = [decode_joint_state(r[1]).stamp_ns for r in window]
        rtf = (stamps[-1] - stamps[0]) * 1e-9 / (window[-1][0] - window[0][0])
        kept = []
        for _t, raw in rows:
            m = decode_joint_state(raw)
            if m.stamp_ns * 1e-9 > KEEP_SIM_S:
                break
            kept.append([m.stamp_ns, struct.pack('<4d', *m.position, *m.velocity).hex()])
        cpu = sum(v['cpu_core'] for v in usage.values())
        steps_per_s = len(set(stamps)) / (window[-1][0] - window[0][0])
        out = {'layout': layout, 'sim_time': sim_time, 'rtf': rtf, 'steps_per_s': steps_per_s,
               'cpu_total': cpu, 'cpu_us_per_step': cpu / steps_per_s * 1e6,
               'cpu': {k: round(v['cpu_core'], 3) for k, v in usage.items()},
               'load_before': before, 'load_after': machine_state()['loadavg_1_5_15'],
               'kept_states': len(kept)}
        if save:
            with open(save, 'w') as f:
                json.dump({'meta': out, 'states': kept}, f)
        ros.close()
        return out
    finally:
        procs.stop()
        for f in files[1:]:
            os.unlink(f)


def compare(a, b):
    with open(a) as f:
        sa = dict(map(tuple, json.load(f)['states']))
    with open(b) as f:
        sb = dict(map(tuple, json.load(f)['states']))
    common = sorted(set(sa) & set(sb))
    same = sum(1 for s in common if sa[s] == sb[s])
    first_diff = next((s for s in common if sa[s] != sb[s]), None)
    return {'common_stamps': len(common), 'identical': same,
            'first_difference_s': None if first_diff is None else first_diff * 1e-9}


def direct(steps):
    """The node objects wired by direct calls (publish -> callback, same bytes)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from harness import params_files
    from vsa_arm_control.config import NAMESPACE
    from vsa_arm_bringup.suite import suite
    from dataclasses import replace
    ov = overrides(False)
    ov['joint_sim']['publish_clock'] = False
    files = params_files(ov)
    context = rclpy.context.Context()
    rclpy.init(args=['--ros-args', '--params-file', files[0], '--params-file', files[1]],
               context=context, signal_handler_options=SignalHandlerOptions.NO,
               domain_id=231)
    nodes = {s.name: replace(s).create(context, NAMESPACE) for s in suite()}
    sim, dec = nodes['joint_sim'], nodes['decoupler']
    pids = [nodes[n] for n in nodes if n.endswith('_pid')]
    pending = []
    states_out = []
    sim.pub_motors.publish = pending.append
    sim.pub_joints.publish = lambda raw: (setattr(dec, '_joint_states_raw', raw),
                                          states_out.append(raw))

    def dec_motor_states(raw):
        if not dec.core.ready:
            dec._motor_states_raw = raw
    no_take = (lambda sub: 0)
    dec.take_polled = no_take
    for p in pids:
        p.take_polled = no_take
        p.command_pub.publish = sim._on_command

    def to_pids(raw):
        for p in pids:
            p._on_setpoint(raw)
    dec.motor_pub.publish = to_pids
    sim._publish()                     # the initial state
    t0, c0 = time.perf_counter(), time.process_time()
    n = 0
    while n < steps:
        raw = pending.pop()
        dec_motor_states(raw)
        if n % 2 == 0:
            dec._update()
        for p in pids:
            p._on_state(raw)           # the 4th command steps the sim (-> pending)
        n += 1
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    from vsa_arm_control.wire import decode_joint_state
    last = decode_joint_state(states_out[-1])
    for node in nodes.values():
        node.destroy_node()
    rclpy.try_shutdown(context=context)
    for f in files[1:]:
        os.unlink(f)
    return {'steps': n, 'sim_steps': sim.sim.steps, 'wall_s': wall,
            'us_per_step': wall / n * 1e6, 'rtf': n * 1e-3 / wall,
            'cpu_us_per_step': cpu / n * 1e6, 'rtf_per_cpu': n * 1e-3 / cpu,
            'final_q': list(last.position), 'final_bits':
            struct.pack('<2d', *last.position).hex()}


def pure(steps):
    from vsa_arm_control.decoupler import Decoupler
    from vsa_arm_control.model import ArmParams
    from vsa_arm_control.pid import Gains, Pid, gains_with
    from vsa_arm_sim.integrator import Simulation
    from vsa_arm_sim.plant import ArmPlant, initial_state
    import yaml
    from vsa_arm_control.config import find_params_file
    with open(find_params_file()) as f:
        g = yaml.safe_load(f)['/vsa_arm/shoulder_m1_pid']['ros__parameters']['gains']
    p = ArmParams()
    sim = Simulation(ArmPlant(p), 1e-3, 1, initial_state(INITIAL_Q, [0.0] * 4))
    core = Decoupler(p)
    pids = [Pid(gains_with(Gains(), g)) for _ in range(4)]
    x = sim.x
    core.reset(x[:2], [p.stiffness_min] * 2)
    q_hold = list(x[:2])
    t0, c0 = time.perf_counter(), time.process_time()
    out = None
    for n in range(steps):
        if n % 2 == 0:
            out = core.update(2e-3, q_hold, [5.0, 5.0], x[:2], x[2:4])
        u = [pids[i].update(out.theta[i], x[4 + i], 1e-3, out.theta_rate[i], x[8 + i])
             for i in range(4)]
        x = sim.step(u + [0.0, 0.0])
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    return {'steps': steps, 'us_per_step': wall / steps * 1e6, 'rtf': steps * 1e-3 / wall,
            'cpu_us_per_step': cpu / steps * 1e6, 'rtf_per_cpu': steps * 1e-3 / cpu}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('mode', choices=('ros', 'compare', 'direct', 'pure'))
    parser.add_argument('args', nargs='*')
    parser.add_argument('--seconds', type=float, default=10.0)
    parser.add_argument('--steps', type=int, default=20000)
    parser.add_argument('--sim-time', action='store_true', help='use_sim_time on every node')
    parser.add_argument('--save')
    a = parser.parse_args(argv)
    if a.mode == 'ros':
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        out = run_ros(a.args[0], a.seconds, a.sim_time, a.save)
    elif a.mode == 'compare':
        out = compare(*a.args)
    elif a.mode == 'direct':
        out = direct(a.steps)
    else:
        out = pure(a.steps)
    print(json.dumps(out))
    return 0


if __name__ == '__main__':
    sys.exit(main())

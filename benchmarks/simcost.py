"""The simulator and the pure cores: headless speed, the joint_sim node alone, costs per call."""

import json
import os
import subprocess
import sys
import time
import timeit

from harness import benchmark, fmt, node_proc_argv, params_args, recorder, register
from sensor_msgs.msg import JointState
from vsa_arm_control.rates import LOOP_RATE_HZ


@benchmark('sim_headless')
def sim_headless(ctx):
    """RTF of the 2-DOF arm at 1 ms steps (tools/sim_speed.py), plain Python and numba."""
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


def sim_node(ctx, numba):
    """joint_sim alone at the loop rate in its own process: CPU, the share spent stepping."""
    files = ctx.files({'joint_sim': {'use_numba': numba}})
    timing_path = os.path.join(ctx.log_dir, f'sim_timing_{numba}.json')
    procs = ctx.children()
    procs.start('joint_sim', node_proc_argv('joint_sim', '--timing', timing_path,
                                            *params_args(files)),
                {'VSA_ARM_EXECUTOR': ctx.executor})
    ros = ctx.ros()
    probe = ros.node('bench_probe')
    states = recorder(probe, JointState, 'motor_states')
    if not ros.spin_until(lambda: len(states) > 100, 60.0):
        raise RuntimeError('joint_sim did not publish within 60 s')
    usage = ros.measure(procs, ctx.duration, warm_up=0.5)['joint_sim']
    procs.stop()
    with open(timing_path) as f:
        timing = json.load(f)
    step_us = timing['step_s'] / max(timing['steps'], 1) * 1e6
    callback_us = timing['callback_s'] / max(timing['steps'], 1) * 1e6
    step_core = step_us * 1e-6 * LOOP_RATE_HZ
    return {'jit': timing['jit'], 'node_cpu_core': usage['cpu_core'], 'rss_mb': usage['rss_mb'],
            'step_us': step_us, 'step_callback_us': callback_us,
            'step_share_of_node_cpu': step_core / usage['cpu_core'],
            'table': [('stepper', 'numba' if timing['jit'] else 'plain Python'),
                      ('node CPU', f'{fmt(usage["cpu_core"], 3)} core, '
                       f'RSS {fmt(usage["rss_mb"])} MB'),
                      ('RK4 step / whole step callback',
                       f'{fmt(step_us, 1)} / {fmt(callback_us, 1)} us'),
                      ('sim share of node CPU', f'{100 * step_core / usage["cpu_core"]:.1f} %')]}


register('sim_node', sim_node, numba=False)
register('sim_node_numba', sim_node, quick=False, numba=True)


# --- pure control code ------------------------------------------------------------------

@benchmark('pure_costs')
def pure_costs(ctx):
    """Cost per call of Decoupler.update, Pid.update and the JointState wire codec."""
    from vsa_arm_control.decoupler import Decoupler
    from vsa_arm_control.model import ArmParams
    from vsa_arm_control.pid import Gains, Pid
    params = ArmParams()
    core = Decoupler(params)
    core.start(0.0, [0.3, -0.2], [0.6, 0.4, 0.5, 0.5])       # holding the measured pose
    core.set_joint_setpoint(0.0, [0.35, -0.2])
    pid = Pid(Gains())
    n_dec, n_pid = (1000, 10000) if ctx.quick else (5000, 50000)
    clock = iter(range(1, 10 ** 9))

    def best(fn, n):
        return min(timeit.repeat(fn, number=n, repeat=3)) / n * 1e6
    dec = best(lambda: core.update(next(clock) * 0.002, [0.3, -0.2], [0.0, 0.0]), n_dec)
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


@benchmark('pure_loop')
def pure_loop(ctx):
    """The whole loop without ROS (vsa_arm_sim.headless, the default rates): its RTF, the
    ceiling of any lockstep run."""
    from vsa_arm_sim.headless import HeadlessArm
    seconds = 2.0 if ctx.quick else 6.0
    arm = HeadlessArm()
    arm.set_setpoint((0.5, 0.2))
    arm.run(0.2)                                      # warm-up (and any JIT load)
    t0 = time.perf_counter()
    arm.run(seconds)
    wall = time.perf_counter() - t0
    steps = seconds * LOOP_RATE_HZ
    return {'real_time_factor': seconds / wall, 'us_per_step': wall / steps * 1e6,
            'table': [('pure loop', f'{fmt(seconds / wall, 1)}x real time, '
                                    f'{fmt(wall / steps * 1e6, 1)} us per step')]}

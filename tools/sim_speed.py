#!/usr/bin/env python3
"""Real-time factor of a headless arm simulation (no ROS): prints the figures.

    python tools/sim_speed.py            # 10 s of simulated time per case
    python tools/sim_speed.py --seconds 2 --repeat 1
    python tools/sim_speed.py --jit off  # plain Python only (also: on, both)

Each case runs the 2-DOF plant with the fused RK4 (vsa_arm_sim.integrator) at
1 ms control steps, motor torques changing every step (a PD hold on the motor
angles, as the PIDs would apply), and reports the real-time factor
RTF = simulated time / wall time (best of --repeat runs). A lean plain-Python
RK4 step of the paper's one-joint model is timed too, as a yardstick for the
speed of this machine's Python.

``--jit both`` (default) runs every case with the plain-Python stepper and,
when numba is installed, with the numba-compiled one (vsa_arm_sim.integrator,
VSA_ARM_JIT); ``headless_rtf`` is what benchmarks/run.py reuses.
"""

import argparse
import math
import time

from vsa_arm_control.model import ArmParams
from vsa_arm_sim.integrator import Simulation, jit_kernel
from vsa_arm_sim.plant import ArmPlant, ContactParams, initial_state

DT = 1e-3


FREE_POSE = ((0.6, -0.6), (0.9, 0.6, 0.7, 0.7))
# m1 pulls the shoulder into its upper end stop (2.1 rad) through a taut tendon, m2 slack
IN_STOP_POSE = ((2.1, -0.6), (6.7, -5.0, 0.7, 0.7))


def headless_run(plant, substeps, seconds, jit=None, pose=FREE_POSE):
    """Wall time [s] for ``seconds`` of simulated time, PD-held motors at ``pose``."""
    q0, theta_d = pose
    sim = Simulation(plant, DT, substeps, initial_state(q0, theta_d), jit=jit)
    kp, kd = 20.0, 1.0
    steps = int(round(seconds / DT))
    start = time.perf_counter()
    x = sim.x
    for _ in range(steps):
        u = (kp * (theta_d[0] - x[4]) - kd * x[8], kp * (theta_d[1] - x[5]) - kd * x[9],
             kp * (theta_d[2] - x[6]) - kd * x[10], kp * (theta_d[3] - x[7]) - kd * x[11],
             0.0, 0.0)
        x = sim.step(u)
    elapsed = time.perf_counter() - start
    assert all(math.isfinite(v) for v in x)
    return elapsed


def one_joint_rk4_step_us(n=100_000):
    """Cost [us] of one RK4 step of the paper's single joint (6 states), plain floats."""
    a, b, c, rs, rj = 4.804e4, 157.4, 2.571, 0.02, 0.04
    m_link, mgl, d, j, dm = 0.03227, 0.303 * 9.81 * 0.3, 0.04, 0.0626, 0.02
    sin = math.sin

    def f(q, w, t1, t2, v1, v2):
        dl = rs * t1 - rj * q
        f1 = (a * dl + b) * dl + c if dl >= 0.0 else max(c + b * dl, 0.0)
        dl = rs * t2 + rj * q
        f2 = (a * dl + b) * dl + c if dl >= 0.0 else max(c + b * dl, 0.0)
        return w, (rj * (f1 - f2) - d * w - mgl * sin(q)) / m_link, v1, v2, \
            (-dm * v1 - rs * f1) / j, (-dm * v2 - rs * f2) / j

    def step(x, h):
        k1 = f(*x)
        k2 = f(*[xi + 0.5 * h * ki for xi, ki in zip(x, k1)])
        k3 = f(*[xi + 0.5 * h * ki for xi, ki in zip(x, k2)])
        k4 = f(*[xi + h * ki for xi, ki in zip(x, k3)])
        return [xi + h / 6.0 * (p + 2.0 * q + 2.0 * r + s)
                for xi, p, q, r, s in zip(x, k1, k2, k3, k4)]

    x = [0.1, 0.0, 0.7, 0.7, 0.0, 0.0]
    start = time.perf_counter()
    for _ in range(n):
        x = step(x, DT)
    return (time.perf_counter() - start) / n * 1e6


def headless_rtf(seconds=10.0, repeat=3, substeps=1, contact=None, jit=None, pose=FREE_POSE):
    """{'us_per_step', 'rtf', 'jit'} of the best of ``repeat`` runs (one case)."""
    plant = ArmPlant(ArmParams(), contact or ContactParams())
    headless_run(plant, substeps, 0.05, jit, pose)        # warm-up (and any JIT compile)
    wall = min(headless_run(plant, substeps, seconds, jit, pose) for _ in range(repeat))
    steps = seconds / DT
    return {'us_per_step': wall / steps * 1e6, 'rtf': seconds / wall,
            'jit': bool(jit_kernel()) if jit is None or jit else False}


def jit_startup_s():
    """Seconds to import numba and compile (or load from its cache) the stepper."""
    start = time.perf_counter()
    kernel = jit_kernel()
    return time.perf_counter() - start if kernel is not None else None


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0, help='simulated time per case [s]')
    parser.add_argument('--repeat', type=int, default=3, help='runs per case (best is kept)')
    parser.add_argument('--jit', choices=('both', 'on', 'off'), default='both',
                        help='stepper: plain Python (off), numba (on) or both')
    args = parser.parse_args()
    floor = ContactParams(enabled=True, height=-0.40)
    cases = [('free motion', ContactParams(), 1, FREE_POSE),
             ('free motion', ContactParams(), 2, FREE_POSE),
             ('free motion', ContactParams(), 4, FREE_POSE),
             ('contact on (tip resting)', floor, 1, FREE_POSE),
             ('contact on (tip resting)', floor, 4, FREE_POSE),
             ('shoulder in its end stop', ContactParams(), 1, IN_STOP_POSE)]
    print(f'yardstick: one-joint plain-Python RK4 step = {one_joint_rk4_step_us():.1f} us')
    modes = {'both': [False, True], 'on': [True], 'off': [False]}[args.jit]
    if True in modes:
        startup = jit_startup_s()
        if startup is None:
            print('numba is not installed: plain Python only')
            modes = [False]
        else:
            print(f'numba: import + compile/load of the stepper {startup:.2f} s')
    print(f'{args.seconds:g} s simulated at {DT * 1e3:g} ms steps, best of {args.repeat}:')
    for jit in modes:
        for name, contact, substeps, pose in cases:
            r = headless_rtf(args.seconds, args.repeat, substeps, contact, jit, pose)
            print(f'  {"numba " if jit else "python"} {name:26s} substeps {substeps}: '
                  f'{r["us_per_step"]:6.1f} us/step, real-time factor {r["rtf"]:6.1f}')


if __name__ == '__main__':
    main()

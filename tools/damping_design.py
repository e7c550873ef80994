#!/usr/bin/env python3
"""The linear analysis behind the decoupler's damping_limit (docs/control.md).

    python tools/damping_design.py          # the table: best damping per omega_l / omega_m

One joint, linearised, motors on a position loop of bandwidth omega_m
(damping ratio zeta_m = 0.9) with a delay tau: the link

    M e'' + D e' + K e = -D_inj s G_m(s) e^(-s tau) e,
    G_m = omega_m^2 / (s^2 + 2 zeta_m omega_m s + omega_m^2)

For each ratio r = omega_l / omega_m (omega_l = sqrt(K / M)) it scans the
damping ratio the injection aims for and prints the one that damps the
slowest closed-loop pole best, with that pole's damping ratio. The delay is
a second-order Pade approximation. decoupler.damping_limit(r) = 0.8 - 1.1 r
(never below 0.1) follows the 'aim' column.
"""

import argparse

import numpy as np


def closed_loop_poles(r, zeta_aim, zeta_m=0.9, tau_omega_m=0.3):
    """Poles (in units of omega_m) of the linearised loop for omega_l / omega_m = r."""
    m, k = 1.0, r * r                       # time in 1/omega_m, M = 1
    d_inj = 2.0 * zeta_aim * np.sqrt(k * m)
    link = np.poly1d([m, 0.0, k])
    motor_n, motor_d = np.poly1d([1.0]), np.poly1d([1.0, 2.0 * zeta_m, 1.0])
    t = tau_omega_m
    delay_n, delay_d = np.poly1d([t * t / 12, -t / 2, 1.0]), np.poly1d([t * t / 12, t / 2, 1.0])
    char = link * motor_d * delay_d + np.poly1d([d_inj, 0.0]) * motor_n * delay_n
    return char.r


def slowest_damping(poles):
    return min(-p.real / abs(p) for p in poles if abs(p) > 1e-12)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--delay', type=float, default=0.3,
                        help='loop delay times omega_m (default 0.3: 3 ms at 100 rad/s)')
    args = parser.parse_args(argv)
    print(f'delay * omega_m = {args.delay}')
    print(f'{"omega_l/omega_m":>16} {"aim":>6} {"slowest pole zeta":>18} {"limit used":>11}')
    for r in (0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5):
        scan = [(z, slowest_damping(closed_loop_poles(r, z, tau_omega_m=args.delay)))
                for z in np.linspace(0.0, 1.5, 301)]
        aim, best = max(scan, key=lambda s: s[1])
        print(f'{r:16.2f} {aim:6.2f} {best:18.2f} {max(0.8 - 1.1 * r, 0.1):11.2f}')


if __name__ == '__main__':
    main()

"""impact_load (paper section IV.B, fig. 12): a weight released onto the upper-arm tip.

The shoulder is held at 80 deg at K_d in {2, 4, 6} N m/rad (the paper's
200, 400, 600 N cm/rad; 8 is added, inside our feasible range), the forearm
hanging vertical (elbow at -80 deg, K 5 N m/rad); at t = 0 a point mass of
0.3, 0.5 or 0.7 kg lands on the upper-arm tip (joint_sim's payload: inertia
and gravity, the controllers are not told). The static load torque is
m g L sin 80 deg (the paper quotes 295.5 N cm per kg).

Metrics (shoulder): max_deflection [rad] from 80 deg, settling_time [s]
back within 0.01 rad, overshoot (the rebound above 80 deg as a fraction of
the deflection), stiffness_used (the decoupler's K at the release; the
paper's K_d below the feasible interval is raised) and achieved_stiffness
(the arm's K at the release).
"""

import math

import numpy as np

from vsa_arm_control.model import GRAVITY, ArmParams
from vsa_arm_sim import experiments as ex

from .definition import Command, Run

NAME = 'impact_load'
FIGURE = 'fig. 12'
TITLE = 'Shoulder position after an impact load at the upper-arm tip'
PAPER = (
    'The shoulder is set to 80 deg at 200, 400 and 600 N cm/rad (2, 4, 6 N m/rad); '
    '0.3, 0.5 and 0.7 kg are released at the tip (impact loads 88.65, 147.75, '
    '206.85 N cm).',
    'Under the same load the stiffer joint has the shorter settling time and the '
    'smaller deflection and oscillation; the flexible joint absorbs impact energy '
    'inversely proportional to its stiffness.',
)
ANGLE = math.radians(80.0)
STIFFNESS = (2.0, 4.0, 6.0, 8.0)
MASSES = (0.3, 0.5, 0.7)
ELBOW_STIFFNESS = 5.0
SETTLE_TOLERANCE = 0.01   # rad
# Metrics vsa_arm scenario prints per run.
HEADLINE = (
    'max_deflection', 'settling_time', 'stiffness_used')
CSV_RATE = 200.0          # Hz


def load_torque(mass, params=ArmParams()):
    """Static torque [N m] of ``mass`` [kg] at the upper-arm tip at 80 deg."""
    return mass * GRAVITY * params.upper_arm.length * math.sin(ANGLE)


def runs(quick=False, stiffness=STIFFNESS, masses=MASSES, duration=3.0, settle=4.5):
    """One run per (K_d, mass); quick: K 6 with 0.5 kg for 2 s."""
    if quick:
        stiffness, masses, duration = (6.0,), (0.5,), 2.0
    out = []
    for k in stiffness:
        for m in masses:
            out.append(Run(
                label=f'K={k:g} m={m:g}',
                inputs={'stiffness': k, 'mass': m, 'start_angle': ANGLE,
                        'load_torque': load_torque(m)},
                start=(ANGLE, -ANGLE), stiffness=(k, ELBOW_STIFFNESS),
                duration=duration, settle=settle,
                commands=(Command(0.0, payload=(m, 0.0)),)))
    return out


def metrics(run, trace):
    q = trace.q[:, 0]
    dev = q - run.start[0]
    sag = ex.max_deflection(q, run.start[0])
    rebound = max(float(np.max(dev)), 0.0)
    return {
        'max_deflection': sag,
        'settling_time': ex.settling_time(trace.t, q, run.start[0], SETTLE_TOLERANCE),
        'overshoot': rebound / sag if sag > 0 else 0.0,
        'stiffness_used': float(trace.stiffness_used[0, 0]),
        'stiffness_used_max': float(np.max(trace.stiffness_used[:, 0])),
        'achieved_stiffness': float(trace.stiffness[0, 0]),
        'final_error': float(np.mean(dev[trace.t >= trace.t[-1] - 0.2])),
    }


def summary(results):
    """Deflection per stiffness used, for each mass (the trend the paper reports)."""
    out = {}
    for r in results:
        out.setdefault(f'{r.run.inputs["mass"]:g} kg', []).append(
            [r.metrics['stiffness_used'], r.metrics['max_deflection']])
    return {'deflection_by_stiffness_used': out}

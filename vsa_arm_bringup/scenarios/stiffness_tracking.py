"""stiffness_tracking (paper section III.B.2, fig. 7): stiffness held during motion and load.

K_d in {1, 4, 7, 10} N m/rad on the shoulder while q_d is a sine of 0.5 rad
(period 4 s, two periods, streamed at 500 Hz) and, from t = 0, an external
load torque of -0.5 N m acts on the shoulder (joint_sim's external_torque:
the controllers are not told; the decoupler's load integral learns it and
raises K where the load makes K_d infeasible). Elbow at 0, 5 N m/rad.

Metrics (shoulder): achieved_stiffness (mean actual K over the last period)
and its relative error to K_d, stiffness_ripple (standard deviation of K
over the last period), stiffness_used (the largest K the decoupler used),
rms_error and max_error of the position [rad] over the whole run.
"""

import numpy as np

from vsa_arm_sim import experiments as ex

from .definition import Command, Run, sine_setpoint, stream

NAME = 'stiffness_tracking'
FIGURE = 'fig. 7'
TITLE = 'Joint position and real-time stiffness under a load torque'
PAPER = (
    'Simulation: expected stiffness 100, 400, 700, 1000 N cm/rad (1, 4, 7, 10 N m/rad), '
    'a sinusoidal q_d, and an additional load applied to the system.',
    'Overshoot and an obvious initial oscillation while the springs adjust under the '
    'external moment; the error then decreases and the stiffness becomes stable. The '
    'larger the expected stiffness, the smaller the stiffness adjustment and the '
    'position amplitude, and the faster the system is stable.',
)
STIFFNESS = (1.0, 4.0, 7.0, 10.0)
AMPLITUDE = 0.5          # rad
PERIOD = 4.0             # s
LOAD = -0.5              # N m on the shoulder
ELBOW_STIFFNESS = 5.0
# Metrics vsa_arm scenario prints per run.
HEADLINE = (
    'achieved_stiffness', 'stiffness_error', 'rms_error', 'stiffness_used')
CSV_RATE = 100.0


def runs(quick=False, stiffness=STIFFNESS, load=LOAD, periods=2.0):
    """One run per K_d; quick: K 7 for one period."""
    if quick:
        stiffness, periods = (7.0,), 1.0
    duration = periods * PERIOD
    out = []
    for k in stiffness:
        commands = (Command(0.0, external_torque=(load, 0.0)),) + \
            stream(0.0, duration, sine_setpoint(0, AMPLITUDE, PERIOD))
        out.append(Run(label=f'K={k:g}',
                       inputs={'stiffness': k, 'waveform': 'sine', 'amplitude': AMPLITUDE,
                               'period': PERIOD, 'load_torque': load},
                       start=(0.0, 0.0), stiffness=(k, ELBOW_STIFFNESS), duration=duration,
                       commands=commands))
    return out


def metrics(run, trace):
    error = run.setpoints(trace.t)[:, 0] - trace.q[:, 0]
    last = trace.t >= trace.t[-1] - PERIOD
    k = trace.stiffness[last, 0]
    k_d = run.inputs['stiffness']
    achieved = float(np.mean(k))
    return {
        'achieved_stiffness': achieved,
        'stiffness_error': (achieved - k_d) / k_d,
        'stiffness_ripple': float(np.std(k)),
        'stiffness_used': float(np.max(trace.stiffness_used[:, 0])),
        'rms_error': ex.rms(error),
        'max_error': ex.max_error(error),
    }

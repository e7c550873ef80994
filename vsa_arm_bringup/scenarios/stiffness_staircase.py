"""stiffness_staircase (paper section IV.A, fig. 9): stiffness ramp and staircase.

The arm hangs at q = 0 (both joints; elbow at 5 N m/rad). Part 1 (``ramp``):
K_d goes from the model's minimum (0.504 N m/rad, theta1 + theta2 = 0: the
paper's "0") slowly up to 8 N m/rad in 8 s, stays 4 s, comes back down in
8 s and stays 4 s (streamed at 50 Hz). Part 2 (``stages``): K_d steps
through 1, 2, ..., 8 N m/rad (the paper's 100-800 N cm/rad in 8 stages),
5 s each. Below the feasible minimum (1.75 N m/rad hanging: both tendons
keep min_tension) the decoupler raises K_d. Both shoulder spring tensions
are recorded, as the rig's left and right tension sensors.

JSON runs: the ramp, then one object per stage (``stiffness`` = its K_d).
Metrics: achieved_stiffness (mean actual K over the last 2 s of a stage; the
ramp: its largest), stiffness_used (the decoupler's K there; the ramp: its
smallest, the feasible minimum), tension_m1 / tension_m2 [N] (means over
the same window), rise_time [s] (10-90 % of a stage's change of the actual
K) and response_time [s] (until the actual K stays within 2 % of its value
at the stage's end).
"""

import numpy as np

from vsa_arm_control.model import ArmParams
from vsa_arm_sim import experiments as ex

from .definition import Command, Run, stream

NAME = 'stiffness_staircase'
FIGURE = 'fig. 9'
TITLE = 'Stiffness ramp and staircase with the spring tensions'
PAPER = (
    'Rig: the stiffness is raised slowly from 0 to 800 N cm/rad and lowered back to 0, '
    'then changed every 5 s from 0 to 800 N cm/rad in 8 stages, comparing the input '
    'with the left and right tension sensors.',
    'The system responds quickly to a change of expected stiffness: the spring tension '
    'changes immediately and the actual stiffness rises accordingly.',
)
K_TOP = 8.0                  # N m/rad
RAMP, HOLD = 8.0, 4.0        # s
STAGE = 5.0                  # s per stage
STAGES = tuple(float(k) for k in range(1, 9))
ELBOW_STIFFNESS = 5.0
WINDOW = 2.0                 # s at the end of a stage for its means
RAMP_RATE = 50.0             # Hz
# Metrics vsa_arm scenario prints per run.
HEADLINE = (
    'achieved_stiffness', 'stiffness_used', 'tension_m1', 'tension_m2', 'rise_time')
CSV_RATE = 50.0


def k_min():
    """The model's least stiffness (theta1 + theta2 = 0) [N m/rad]."""
    return ArmParams().stiffness_min


def _ramp_commands(ramp, hold):
    lo = k_min()

    def up(t):
        return {'stiffness': (lo + (K_TOP - lo) * t / ramp, ELBOW_STIFFNESS)}

    def down(t):
        return {'stiffness': (K_TOP - (K_TOP - lo) * t / ramp, ELBOW_STIFFNESS)}
    return (stream(0.0, ramp, up, RAMP_RATE)
            + (Command(ramp, stiffness=(K_TOP, ELBOW_STIFFNESS)),)
            + stream(ramp + hold, 2 * ramp + hold, down, RAMP_RATE)
            + (Command(2 * ramp + hold, stiffness=(lo, ELBOW_STIFFNESS)),))


def runs(quick=False, stages=STAGES, stage=STAGE, ramp=RAMP, hold=HOLD):
    """The ramp and the staircase; quick: a 2 s ramp and stages 2, 6 of 2.5 s."""
    if quick:
        stages, stage, ramp, hold = (2.0, 6.0), 2.5, 2.0, 1.0
    lo = k_min()
    return [
        Run(label='ramp', inputs={'waveform': 'ramp', 'stiffness': K_TOP,
                                  'stiffness_from': lo, 'ramp_time': ramp},
            start=(0.0, 0.0), stiffness=(lo, ELBOW_STIFFNESS),
            duration=2 * (ramp + hold), commands=_ramp_commands(ramp, hold)),
        Run(label='stages', inputs={'waveform': 'stages', 'stiffness': list(stages),
                                    'stage_time': stage},
            start=(0.0, 0.0), stiffness=(lo, ELBOW_STIFFNESS), duration=len(stages) * stage,
            commands=tuple(Command(i * stage, stiffness=(k, ELBOW_STIFFNESS))
                           for i, k in enumerate(stages))),
    ]


def _stage(trace, t0, t1, k_before):
    window = min(WINDOW, (t1 - t0) / 2)
    m = trace.window(t1 - window, t1)
    k = trace.stiffness[:, 0]
    final = float(np.mean(k[m]))
    s = trace.window(t0, t1)
    return {
        'achieved_stiffness': final,
        'stiffness_used': float(np.mean(trace.stiffness_used[m, 0])),
        'tension_m1': float(np.mean(trace.tension[m, 0])),
        'tension_m2': float(np.mean(trace.tension[m, 1])),
        'rise_time': ex.rise_time(trace.t[s] - t0, k[s], k_before, final)
        if abs(final - k_before) > 1e-3 else 0.0,
        'response_time': ex.settling_time(trace.t[s] - t0, k[s], final, 0.02 * final),
    }


def metrics(run, trace):
    if run.inputs['waveform'] == 'ramp':
        return {'achieved_stiffness': float(np.max(trace.stiffness[:, 0])),
                'stiffness_used': float(np.min(trace.stiffness_used[:, 0])),
                'tension_m1_max': float(np.max(trace.tension[:, 0])),
                'tension_m2_max': float(np.max(trace.tension[:, 1])),
                'stiffness_lag_rms': ex.rms(trace.stiffness[:, 0] - trace.stiffness_used[:, 0])}
    stage = run.inputs['stage_time']
    out, before = [], float(trace.stiffness[0, 0])
    for i, k in enumerate(run.inputs['stiffness']):
        m = _stage(trace, i * stage, (i + 1) * stage, before)
        before = m['achieved_stiffness']
        out.append({'stage': i + 1, 'stiffness': k, **m})
    return {'stages': out}


def json_runs(results):
    """The JSON's run objects: the ramp, then one per stage."""
    out = []
    for r in results:
        if r.run.inputs['waveform'] == 'ramp':
            out.append({'label': r.run.label, **r.run.inputs, **r.metrics})
        else:
            for s in r.metrics['stages']:
                out.append({'label': f'stage {s["stage"]}', 'waveform': 'stage',
                            'stage_time': r.run.inputs['stage_time'], **s})
    return out

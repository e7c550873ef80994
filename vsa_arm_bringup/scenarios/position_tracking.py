"""position_tracking (paper section III.B.1, fig. 6): square and sine tracking.

The shoulder follows a square wave and a sine of amplitude 1 rad (period
5 s, two periods, starting at t = 0 from the hanging arm) at K_d in
{1, 4, 7, 10} N m/rad (the paper's 100-1000 N cm/rad); the elbow holds 0
at 5 N m/rad. The square wave goes to +1 rad at t = 0 and switches between
+-1 rad every 2.5 s (plain setpoints: the decoupler's jerk-limited
reference shapes each step); the sine is streamed at 500 Hz with its rate.
With gravity, 1 rad needs K >= 4.9 N m/rad (both tendons taut with margin):
the decoupler raises lower K_d along the way (stiffness_used: the largest K
it used).

Metrics (shoulder, whole run, error = q_d - q): rms_error, max_error [rad];
square: overshoot (largest, as a fraction of each step) and settling_time
(the longest time to stay within 0.02 rad after a step); sine: lag [s]
(the delay of q behind q_d that fits best, up to half a period) and
rms_error_after_start (from a quarter period on, without the start-up).
"""

import numpy as np

from vsa_arm_sim import experiments as ex

from .definition import Command, Run, sine_setpoint, square_times, stream

NAME = 'position_tracking'
FIGURE = 'fig. 6'
TITLE = 'Square and sine tracking at four stiffnesses'
PAPER = (
    'Simulation (MATLAB/Simulink, ode23s): square and sine q_d of amplitude 1 rad at '
    '100, 400, 700 and 1000 N cm/rad (1, 4, 7, 10 N m/rad).',
    'At high stiffness the joint settles quickly and tracks accurately; at low '
    'stiffness the inertia gives overshoot and the position lags behind q_d, with a '
    'larger error.',
)
STIFFNESS = (1.0, 4.0, 7.0, 10.0)
WAVEFORMS = ('square', 'sine')
AMPLITUDE = 1.0          # rad
PERIOD = 5.0             # s
ELBOW_STIFFNESS = 5.0
SETTLE_TOLERANCE = 0.02  # rad
# Metrics vsa_arm scenario prints per run.
HEADLINE = (
    'rms_error', 'max_error', 'overshoot', 'settling_time', 'lag', 'stiffness_used')
CSV_RATE = 100.0


def _square_commands(period, duration):
    out = []
    for i, t in enumerate(square_times(period, duration)):
        out.append(Command(t, setpoint=(AMPLITUDE if i % 2 == 0 else -AMPLITUDE, 0.0)))
    return tuple(out)


def runs(quick=False, stiffness=STIFFNESS, waveforms=WAVEFORMS, periods=2.0):
    """One run per (waveform, K_d); quick: K 7, both waveforms, one period."""
    if quick:
        stiffness, periods = (7.0,), 1.0
    duration = periods * PERIOD
    out = []
    for wave in waveforms:
        for k in stiffness:
            if wave == 'square':
                commands = _square_commands(PERIOD, duration)
            else:
                commands = stream(0.0, duration, sine_setpoint(0, AMPLITUDE, PERIOD))
            out.append(Run(label=f'{wave} K={k:g}',
                           inputs={'waveform': wave, 'stiffness': k, 'amplitude': AMPLITUDE,
                                   'period': PERIOD},
                           start=(0.0, 0.0), stiffness=(k, ELBOW_STIFFNESS),
                           duration=duration, commands=commands))
    return out


def step_metrics(run, trace):
    """(largest overshoot fraction, longest settling time [s]) over the square's steps."""
    q = trace.q[:, 0]
    times = [c.t for c in run.commands] + [trace.t[-1] + 1e-3]
    previous = run.start[0]
    worst_over, worst_settle = 0.0, 0.0
    for c, t_next in zip(run.commands, times[1:]):
        target = c.setpoint[0]
        m = (trace.t >= c.t) & (trace.t < t_next)
        tt = trace.t[m] - c.t
        worst_over = max(worst_over, ex.overshoot(tt, q[m], previous, target))
        worst_settle = max(worst_settle, ex.settling_time(tt, q[m], target, SETTLE_TOLERANCE))
        previous = target
    return worst_over, worst_settle


def metrics(run, trace):
    error = run.setpoints(trace.t)[:, 0] - trace.q[:, 0]
    out = {'rms_error': ex.rms(error), 'max_error': ex.max_error(error),
           'stiffness_used': float(np.max(trace.stiffness_used[:, 0]))}
    if run.inputs['waveform'] == 'square':
        out['overshoot'], out['settling_time'] = step_metrics(run, trace)
    else:
        every = slice(None, None, 5)           # 5 ms grid: enough for a lag
        wanted = run.setpoints(trace.t)[every, 0]
        out['lag'] = ex.lag_time(trace.t[every], wanted, trace.q[every, 0], PERIOD / 2)
        after = trace.t >= PERIOD / 4
        out['rms_error_after_start'] = ex.rms(error[after])
    return out


def summary(results):
    return {f'{w} rms_error by stiffness': {
        f'{r.run.inputs["stiffness"]:g}': r.metrics['rms_error'] for r in results
        if r.run.inputs['waveform'] == w} for w in WAVEFORMS}

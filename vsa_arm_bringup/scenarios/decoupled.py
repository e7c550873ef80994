"""decoupled (paper section III.B.3, fig. 8): position and stiffness commanded together.

The shoulder's q_d is a sine (0.5 rad, period 4 s, streamed at 500 Hz) or
steps (0 -> 0.5 rad at 1 s, back to 0 at 5 s); at the same time K_d is a
square wave 4 +- 3 N m/rad (7 first, switching every 1 s) or a sine
4 + 3 sin(2 pi t / 4 s) (streamed at 50 Hz): all four pairs, 8 s each.
Elbow at 0, 5 N m/rad. Where K_d = 1 is infeasible under gravity (away
from hanging) the decoupler raises it.

Metrics (shoulder): rms_error, max_error of the position [rad];
stiffness_rms_error (actual K against K_d) and stiffness_rms_error_used
(actual K against the K the decoupler used: how well the motors follow),
achieved_stiffness (mean actual K), stiffness_used / stiffness_used_min
(the largest / smallest K the decoupler used) [N m/rad].
"""

import math

import numpy as np

from vsa_arm_sim import experiments as ex

from .definition import Command, Run, sine_setpoint, square_times, stream

NAME = 'decoupled'
FIGURE = 'fig. 8'
TITLE = 'Position and stiffness commanded together'
PAPER = (
    'Simulation: q_d a sine and a step; K_d a random (square wave 400 +- 300 N cm/rad, '
    'i.e. 4 +- 3 N m/rad) and a sine signal.',
    'The real-time stiffness keeps changing (within 3 s) and fluctuates, but follows '
    'the trend of the expected value; the position shows a few lags and overshoots '
    'that are corrected in time.',
)
AMPLITUDE = 0.5            # rad, q_d sine and step
PERIOD = 4.0               # s, q_d sine
K_MEAN, K_SWING = 4.0, 3.0  # N m/rad
K_SQUARE_PERIOD = 2.0      # s
K_SINE_PERIOD = 4.0        # s
K_STREAM_RATE = 50.0       # Hz
DURATION = 8.0
ELBOW_STIFFNESS = 5.0
# Metrics vsa_arm scenario prints per run.
HEADLINE = (
    'rms_error', 'stiffness_rms_error', 'achieved_stiffness', 'stiffness_used')
CSV_RATE = 100.0


def _position(wave, duration):
    if wave == 'sine':
        return stream(0.0, duration, sine_setpoint(0, AMPLITUDE, PERIOD))
    steps = [(1.0, AMPLITUDE), (5.0, 0.0)]
    return tuple(Command(t, setpoint=(q, 0.0)) for t, q in steps if t < duration)


def _stiffness(wave, duration):
    if wave == 'square':
        return tuple(Command(t, stiffness=(K_MEAN + (K_SWING if i % 2 == 0 else -K_SWING),
                                           ELBOW_STIFFNESS))
                     for i, t in enumerate(square_times(K_SQUARE_PERIOD, duration)))
    w = 2.0 * math.pi / K_SINE_PERIOD
    return stream(0.0, duration,
                  lambda t: {'stiffness': (K_MEAN + K_SWING * math.sin(w * t), ELBOW_STIFFNESS)},
                  rate=K_STREAM_RATE)


def runs(quick=False, waveforms=('sine', 'step'), stiffness_waveforms=('square', 'sine'),
         duration=DURATION):
    """One run per (q_d waveform, K_d waveform); quick: sine q_d with square K_d, 4 s."""
    if quick:
        waveforms, stiffness_waveforms, duration = ('sine',), ('square',), 4.0
    out = []
    for kwave in stiffness_waveforms:
        for wave in waveforms:
            k0 = K_MEAN if kwave == 'sine' else K_MEAN + K_SWING
            out.append(Run(
                label=f'q_d {wave}, K_d {kwave}',
                inputs={'waveform': wave, 'stiffness_waveform': kwave,
                        'stiffness': K_MEAN, 'stiffness_swing': K_SWING,
                        'amplitude': AMPLITUDE},
                start=(0.0, 0.0), stiffness=(k0, ELBOW_STIFFNESS), duration=duration,
                commands=_position(wave, duration) + _stiffness(kwave, duration)))
    return out


def metrics(run, trace):
    error = run.setpoints(trace.t)[:, 0] - trace.q[:, 0]
    k = trace.stiffness[:, 0]
    k_d = run.stiffness_requested(trace.t)[:, 0]
    return {
        'rms_error': ex.rms(error),
        'max_error': ex.max_error(error),
        'stiffness_rms_error': ex.rms(k - k_d),
        'stiffness_rms_error_used': ex.rms(k - trace.stiffness_used[:, 0]),
        'achieved_stiffness': float(np.mean(k)),
        'stiffness_used': float(np.max(trace.stiffness_used[:, 0])),
        'stiffness_used_min': float(np.min(trace.stiffness_used[:, 0])),
    }

"""position_accuracy (paper section IV.A, fig. 10): position steps at several stiffnesses.

From the hanging arm, settled at K_d, the shoulder's q_d steps to 0.8 rad at
t = 0 and is held for 3.5 s; K_d in {1, 2, 3, 4, 5, 6, 8, 10} N m/rad;
elbow at 0, 5 N m/rad. Two controllers:

* ``suite``: the decoupler's defaults (gravity feed-forward from the 2-link
  model, the load integral, K raised into the feasible interval);
* ``no_load_model``: gravity feed-forward and load integral off, i.e. bare
  equilibrium-point control (eq. 13 with T = 0): the springs alone hold the
  weight, so the joint settles where K (q_d - q) = G(q), the error the
  paper's rig shows at low stiffness, here without friction or model error.

Metrics (shoulder): steady_error [rad] and relative_error (|q_d - q| /
|q_d|, mean over the last 0.5 s), overshoot, settling_time [s] (within 2 %
of the step), max_error after the reference arrives, stiffness_used (the
decoupler's K at the end).
"""

import numpy as np

from vsa_arm_sim import experiments as ex

from .definition import PAPER_DECOUPLER, Command, Run

NAME = 'position_accuracy'
FIGURE = 'fig. 10'
TITLE = 'Position accuracy of a step at several stiffnesses'
PAPER = (
    'Rig: the joint stiffness is raised to its target in the natural state, then a '
    'desired position is given and the encoder angle compared with it.',
    'The error is large at low stiffness (<= 300 N cm/rad, 3 N m/rad); at medium and '
    'high stiffness (>= 300 N cm/rad) the accuracy is better and the error stays '
    'within 10 % as a whole.',
)
STIFFNESS = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0)
TARGET = 0.8            # rad
HOLD = 3.5              # s
STEADY = 0.5            # s at the end for the steady error
ELBOW_STIFFNESS = 5.0
CONTROLLERS = {
    'suite': {},
    'no_load_model': {'gravity_compensation': False, 'load_integral_time': 0.0},
}
# Metrics vsa_arm scenario prints per run.
HEADLINE = (
    'relative_error', 'steady_error', 'settling_time', 'stiffness_used')
CSV_RATE = 100.0


def runs(quick=False, stiffness=STIFFNESS, controllers=tuple(CONTROLLERS)):
    """One run per (controller, K_d); quick: K 3 and 8 with the suite's controller."""
    if quick:
        stiffness, controllers = (3.0, 8.0), ('suite',)
    return [Run(label=f'{c} K={k:g}',
                inputs={'controller': c, 'stiffness': k, 'target': TARGET},
                start=(0.0, 0.0), stiffness=(k, ELBOW_STIFFNESS), duration=HOLD,
                commands=(Command(0.0, setpoint=(TARGET, 0.0)),),
                decoupler={**PAPER_DECOUPLER, **CONTROLLERS[c]})
            for c in controllers for k in stiffness]


def metrics(run, trace):
    q = trace.q[:, 0]
    steady = trace.t >= trace.t[-1] - STEADY
    error = TARGET - q
    arrived = np.nonzero(np.abs(trace.q_ref[:, 0] - TARGET) < 1e-6)[0]
    after = trace.t >= (trace.t[arrived[0]] if len(arrived) else trace.t[-1])
    steady_error = float(np.mean(error[steady]))
    return {
        'steady_error': steady_error,
        'relative_error': abs(steady_error) / abs(TARGET),
        'overshoot': ex.overshoot(trace.t, q, run.start[0], TARGET),
        'settling_time': ex.settling_time(trace.t, q, TARGET, 0.02 * abs(TARGET)),
        'max_error': ex.max_error(error[after]),
        'stiffness_used': float(trace.stiffness_used[-1, 0]),
    }


def summary(results):
    return {c: {f'{r.run.inputs["stiffness"]:g}': r.metrics['relative_error']
                for r in results if r.run.inputs['controller'] == c}
            for c in dict.fromkeys(r.run.inputs['controller'] for r in results)}

"""Does the collision reflex fire where it must not? (pure: headless arm, no rclpy)

    python -m vsa_arm_bringup.reflex_check     # both tables, about 70 s

Replays, with the decoupler's collision reflex on (the default config,
reaction ``soften``, also for the scenarios, which run detection only):

* the paper's tracking scenarios (vsa_arm_bringup.scenarios: position_tracking,
  stiffness_tracking, decoupled, stiffness_staircase, position_accuracy),
  every run as ``vsa_arm scenario`` replays it headless;
* the control targets (tools/control_targets.py): shoulder steps at K 4, 6, 10,
  the 1 rad sine at K 4, 7, 10, 0.5 kg released at 80 deg at K 4, 8, and the
  +-8 N m / 50 ms and +-20 N m / 1 s pushes at K 0.6, 4, 10. A push IS an
  external torque: it may be detected; what counts there is that the arm is
  back at rest at its setpoint afterwards (the reflex re-arms by itself).

Each row: the collision events (joint, time [s]) and the largest |external
torque estimate| per joint [N m], plus for the control targets the metric the
target judges with the reflex on.
"""

from dataclasses import dataclass, field, replace
import math

import numpy as np

from vsa_arm_control.collision import CollisionConfig
from vsa_arm_control.decoupler import DecouplerConfig
from vsa_arm_sim import experiments as ex
from vsa_arm_sim.headless import HeadlessArm

from . import scenarios
from .scenarios.headless import run_headless

TRACKING_SCENARIOS = ('position_tracking', 'stiffness_tracking', 'decoupled',
                      'stiffness_staircase', 'position_accuracy')
STEP_K = (4.0, 6.0, 10.0)
SINE_K = (4.0, 7.0, 10.0)
LOAD_K = (4.0, 8.0)
PUSHES = ((8.0, 0.05), (-8.0, 0.05), (20.0, 1.0), (-20.0, 1.0))
PUSH_K = (0.6, 4.0, 10.0)
PUSH_POSE = (0.5, 0.0)
REST_TOL = 0.01          # rad: back at the setpoint after a push
REST_RATE = 0.01         # rad/s: ... and at rest (no limit cycle)


@dataclass
class Row:
    """One replay: what, the collision events, the peak |estimate| per joint, a metric."""

    what: str
    events: list = field(default_factory=list)     # [(joint, t [s])]
    peak: tuple = (0.0, 0.0)                       # N m
    metric: str = ''
    ok: bool = True                                # the metric's target met

    @property
    def alarms(self) -> int:
        return len(self.events)


class WatchedArm(HeadlessArm):
    """A HeadlessArm that keeps the largest |external torque estimate| per joint [N m]."""

    def __init__(self, **options):
        super().__init__(**options)
        self.peak = [0.0, 0.0]

    def step(self):
        super().step()
        est = self.decoupler.collision.external_torque
        self.peak = [max(p, abs(e)) if math.isfinite(e) else p for p, e in zip(self.peak, est)]

    @property
    def detections(self):
        """[(joint, t [s])] of the collision events so far."""
        return [(e.joint, round(e.time, 4)) for kind, e, *_ in self.decoupler.collision.events
                if kind == 'collision']


def _config(base, collision):
    """The run's decoupler config with the reflex as the suite runs it (the scenarios
    themselves run the paper's rig: detection only)."""
    return replace(base, collision=collision or CollisionConfig())


def scenario_rows(names=TRACKING_SCENARIOS, quick=False, collision: CollisionConfig = None):
    """Every run of the named scenarios with the reflex on: [Row]."""
    rows = []
    for name in names:
        module = scenarios.get(name)
        for run in module.runs(quick=quick):
            config = _config(DecouplerConfig.from_values(run.decoupler), collision)
            arm = WatchedArm(config=config, substeps=int(run.substeps), collision=True)
            run_headless(run, arm=arm)
            rows.append(Row(f'{name}: {run.label}', arm.detections, tuple(arm.peak)))
    return rows


def control_target_rows(collision: CollisionConfig = None, step_k=STEP_K, sine_k=SINE_K,
                        load_k=LOAD_K, push_k=PUSH_K):
    """The control targets' experiments with the reflex on: [Row] (metric, target met);
    the K_d lists choose which."""
    options = dict(arm_class=WatchedArm, collision=True,
                   config=DecouplerConfig(collision=collision or CollisionConfig()))
    rows = []

    def row(what, r, metric, ok):       # events and peak of the whole run, settle included
        rows.append(Row(what, r.arm.detections, tuple(r.arm.peak), metric, ok))

    for k in step_k:
        r = ex.step(0, (0.0, 0.0), 0.6, (k, 5.0), **options)
        over = ex.overshoot(r.t, r.q[:, 0], 0.0, 0.6)
        settle = ex.settling_time(r.t, r.q[:, 0], 0.6, 0.01)
        row(f'step 0.6 rad, K {k:g}', r, f'overshoot {100 * over:.2f} %, 0.01 rad in '
            f'{settle:.3f} s', over <= 0.05 and settle <= 1.0)
    for k in sine_k:
        r = ex.sine(0, 1.0, 4.0, (k, 5.0), **options)
        after = r.t >= 4.0
        err = ex.rms(r.q[after, 0] - np.sin(2 * math.pi * r.t[after] / 4.0))
        row(f'sine 1 rad 4 s, K {k:g}', r, f'RMS {err:.4f} rad', err <= 0.03)
    q80 = math.radians(80.0)
    for k in load_k:
        r = ex.load(0.5, (q80, 0.0), (k, 5.0), **options)
        settle = ex.settling_time(r.t, r.q[:, 0], q80, 0.01)
        row(f'0.5 kg at 80 deg, K {k:g}', r, f'within 0.01 rad in {settle:.3f} s',
            settle <= 2.0)
    for k in push_k:
        for torque, duration in PUSHES:
            r = ex.pulse(0, torque, duration, PUSH_POSE, (k, 5.0), seconds=5.0, **options)
            tail = r.t >= r.t[-1] - 1.0
            off = float(np.max(np.abs(r.q[tail] - np.array(PUSH_POSE))))
            rate = float(np.max(np.abs(r.dq[tail])))
            armed = not r.arm.decoupler.collision.collided
            row(f'push {torque:+g} N m for {duration:g} s, K {k:g}', r,
                f'last 1 s: |q - q_d| <= {off:.4f} rad, |q_dot| <= {rate:.4f} rad/s, '
                f'{"re-armed" if armed else "still collided"}',
                off <= REST_TOL and rate <= REST_RATE and armed)
    return rows


def table(rows) -> str:
    lines = ['| run | detections | peak estimate [N m] | metric |', '|---|---|---|---|']
    for r in rows:
        ev = ', '.join(f'{j} {t:.3f} s' for j, t in r.events) or '0'
        lines.append(f'| {r.what} | {ev} | {r.peak[0]:.3g}, '
                     f'{r.peak[1]:.3g} | {r.metric}{"" if r.ok else " (MISSED)"} |')
    return '\n'.join(lines)


def main():
    import time
    t0 = time.monotonic()
    rows = scenario_rows()
    print(table(rows), flush=True)
    targets = control_target_rows()
    print(table(targets))
    print(f'\n{sum(r.alarms for r in rows)} detections over {len(rows)} scenario runs; '
          f'{sum(r.alarms for r in targets)} over {len(targets)} control-target runs; '
          f'targets missed: {[r.what for r in targets if not r.ok]}; '
          f'{time.monotonic() - t0:.0f} s')


if __name__ == '__main__':
    main()

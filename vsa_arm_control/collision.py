"""Collision detection on the external-torque estimate and the reaction to it (pure, no rclpy).

Input: the external torque per joint [N m], e.g. the residual of
vsa_arm_control.estimation.MomentumObserver, sampled at times t [s].

Detection, per joint: |tau_ext| above ``threshold`` for at least ``debounce``
seconds without a break is a collision. One event is emitted per collision
(the joint, its torque, the time, the reaction); then the monitor is
*collided* and emits nothing until it re-arms:
* on request (``rearm()``), or
* by itself once every joint stayed below ``release_threshold`` (hysteresis:
  lower than the threshold) for ``release_time`` seconds; release_time 0
  means on request only (the usual choice with reaction ``halt``).

Reaction, from the event until the monitor re-arms (``reaction``, and
``apply`` to turn it into commands):
* ``none``: detection only, the commands pass unchanged;
* ``soften``: every joint drops to the softest feasible stiffness (the caller
  passes it, e.g. the lower end of the decoupler's feasible interval), the
  position commands stay;
* ``retract``: soften, and each joint pushed beyond its release threshold
  backs off ``retract_distance`` [rad] along the push (the sign of its
  external torque) from its measured position at the event, the others
  hold there: the arm leaves the obstacle instead of pressing on, softly;
* ``hold``: the position commands freeze at the measured position of the
  event (the arm stops pushing into the obstacle), stiffness unchanged;
* ``halt``: as ``hold``, and the caller refuses setpoints until a re-arm (the
  decoupler does; it does not quick-stop drives: the hardware bridge's
  ``~/halt`` does).

Times only move forward; a time earlier than the last one (a restarted
clock) restarts the debounce and release timers.

``CollisionReflex`` is what the decoupler runs (vsa_arm_control.decoupler):
the momentum observer on each new measured sample (q, q', tau_E) feeding
the monitor, and the reaction in the terms of the decoupler's law: the
stiffness to use per joint (soften; after a soften ends the stiffness comes
back at the stiffness rate limit, never in a jump), whether to freeze the
reference (hold, halt) or plan it back (retract), whether setpoints are refused (halt:
until re-armed on request; a halt never re-arms by itself).
"""

from collections import namedtuple
from dataclasses import dataclass, replace
import math

from .estimation import MomentumObserver
from .model import JOINTS

MAX_SAMPLE_GAP_S = 0.1     # s: a longer gap between samples restarts the observer
# s: the longest interval one observer step integrates over. The simulator stamps its states
# with the wall clock but advances a fixed step per state: when a starved machine delays a
# step, the stamps claim more time than the plant moved, and integrating the model torques
# over the claimed time would read as an external torque (K_O x torque x excess). Clipped,
# a delayed sample costs at most K_O x torque x (MAX_STEP_S - step).
MAX_STEP_S = 0.005

REACTIONS = ('none', 'soften', 'retract', 'hold', 'halt')
SOFTENING = ('soften', 'retract')
ARMED, COLLIDED = 'armed', 'collided'
# Durations compare with this slack [s], so that 1 ms samples meet a 5 ms debounce on
# the 5th sample despite rounding in t.
_TIME_SLACK = 1e-9

CollisionEvent = namedtuple('CollisionEvent', [
    'joint',      # name of the joint that detected it
    'index',      # its index in the joints
    'torque',     # its external torque estimate at detection [N m] (signed)
    'time',       # t of detection [s]
    'reaction',   # the reaction now in force (one of REACTIONS)
])

Reaction = namedtuple('Reaction', [
    'kind',           # one of REACTIONS ('none' also while armed)
    'hold_position',  # joint angles to hold (hold) or back off to (retract) [rad], else None
])

NO_REACTION = Reaction('none', None)


@dataclass(frozen=True)
class CollisionConfig:
    """Thresholds per joint (JOINTS order), timing and the reaction."""

    threshold: tuple = (2.5, 2.0)      # N m, |tau_ext| above this is a collision (docs/faults.md)
    release_threshold: tuple = None    # N m, "released" below this; None = half the threshold
    debounce: float = 0.004            # s the torque must stay above the threshold
    release_time: float = 0.5          # s below release_threshold to re-arm; 0 = on request only
    reaction: str = 'soften'           # one of REACTIONS
    observer_gain: float = 100.0       # 1/s, K_O of CollisionReflex's momentum observer
    retract_distance: float = 0.1      # rad, retract: how far each pushed joint backs off

    def release(self) -> tuple:
        """The release thresholds [N m] (the default: half of each threshold)."""
        if self.release_threshold is None:
            return tuple(0.5 * float(v) for v in self.threshold)
        return tuple(float(v) for v in self.release_threshold)

    def validation_errors(self, joints=JOINTS) -> list:
        """Problems as 'field: reason' strings (empty when fine)."""
        errors = []
        n = len(joints)
        for name, values in (('threshold', self.threshold),
                             ('release_threshold', self.release_threshold)):
            if values is None and name == 'release_threshold':
                continue
            values = list(values) if isinstance(values, (tuple, list)) else None
            if values is None or len(values) != n:
                errors.append(f'{name}: must be {n} torques [N m] ({", ".join(joints)})')
            elif not all(_real(v) and math.isfinite(v) and v > 0.0 for v in values):
                errors.append(f'{name}: must be finite and > 0 N m, got {values}')
        if not errors and not all(r <= t for r, t in zip(self.release(), self.threshold)):
            errors.append(f'release_threshold: must not exceed the threshold '
                          f'{list(self.threshold)} N m, got {list(self.release())}')
        for name in ('debounce', 'release_time'):
            v = getattr(self, name)
            if not (_real(v) and math.isfinite(v) and v >= 0.0):
                errors.append(f'{name}: must be a finite time >= 0 s, got {v!r}')
        if not (_real(self.retract_distance) and math.isfinite(self.retract_distance)
                and self.retract_distance > 0.0):
            errors.append(f'retract_distance: must be finite and > 0 rad, '
                          f'got {self.retract_distance!r}')
        if not (_real(self.observer_gain) and math.isfinite(self.observer_gain)
                and self.observer_gain > 0.0):
            errors.append(f'observer_gain: must be finite and > 0 1/s, got {self.observer_gain!r}')
        if self.reaction not in REACTIONS:
            errors.append(f'reaction: must be one of {", ".join(REACTIONS)}; '
                          f'got {self.reaction!r}')
        return errors


def _real(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


class CollisionMonitor:
    """Detection state machine (armed -> collided -> armed) and the reaction in force."""

    def __init__(self, config: CollisionConfig = CollisionConfig(), joints=JOINTS):
        problems = config.validation_errors(joints)
        if problems:
            raise ValueError('; '.join(problems))
        self.config = config
        self.joints = tuple(joints)
        self._threshold = tuple(float(v) for v in config.threshold)
        self._release = config.release()
        self.reset()

    def reset(self):
        """Armed, no reaction, timers cleared, no event."""
        self.state = ARMED
        self.event = None                          # the last event (kept after re-arming)
        self.reaction = NO_REACTION
        self._above_since = [None] * len(self.joints)
        self._below_since = None
        self._last_t = None

    def rearm(self):
        """Re-arm on request: the reaction ends and the next collision gives a new event."""
        self.state = ARMED
        self.reaction = NO_REACTION
        self._above_since = [None] * len(self.joints)
        self._below_since = None

    def update(self, t: float, external_torque, q=None):
        """One sample at time t [s]: torques [N m] per joint, measured q [rad] (for ``hold``).

        Returns the CollisionEvent when a collision is detected at this
        sample, else None. Raises ValueError for non-finite torques (a broken
        estimate must not look like "no collision").
        """
        tau = tuple(map(float, external_torque))
        if len(tau) != len(self.joints) or not all(map(math.isfinite, tau)):
            raise ValueError(f'external_torque: must be {len(self.joints)} finite torques [N m], '
                             f'got {list(external_torque)}')
        if self._last_t is not None and t < self._last_t:    # clock restarted
            self._above_since = [None] * len(self.joints)
            self._below_since = None
        self._last_t = t
        if self.state == ARMED:
            return self._detect(t, tau, q)
        self._watch_release(t, tau)
        return None

    def _detect(self, t, tau, q):
        config, above = self.config, self._above_since
        candidate, worst = None, 0.0
        for j, (v, limit) in enumerate(zip(tau, self._threshold)):
            if abs(v) <= limit:
                above[j] = None
                continue
            if above[j] is None:
                above[j] = t
            held = t - above[j] >= config.debounce - _TIME_SLACK
            if held and abs(v) / limit > worst:
                candidate, worst = j, abs(v) / limit
        if candidate is None:
            return None
        if config.reaction in ('hold', 'retract') and q is None:
            raise ValueError(f'q: the measured joint angles are needed for the '
                             f'{config.reaction} reaction')
        self.state = COLLIDED
        self._below_since = None
        hold = None
        if config.reaction == 'hold':
            hold = tuple(float(v) for v in q)
        elif config.reaction == 'retract':     # back off along the push, on the pushed joints
            hold = tuple(float(qj) + math.copysign(config.retract_distance, v)
                         if abs(v) > r else float(qj)
                         for qj, v, r in zip(q, tau, self._release))
        self.reaction = Reaction(config.reaction, hold)
        self.event = CollisionEvent(self.joints[candidate], candidate, tau[candidate], t,
                                    config.reaction)
        return self.event

    def _watch_release(self, t, tau):
        if self.config.release_time <= 0.0:
            return
        if any(abs(v) >= r for v, r in zip(tau, self._release)):
            self._below_since = None
            return
        if self._below_since is None:
            self._below_since = t
        if t - self._below_since >= self.config.release_time - _TIME_SLACK:
            self.rearm()

    def apply(self, q_command, stiffness_command, stiffness_min):
        """Commands with the reaction in force: (q [rad], K [N m/rad], halt: bool).

        ``stiffness_min``: the softest feasible stiffness per joint now (e.g.
        the lower end of the decoupler's feasible interval) [N m/rad].
        """
        kind = self.reaction.kind
        q = tuple(q_command)
        k = tuple(stiffness_command)
        if kind in SOFTENING:
            k = tuple(stiffness_min)
        if kind in ('hold', 'retract'):
            q = self.reaction.hold_position
        return q, k, kind == 'halt'


class CollisionReflex:
    """Momentum observer + CollisionMonitor + the reaction, for the decoupler (module doc).

    ``events``: ('collision', CollisionEvent) and ('rearmed', how, t) since the
    caller last drained it.
    """

    def __init__(self, params, config: CollisionConfig = CollisionConfig(), joints=JOINTS):
        monitored = replace(config, release_time=0.0) if config.reaction == 'halt' else config
        self.monitor = CollisionMonitor(monitored, joints)
        self.config = config
        self.observer = MomentumObserver(params, config.observer_gain)
        self.external_torque = (0.0,) * len(self.monitor.joints)   # the observer's r [N m]
        self.events = []
        self._stamp = None
        self._cap = None          # per joint: K [N m/rad] coming back after a soften
        self._soft = None         # the K of the last softened update

    @property
    def in_force(self) -> str:
        """The reaction in force: 'none' while armed."""
        return self.monitor.reaction.kind

    @property
    def collided(self) -> bool:
        """A collision was detected and the monitor has not re-armed."""
        return self.monitor.state == COLLIDED

    @property
    def halted(self) -> bool:
        return self.in_force == 'halt'

    def update(self, stamp: float, q, dq, spring_torque):
        """A measured sample at ``stamp`` [s]: q [rad], q' [rad/s], tau_E [N m].

        A repeated stamp is the same sample (ignored); a gap longer than
        MAX_SAMPLE_GAP_S or a stamp going back restarts the observer. Returns
        the CollisionEvent detected at this sample, or None. The observer integrates
        over at most MAX_STEP_S per sample.
        """
        last = self._stamp
        if last is not None and stamp == last:
            return None
        self._stamp = stamp
        if last is None or not 0.0 < stamp - last <= MAX_SAMPLE_GAP_S:
            self.observer.reset()
            dt = 0.0
        else:
            dt = min(stamp - last, MAX_STEP_S)
        self.external_torque = self.observer.update(q, dq, spring_torque, dt)
        was = self.monitor.state
        event = self.monitor.update(stamp, self.external_torque, q)
        if event is not None:
            self.events.append(('collision', event))
        elif was == COLLIDED and self.monitor.state == ARMED:
            self._ended(f'released: |tau_ext| below the release threshold for '
                        f'{self.config.release_time:g} s', stamp)
        return event

    def rearm(self, t: float) -> str:
        """Re-arm on request; returns what ended (for the log and the service)."""
        kind = self.in_force
        if self.monitor.state == ARMED:
            return 'already armed'
        self.monitor.rearm()
        self._ended('on request', t)
        return f're-armed (the {kind} reaction ended)'

    def _ended(self, how, t):
        if self._soft is not None:          # give the stiffness back at the rate limit
            self._cap, self._soft = list(self._soft), None
        self.events.append(('rearmed', how, t))

    def stiffness(self, joint: int, k: float, k_soft: float, rate: float, dt: float) -> float:
        """The K [N m/rad] joint ``joint`` uses: ``k`` normally, ``k_soft`` (the softest
        feasible) while a soften is in force, then at most the soft K plus ``rate``
        [N m/rad/s] times the time since it ended."""
        if self.in_force in SOFTENING:
            if self._soft is None:
                self._soft = [math.inf] * len(self.monitor.joints)
            self._soft[joint] = k_soft
            self._cap = None
            return k_soft
        if self._cap is None:
            return k
        self._cap[joint] += rate * dt
        if self._cap[joint] >= k:
            self._cap[joint] = math.inf
            if all(c == math.inf for c in self._cap):
                self._cap = None
            return k
        return self._cap[joint]

"""A loop's health (pure, no rclpy): its cycles against the nominal period, its inputs' ages.

    health = LoopHealth(rate_hz=500.0, inputs=[Input('motor_states', 0.1),
                                               Input('motor_setpoint', 1.0, WARN)])
    health.cycle(t)                          # once per loop cycle, t [s]
    health.received('motor_states', t)       # once per input sample
    level, message = health.level(t)         # OK / WARN / ERROR and why
    report = health.report(t)                # the figures, and a new window

Cycles: a cycle later than ``(1 + late_tolerance)`` nominal periods after the
previous one is *late*; a gap of n periods (rounded) also counts n - 1
*missed* cycles, the cycles that did not happen (``pause()``: a loop that
stops on purpose; its next cycle is judged afresh and opens a new window).
The achieved rate, late and
missed cycles are counted over a window that ``report(..., new_window=True)``
closes (the node reports once a second), and in totals since the start.
Without a nominal rate (a lockstep plant: as fast as it can) only the
achieved rate is counted.

Inputs: each has a timeout [s] and the level it raises when its newest
sample is older (ERROR for the loop's feedback: the node cannot do its job;
WARN for a setpoint it holds). An input never received is "waiting" (WARN);
one without a timeout only has its age reported. An input sampled every
cycle also has a ``late`` age [s], shorter than the timeout: older, it is
named *late* (WARN) before the timeout's reaction, so that a stalled sender
is named within ~late + the check period; ``source`` names that sender
(e.g. the PID node of a motor's commands).

Levels, the worst wins: ERROR for a ``fault`` the node sets or a stale
ERROR input; WARN for a stale WARN input, an input still awaited, a late
input, or more missed cycles in the current window than MISSED_TOLERATED
of a second's (1 %, the loop's on-time target: 5 at 500 Hz; the report's
window is a second); OK otherwise. The values are diagnostic_msgs
KeyValue pairs (strings), keys with their unit.

Times are arguments, in seconds of one clock per use: ``cycle`` and the
window in the loop's clock, the inputs in ``input_now``'s (joint_sim judges
its commands in simulated time and its cycles in wall time).
"""

from dataclasses import dataclass, replace
import math
from typing import NamedTuple, Optional

OK, WARN, ERROR, STALE = 0, 1, 2, 3          # diagnostic_msgs/DiagnosticStatus levels
MISSED_TOLERATED = 0.01      # fraction of a second's cycles a window may miss without a WARN
LEVEL_NAMES = ('OK', 'WARN', 'ERROR', 'STALE')


@dataclass(frozen=True)
class Input:
    """One input of a loop: its name, its timeout [s] (None: age only), its level when stale,
    the age [s] from which it is late (None: never), the node expected to send it."""

    name: str
    timeout: Optional[float] = None
    level: int = ERROR
    late: Optional[float] = None
    source: str = ''

    def late_text(self, age) -> str:
        """'<name> late: <age> s old (<source> not answering)'."""
        sender = f' ({self.source} not answering)' if self.source else ''
        return f'{self.name} late: {age:.3f} s old{sender}'


class Report(NamedTuple):
    level: int
    message: str
    values: list          # [(key, value as text)]


def _fmt(value):
    if value is None:
        return ''
    if isinstance(value, float):
        return f'{value:.6g}' if math.isfinite(value) else str(value)
    return str(value)


class LoopHealth:
    """Cycle and input accounting of one loop (see the module docstring)."""

    def __init__(self, rate_hz=None, inputs=(), late_tolerance=0.25):
        self.rate_hz = rate_hz
        self.period = 1.0 / rate_hz if rate_hz else None
        self.late_after = None if self.period is None else self.period * (1.0 + late_tolerance)
        self.inputs = {i.name: i for i in inputs}
        self.last_input = {name: None for name in self.inputs}
        self.fault = ''                  # set by the node: a condition that is an ERROR
        self.idle = ''                   # why the loop does not run on purpose (pause)
        self.cycles = self.late = self.missed = 0         # totals
        self._last_cycle = None
        self._window_start = None
        self._window = [0, 0, 0]         # cycles, late, missed in the current window
        # missed cycles a window may have without a WARN: MISSED_TOLERATED of one second's
        self.missed_tolerated = int(MISSED_TOLERATED * rate_hz) if rate_hz else 0

    # --- accounting ----------------------------------------------------------------

    def cycle(self, t):
        """One loop cycle at ``t`` [s]."""
        last, self._last_cycle = self._last_cycle, t
        if self.idle:                    # the first cycle after a pause: no gap, and the
            self.idle, last = '', None   # idle time no part of the achieved rate
            self._window, self._window_start = [0, 0, 0], t
        self.cycles += 1
        window = self._window
        window[0] += 1
        if self._window_start is None:
            self._window_start = t
        if last is None or self.late_after is None:
            return
        gap = t - last
        if gap > self.late_after:
            self.late += 1
            window[1] += 1
            missed = int(gap / self.period + 0.5) - 1
            if missed > 0:
                self.missed += missed
                window[2] += missed

    def pause(self, reason):
        """The loop stops on purpose (an idle node; ``reason``, not empty, is the OK message
        until the next cycle): the gap to that cycle is neither late nor missed."""
        if not reason:
            raise ValueError('pause: give the reason')
        self.idle = reason

    def set_timeout(self, name, timeout):
        """A new timeout [s] for input ``name`` (a parameter changed)."""
        self.inputs[name] = replace(self.inputs[name], timeout=timeout)

    def received(self, name, t):
        """A sample of input ``name`` at ``t`` [s] (the inputs' clock)."""
        self.last_input[name] = t

    def ages(self, input_now):
        """{input: age [s] or None before its first sample}."""
        return {name: None if t is None else input_now - t for name, t in self.last_input.items()}

    def stale(self, input_now):
        """Names of the inputs older than their timeout."""
        return [name for name, age in self.ages(input_now).items()
                if age is not None and self.inputs[name].timeout is not None
                and age > self.inputs[name].timeout]

    def late_inputs(self, input_now):
        """{name: age [s]} of the inputs older than their ``late`` age (stale ones too)."""
        out = {}
        for name, t in self.last_input.items():
            late = self.inputs[name].late
            if t is not None and late is not None and input_now - t > late:
                out[name] = input_now - t
        return out

    # --- judgement -------------------------------------------------------------------

    def level(self, now, input_now=None) -> tuple:
        """(level, message) now; the worst condition names itself first."""
        input_now = now if input_now is None else input_now
        problems = []                      # (level, text)
        if self.fault:
            problems.append((ERROR, self.fault))
        ages = self.ages(input_now)
        for name, age in ages.items():
            spec = self.inputs[name]
            if spec.timeout is None and spec.late is None:
                continue
            if age is None:
                problems.append((WARN, f'waiting for {name}'))
            elif spec.timeout is not None and age > spec.timeout:
                problems.append((spec.level, f'{name} stale: {age:.3f} s old (timeout '
                                 f'{spec.timeout:g} s)'))
            elif spec.late is not None and age > spec.late:
                problems.append((WARN, spec.late_text(age)))
        missed = self._window[2]
        if missed > self.missed_tolerated:
            problems.append((WARN, f'{missed} missed cycle{"s" if missed > 1 else ""} in the '
                             f'last {max(now - (self._window_start or now), 0.0):.1f} s'))
        if not problems:
            return OK, self.idle or ('running' if self.rate_hz is None else
                                     f'running at {self.rate_hz:g} Hz')
        problems.sort(key=lambda p: -p[0])
        return problems[0][0], '; '.join(text for _, text in problems)

    def achieved_rate(self, now):
        """Cycles per second in the current window (nan before two cycles)."""
        cycles = self._window[0]
        if self._window_start is None or now <= self._window_start or cycles < 2:
            return math.nan
        return cycles / (now - self._window_start)

    def report(self, now, input_now=None, new_window=False, extra=()) -> Report:
        """The level, its message and the figures; ``new_window`` starts the next window."""
        input_now = now if input_now is None else input_now
        level, message = self.level(now, input_now)
        cycles, late, missed = self._window
        window_s = 0.0 if self._window_start is None else now - self._window_start
        values = [('rate_nominal_hz', self.rate_hz), ('rate_achieved_hz',
                                                      self.achieved_rate(now)),
                  ('window_s', window_s), ('cycles', cycles), ('late_cycles', late),
                  ('missed_cycles', missed), ('cycles_total', self.cycles),
                  ('late_cycles_total', self.late), ('missed_cycles_total', self.missed)]
        values += [(f'{name}_age_s', age) for name, age in self.ages(input_now).items()]
        values.append(('stale_inputs', ','.join(self.stale(input_now))))
        values.append(('late_inputs', ','.join(self.late_inputs(input_now))))
        values += list(extra)
        if new_window:
            self._window = [0, 0, 0]
            self._window_start = now
        return Report(level, message, [(k, _fmt(v)) for k, v in values])

"""The physical range of every numeric input, the checks, and refusal bookkeeping (pure).

A message field outside its range is refused like a NaN: the whole message
is dropped with a reason naming the topic, the field, the entry and the
range, and the last good input stays in force. The quantities below are the
suite's SI quantities; each node lists the ones it reads in a small table
``INPUT_RANGES`` next to its core ({topic: {field: Bound}}; docs/faults.md
prints them all, ``tools/range_docs.py`` writes that table).

State ranges (what a plant publishes) are at least as wide as the
simulator's fault bounds (vsa_arm_sim.sim_core.FAULT_LIMITS), so a state the
plant can publish is never refused; setpoint ranges are what the commanding
node can legitimately ask.

``Rejections`` counts the refusals per topic, keeps the last reason (for
tests and /diagnostics) and says when a warning is due: at most one per topic
per throttle period, so one bad topic never hides another's warnings.
"""

from dataclasses import dataclass
import math


@dataclass(frozen=True)
class Bound:
    """A closed interval [low, high] in ``unit``, and why it is that."""

    low: float
    high: float
    unit: str
    why: str

    def problem(self, field: str, name: str, value) -> str:
        """Why ``value`` (of entry ``name`` of ``field``) is refused, or None."""
        if not math.isfinite(value):
            return f'{field}: non-finite value {value} for {name!r}'
        if not self.low <= value <= self.high:
            return (f'{field}: {name} = {value:.6g} {self.unit} outside '
                    f'[{self.low:g}, {self.high:g}] {self.unit}')
        return None

    def text(self) -> str:
        return f'[{self.low:g}, {self.high:g}] {self.unit}'


# --- the suite's quantities ----------------------------------------------------------

MOTOR_ANGLE = Bound(-100.0, 100.0, 'rad', 'the simulator\'s fault bound: 2 m of tendon at '
                    'Rs = 0.02 m')
MOTOR_RATE = Bound(-1000.0, 1000.0, 'rad/s', 'the simulator\'s fault bound (the unloaded '
                   'motor tops out near 300 rad/s)')
MOTOR_TORQUE = Bound(-60.0, 60.0, 'N m', '10 x the motor torque limit (6 N m at the output)')
JOINT_ANGLE = Bound(-math.pi, math.pi, 'rad', 'a revolute joint (the end stops sit at '
                    '+-2.1 rad)')
JOINT_RATE = Bound(-1000.0, 1000.0, 'rad/s', 'the simulator\'s fault bound')
JOINT_TORQUE = Bound(-1000.0, 1000.0, 'N m', 'RJ x 10 x the 2500 N tension limit')
TENSION = Bound(0.0, 25000.0, 'N', 'a tendon pulls only; 10 x the 2500 N tension limit')
MOTOR_SETPOINT_ANGLE = Bound(-10.0, 10.0, 'rad', 'the decoupler\'s widest equilibrium '
                             '(joint limit + 0.5 rad at the largest K) needs 6.55 rad')
MOTOR_SETPOINT_RATE = Bound(-300.0, 300.0, 'rad/s', 'the unloaded motor\'s top speed')
JOINT_SETPOINT_RATE = Bound(-20.0, 20.0, 'rad/s', '10 x the fastest reference '
                            '(trajectory.max_velocity <= 20 rad/s)')


# --- checks --------------------------------------------------------------------------

def checked_joint_state(topic, msg, names, ranges, required=('position',), subset=False):
    """{field: {name: value}} of a JointStateData whose names are ``names``.

    ``ranges``: {field: Bound} of the fields read; a field not in ``required``
    may be empty (then it is missing from the result). ``subset``: the message
    may name some of ``names`` (at least one), else exactly all of them.
    Raises ValueError naming the topic's field and the problem: unknown,
    missing or repeated names, a length that does not match the names, a
    non-finite or out-of-range value.
    """
    got = list(msg.name)
    unknown = [n for n in got if n not in names]
    if unknown:
        raise ValueError(f'{topic}.name: unknown names {unknown}; expected '
                         f'{"a subset of " if subset else ""}{list(names)}')
    if len(set(got)) != len(got):
        raise ValueError(f'{topic}.name: repeated names in {got}')
    if not got or not subset and len(got) != len(names):
        raise ValueError(f'{topic}.name: {got} lacks {[n for n in names if n not in got]}')
    out = {}
    for field, bound in ranges.items():
        values = getattr(msg, field)
        if len(values) == 0 and field not in required:
            continue
        if len(values) != len(got):
            raise ValueError(f'{topic}.{field}: {len(values)} values for {len(got)} names')
        for name, value in zip(got, values):
            reason = bound.problem(f'{topic}.{field}', name, value)
            if reason:
                raise ValueError(reason)
        out[field] = dict(zip(got, values))
    return out


def within(values, bound) -> bool:
    """Every value passes ``bound`` (Bound.problem would refuse none of them)."""
    low, high = bound.low, bound.high
    if not (math.isfinite(low) and math.isfinite(high)):
        return all(math.isfinite(v) and low <= v <= high for v in values)
    for value in values:              # a NaN or an inf fails the comparison
        if not low <= value <= high:
            return False
    return True


def checked_in_order(topic, msg, names, ranges, required=('position',)):
    """{field: values in ``names`` order, or None for an empty optional field} of a
    JointStateData: checked_joint_state, whose reasons it raises, with a quick path for
    the usual message, one that lists ``names`` in that order with every value within
    its bound."""
    if msg.name == tuple(names):
        out = {}
        for field, bound in ranges.items():
            values = getattr(msg, field)
            if not values and field not in required:
                out[field] = None
            elif len(values) == len(names) and within(values, bound):
                out[field] = values
            else:
                break
        else:
            return out
    got = checked_joint_state(topic, msg, names, ranges, required)
    return {field: tuple(got[field][n] for n in names) if field in got else None
            for field in ranges}


def checked_array(topic, values, labels, bound):
    """The values of a Float64MultiArray with one entry per label, each within ``bound``;
    ValueError naming the field (``topic.data``) otherwise."""
    values = list(values)
    if len(values) == len(labels) and within(values, bound):
        return values
    if len(values) != len(labels):
        raise ValueError(f'{topic}.data: {len(values)} values, expected {len(labels)} '
                         f'({", ".join(labels)})')
    for label, value in zip(labels, values):
        reason = bound.problem(f'{topic}.data', label, value)
        if reason:
            raise ValueError(reason)
    return values


def ranges_table(tables) -> str:
    """A markdown table of {node: {topic: {field: Bound}}} (docs/faults.md)."""
    rows = ['| node | topic.field | range | why |', '|---|---|---|---|']
    for node, table in tables.items():
        for topic, fields in table.items():
            for field, bound in fields.items():
                rows.append(f'| {node} | `{topic}.{field}` | {bound.text()} | {bound.why} |')
    return '\n'.join(rows)


# --- refusals ------------------------------------------------------------------------

class Throttle:
    """At most one "now" per key every ``period_s`` seconds: a node's warnings throttled
    per kind (rclpy's own throttle is one per call site and inspects the caller's frame
    on every call)."""

    def __init__(self, period_s):
        self.period_s = period_s
        self._last = {}             # key -> time of the last "now" [s]

    def due(self, key, now: float) -> bool:
        """True when ``key`` was not due within the last period (it is due now)."""
        if now - self._last.get(key, -math.inf) >= self.period_s:
            self._last[key] = now
            return True
        return False


class Rejections:
    """Refused inputs per topic: counts, the last reason, and when to warn (throttled)."""

    def __init__(self, throttle_s=1.0):
        self.throttle_s = throttle_s
        self.counts = {}            # topic -> refusals since start
        self.last = {}              # topic -> the last reason
        self._throttle = Throttle(throttle_s)

    def refuse(self, topic: str, reason: str, now: float) -> bool:
        """Count a refusal of ``topic`` at ``now`` [s]; True when it should be logged now."""
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.last[topic] = str(reason)
        return self._throttle.due(topic, now)

    def total(self) -> int:
        return sum(self.counts.values())

"""Parameter schemas (pure, no rclpy): one table per node drives everything.

A ``Schema`` is a list of ``Param`` (name, default, unit, range, choices,
read-only, description) plus cross-field checks. From it:

* the node declares its ROS parameters (vsa_arm_control.ros_parameters);
* every set is validated as a whole (the current values with the changes
  applied), and refused with every reason, nothing changed;
* the parameter tables in docs/parameters.md are generated
  (``python tools/param_docs.py``; a test checks the file matches).

The type of a parameter is the type of its default: float, int, bool, str,
a list of floats or a list of strings, as ROS parameter types are strict (a
float parameter refuses an int).
"""

from dataclasses import dataclass, field, replace
import math

TYPES = {float: 'double', int: 'integer', bool: 'bool', str: 'string'}


def _type_of(default):
    if isinstance(default, bool):
        return 'bool'
    if isinstance(default, (list, tuple)):
        if default and all(isinstance(v, str) for v in default):
            return 'string_array'
        return 'double_array'
    for py, name in TYPES.items():
        if type(default) is py:
            return name
    raise TypeError(f'unsupported parameter default {default!r}')


def _is_real(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)


@dataclass(frozen=True)
class Param:
    """One parameter: its name, default, unit and what values it accepts."""

    name: str
    default: object
    description: str
    unit: str = ''                 # SI unit of the value ('' = dimensionless)
    low: float = None              # inclusive bounds of a number (or of each array
    high: float = None             # element)
    low_open: bool = False         # True: low itself is excluded (value > low)
    choices: tuple = ()            # allowed values of a string
    read_only: bool = False        # set at start (params file / overrides) only
    length: int = None             # exact length of an array
    type: str = field(init=False, default='')

    def __post_init__(self):
        object.__setattr__(self, 'type', _type_of(self.default))
        if isinstance(self.default, tuple):
            object.__setattr__(self, 'default', list(self.default))
        reason = self.problem(self.default)
        if reason:
            raise ValueError(f'schema default: {reason}')

    def problem(self, value):
        """Why ``value`` is not acceptable for this parameter, or None."""
        name, kind = self.name, self.type
        if kind == 'double':
            if not _is_real(value) or isinstance(value, int) and not isinstance(value, float):
                return f'{name}: must be a floating-point number, got {value!r}'
            return self._range_problem(name, value)
        if kind == 'integer':
            if not isinstance(value, int) or isinstance(value, bool):
                return f'{name}: must be an integer, got {value!r}'
            return self._range_problem(name, value)
        if kind == 'bool':
            return None if isinstance(value, bool) else \
                f'{name}: must be true or false, got {value!r}'
        if kind == 'string':
            if not isinstance(value, str):
                return f'{name}: must be a string, got {value!r}'
            if self.choices and value not in self.choices:
                return f'{name}: must be one of {", ".join(self.choices)}; got {value!r}'
            return None
        values = list(value) if isinstance(value, (list, tuple)) else None
        if values is None:
            return f'{name}: must be a list, got {value!r}'
        if self.length is not None and len(values) != self.length:
            return f'{name}: must have {self.length} elements, got {len(values)}'
        for i, v in enumerate(values):
            if kind == 'string_array':
                if not isinstance(v, str):
                    return f'{name}[{i}]: must be a string, got {v!r}'
            elif not _is_real(v):
                return f'{name}[{i}]: must be a number, got {v!r}'
            else:
                reason = self._range_problem(f'{name}[{i}]', v)
                if reason:
                    return reason
        return None

    def _range_problem(self, name, value):
        unit = f' {self.unit}' if self.unit else ''
        if isinstance(value, float) and not math.isfinite(value):
            return f'{name}: must be finite, got {value}'
        below = self.low is not None and (value <= self.low if self.low_open
                                          else value < self.low)
        if below or self.high is not None and value > self.high:
            return f'{name}: {value:g}{unit} outside {self.range_text()}{unit}'
        return None

    def range_text(self):
        """The accepted range as text: '[0.001, 100]', '(0, 1]', '>= 0', 'a | b'; '' for any."""
        if self.choices:
            return ' | '.join(self.choices)
        if self.low is not None and self.high is not None:
            return f'{"(" if self.low_open else "["}{self.low:g}, {self.high:g}]'
        if self.low is not None:
            return f'{">" if self.low_open else ">="} {self.low:g}'
        if self.high is not None:
            return f'<= {self.high:g}'
        return ''


class Schema:
    """The parameters of one node (or one core), with cross-field checks.

    ``checks`` are functions ``values -> list of reasons`` run on the whole
    candidate set after every parameter passed its own check.
    """

    def __init__(self, params, checks=()):
        self.params = {}
        for p in params:
            if p.name in self.params:
                raise ValueError(f'parameter {p.name!r} declared twice')
            self.params[p.name] = p
        self.checks = tuple(checks)

    def __iter__(self):
        return iter(self.params.values())

    def __contains__(self, name):
        return name in self.params

    def __getitem__(self, name):
        return self.params[name]

    def __add__(self, other):
        return Schema([*self, *other], self.checks + other.checks)

    def prefixed(self, prefix):
        """The same parameters named ``prefix + name``; checks see unprefixed values."""
        def wrap(check):
            return lambda values: check(strip_prefix(values, prefix))
        return Schema([replace(p, name=prefix + p.name) for p in self],
                      [wrap(c) for c in self.checks])

    def defaults(self):
        return {p.name: p.default for p in self}

    def validate(self, values):
        """Every reason the full set ``values`` is not acceptable (empty when it is)."""
        problems = [r for r in (p.problem(values[p.name]) for p in self if p.name in values) if r]
        if problems:
            return problems
        for check in self.checks:
            problems += check(values)
        return problems

    def table(self):
        """A markdown table of the parameters (the docs are generated from this)."""
        rows = ['| parameter | type | default | range | unit | description |',
                '|---|---|---|---|---|---|']
        for p in self:
            default = _text(p.default)
            flags = ' (read-only)' if p.read_only else ''
            cells = (p.range_text(), p.unit, p.description + flags)
            rng, unit, text = (c.replace('|', '\\|') for c in cells)
            rows.append(f'| `{p.name}` | {p.type} | `{default}` | {rng} | {unit} | {text} |')
        return '\n'.join(rows)


def _text(value):
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, list):
        return '[' + ', '.join(_text(v) for v in value) + ']'
    if isinstance(value, float):
        return f'{value:g}'
    return str(value)


def strip_prefix(values, prefix):
    """{name without prefix: value} for the names in ``values`` that start with it."""
    n = len(prefix)
    return {k[n:]: v for k, v in values.items() if k.startswith(prefix)}

"""Message types by name, and messages <-> YAML the way ``ros2 topic echo/pub`` do it.

rosidl_runtime_py (what ros2 topic uses) is not on PyPI, so a pip install
usually lacks it; then the small equivalents here run. Errors are ValueError
with a message fit for a user.
"""

import array
import importlib
import sys

import yaml

try:
    from rosidl_runtime_py import message_to_yaml as _library_to_yaml
    from rosidl_runtime_py import set_message_fields as _library_set_fields
except ImportError:
    _library_to_yaml = _library_set_fields = None


def message_class(type_name):
    """The Python class of ``pkg/msg/Name`` (or ``pkg/Name``); ValueError otherwise."""
    parts = type_name.split('/')
    if len(parts) == 3 and parts[1] == 'msg':
        parts = [parts[0], parts[2]]
    if len(parts) != 2 or not all(parts):
        raise ValueError(f'invalid message type {type_name!r}; expected package/msg/Name, '
                         'e.g. sensor_msgs/msg/JointState')
    try:
        cls = getattr(importlib.import_module(parts[0] + '.msg'), parts[1])
    except (ImportError, AttributeError):
        raise ValueError(f'message type {type_name!r} is not installed') from None
    if not hasattr(cls, 'get_fields_and_field_types'):
        raise ValueError(f'{type_name!r} is not a message type')
    return cls


def to_yaml(value, truncate_length=None):
    """A message (or one field of it) as ``ros2 topic echo`` prints it, without ``---``."""
    if not hasattr(value, 'get_fields_and_field_types'):
        return yaml.safe_dump(plain(value, truncate_length), allow_unicode=True,
                              width=sys.maxsize, default_flow_style=False)
    if _library_to_yaml is not None:
        return _library_to_yaml(value, truncate_length=truncate_length)
    return message_to_yaml(value, truncate_length)


def fill_message(msg, values):
    """Set ``msg``'s fields from a dict, like ``ros2 topic pub``; ValueError if they don't fit."""
    try:
        if _library_set_fields is not None:
            _library_set_fields(msg, values)
        else:
            set_message_fields(msg, values)
    except (AttributeError, TypeError, ValueError, AssertionError, OverflowError) as e:
        raise ValueError(f'values do not fit {type(msg).__name__}: {e}') from None
    return msg


def flow_yaml(value):
    """A value as one line of YAML: 5.0, true, [shoulder, elbow], ''."""
    return yaml.safe_dump([value], default_flow_style=True, width=sys.maxsize).strip()[1:-1]


# --- the equivalents of rosidl_runtime_py ------------------------------------------

def plain(value, truncate=None):
    """A message field as plain Python, the way rosidl_runtime_py converts it."""
    if hasattr(value, 'get_fields_and_field_types'):
        return {name: plain(getattr(value, name), truncate)
                for name in value.get_fields_and_field_types()}
    if isinstance(value, bytes):
        cut = truncate is not None and len(value) > truncate
        text = ''.join(chr(c) for c in (value[:truncate] if cut else value))
        return text + '...' if cut else text
    if isinstance(value, str):
        if truncate is not None and len(value) > truncate:
            return value[:truncate] + '...'
        return value
    if hasattr(value, 'dtype') and not hasattr(value, '__len__'):  # numpy scalar
        return value.item()
    if isinstance(value, (bool, int, float)):
        return value
    if isinstance(value, (list, tuple, array.array)) or hasattr(value, 'tolist'):
        items = list(value)
        cut = truncate is not None and len(items) > truncate
        items = [plain(v, truncate) for v in (items[:truncate] if cut else items)]
        return items + ['...'] if cut else items
    return value


def message_to_yaml(msg, truncate_length=None):
    """rosidl_runtime_py.message_to_yaml: fields in message order, block style."""
    return yaml.safe_dump(plain(msg, truncate_length), allow_unicode=True,
                          width=sys.maxsize, default_flow_style=False, sort_keys=False)


def _element_class(field_type):
    """Message class of a sequence/array-of-messages field type string, else None."""
    inner = field_type
    if inner.startswith('sequence<'):
        inner = inner[len('sequence<'):-1].split(',')[0]
    inner = inner.split('[')[0]
    if '/' not in inner:
        return None
    return message_class(inner)


def set_message_fields(msg, values):
    """rosidl_runtime_py.set_message_fields: fill ``msg`` from a dict, recursively."""
    if not isinstance(values, dict):
        raise TypeError(f'{type(msg).__name__} needs a mapping of its fields, got {values!r}')
    fields = msg.get_fields_and_field_types()
    for name, value in values.items():
        if name not in fields:
            raise AttributeError(f'{type(msg).__name__} has no field {name!r}; '
                                 f'fields: {", ".join(fields)}')
        current = getattr(msg, name)
        element = _element_class(fields[name])
        if hasattr(current, 'get_fields_and_field_types'):
            new = type(current)()
            set_message_fields(new, value)
        elif element is not None:
            if not isinstance(value, list):
                raise TypeError(f'{name}: expected a list, got {value!r}')
            new = []
            for item in value:
                sub = element()
                set_message_fields(sub, item)
                new.append(sub)
        elif isinstance(current, array.array):
            new = array.array(current.typecode, value)
        elif hasattr(current, 'dtype'):  # numpy array (fixed-size array fields)
            import numpy
            new = numpy.array(value, dtype=current.dtype)
        elif type(value) is type(current):
            new = value
        else:
            new = type(current)(value)
        setattr(msg, name, new)

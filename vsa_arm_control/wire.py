"""sensor_msgs/JointState on the wire (CDR), without rclpy message objects (pure).

Why: rclpy turns every taken JointState into a Python message object and
every published one back, which costs several times the work a PID does
with it, while the control loop moves about 20 of them per cycle. The
suite's hot paths therefore subscribe with ``raw=True`` and publish bytes:
``decode_joint_state`` reads the serialized message and a
``JointStateEncoder`` for a fixed name list writes one, each a struct call.
The bytes are the standard serialization of the standard type, so ``ros2
topic echo`` and any other subscriber see ordinary JointState messages.
``benchmarks/run.py`` (``pure_costs``) measures both ways against rclpy
(figures: docs/benchmarks.md).

Format: plain CDR (XCDR1), as rmw_fastrtps writes it: a 4-byte encapsulation
header (0x0001 = little endian, 0x0000 = big endian), then the fields, each
aligned to its own size counted from the end of that header. Strings are a
uint32 length that includes the NUL, the UTF-8 bytes and the NUL; sequences
a uint32 count and the elements. Any other encapsulation raises
``UnsupportedEncapsulation`` (the node layer then falls back to rclpy).
"""

import struct
from typing import NamedTuple, Sequence, Tuple

CDR_LE = b'\x00\x01\x00\x00'
_BYTE_ORDER = {b'\x00\x01': '<', b'\x00\x00': '>'}
_ORIGIN = 4          # CDR alignment counts from the end of the encapsulation header


class UnsupportedEncapsulation(ValueError):
    """Not plain CDR (e.g. XCDR2): decode with rclpy instead."""


class JointStateData(NamedTuple):
    """The content of a sensor_msgs/JointState."""

    stamp_sec: int
    stamp_nanosec: int
    frame_id: str
    name: Tuple[str, ...]
    position: Tuple[float, ...]
    velocity: Tuple[float, ...]
    effort: Tuple[float, ...]

    @property
    def stamp_ns(self) -> int:
        """header.stamp in integer nanoseconds."""
        return self.stamp_sec * 1_000_000_000 + self.stamp_nanosec


class _Reader:
    __slots__ = ('u32', 'stamp', 'doubles', 'order')

    def __init__(self, order):
        self.order = order
        self.u32 = struct.Struct(order + 'I').unpack_from
        self.stamp = struct.Struct(order + 'iI').unpack_from
        self.doubles = {}

    def double_array(self, n):
        unpack = self.doubles.get(n)
        if unpack is None:
            unpack = self.doubles[n] = struct.Struct(f'{self.order}{n}d').unpack_from
        return unpack


_READERS = {key: _Reader(order) for key, order in _BYTE_ORDER.items()}
# (bytes from the frame_id up to the first count, byte order, frame_id, names,
# offset after them, field lengths, Struct of the rest) of recent messages.
# Replaced, never changed in place, so a reader in another thread never sees it
# change under it.
_LAYOUTS = ()
_MAX_LAYOUTS = 16


def _parse_names(buf, u32):
    """(frame_id, names, offset of the position count, whether all padding is 0)."""
    (n,) = u32(buf, 12)
    off = 16 + n
    if n and buf[off - 1] != 0:
        raise ValueError('JointState: frame_id lacks its NUL')
    frame_id = buf[16:off - 1].decode('utf-8') if n else ''
    padding = []
    pad = -off % 4
    padding.append(buf[off:off + pad])
    off += pad
    (count,) = u32(buf, off)
    off += 4
    if count > len(buf):
        raise ValueError(f'JointState: {count} names in {len(buf)} bytes')
    names = []
    for _ in range(count):
        (n,) = u32(buf, off)
        off += 4 + n
        if n and buf[off - 1] != 0:
            raise ValueError('JointState: a name lacks its NUL')
        names.append(buf[off - n:off - 1].decode('utf-8') if n else '')
        pad = -off % 4
        padding.append(buf[off:off + pad])
        off += pad
    clean = not any(b.strip(b'\x00') for b in padding)
    return frame_id, tuple(names), off, clean


def _remember(layout):
    global _LAYOUTS
    _LAYOUTS = (layout,) + _LAYOUTS[:_MAX_LAYOUTS - 1]


def _parse_arrays(buf, off, reader):
    """The three double sequences from the position count at ``off``."""
    u32 = reader.u32
    arrays = []
    for _ in range(3):
        (n,) = u32(buf, off)
        off += 4
        if n:
            off += -(off - _ORIGIN) % 8
            if off + 8 * n > len(buf):
                raise ValueError(f'JointState: {n} doubles run past the end')
            arrays.append(reader.double_array(n)(buf, off))
            off += 8 * n
            off += -off % 4
        else:
            arrays.append(())
    return arrays


def _tail_struct(order, off, counts):
    """One Struct for the three counts and their doubles, from ``off`` on."""
    fmt = [order]
    for n in counts:
        pad = -off % 4
        fmt.append(f'{pad}xI' if pad else 'I')
        off += pad + 4
        if n:
            pad = -(off - _ORIGIN) % 8
            fmt.append(f'{pad}x{n}d' if pad else f'{n}d')
            off += pad + 8 * n
    return struct.Struct(''.join(fmt))


def decode_joint_state(buf) -> JointStateData:
    """JointStateData from a serialized sensor_msgs/JointState (bytes-like).

    Raises UnsupportedEncapsulation for non-plain-CDR data and ValueError for
    a truncated or malformed message.
    """
    if not isinstance(buf, bytes):
        buf = bytes(buf)
    reader = _READERS.get(buf[0:2])
    if reader is None:
        raise UnsupportedEncapsulation(f'JointState: encapsulation {buf[0:4]!r} '
                                       'is not plain CDR')
    try:
        sec, nanosec = reader.stamp(buf, 4)
        # A publisher sends the same frame_id, names and field lengths every
        # time: the bytes from offset 12 up to the first count key the decoded
        # strings and a Struct for the rest. (Offsets are absolute; 4-alignment
        # from the CDR origin at 4 is the same as from 0, 8-alignment is not.)
        # rclpy leaves junk in padding bytes, so its messages may miss; ours
        # (zero padding) hit.
        for key, order, frame_id, names, off, counts, tail in _LAYOUTS:
            if order == reader.order and buf.startswith(key, 12):
                if len(buf) >= off + tail.size:
                    v = tail.unpack_from(buf, off)
                    n1, n2, n3 = counts
                    if v[0] == n1 and v[1 + n1] == n2 and v[2 + n1 + n2] == n3:
                        return JointStateData(sec, nanosec, frame_id, names, v[1:1 + n1],
                                              v[2 + n1:2 + n1 + n2], v[3 + n1 + n2:])
                return JointStateData(sec, nanosec, frame_id, names,
                                      *_parse_arrays(buf, off, reader))
        frame_id, names, off, clean = _parse_names(buf, reader.u32)
        arrays = _parse_arrays(buf, off, reader)
        if clean:       # rclpy's junk padding would never match again
            counts = tuple(len(a) for a in arrays)
            _remember((buf[12:off], reader.order, frame_id, names, off, counts,
                       _tail_struct(reader.order, off, counts)))
        return JointStateData(sec, nanosec, frame_id, names, *arrays)
    except (struct.error, IndexError) as exc:
        raise ValueError(f'JointState: truncated message ({exc})') from None
    except UnicodeDecodeError as exc:
        raise ValueError(f'JointState: a string is not UTF-8 ({exc})') from None


class JointStateEncoder:
    """Serializes JointStates with a fixed name list and fixed field lengths.

    ``fields`` names the filled fields among position, velocity, effort; each
    has one value per name, the others are empty. The layout (and the name
    bytes) is built once, so ``encode`` is one ``struct.pack``.
    """

    FIELDS = ('position', 'velocity', 'effort')

    def __init__(self, names: Sequence[str], fields=FIELDS, frame_id: str = ''):
        unknown = set(fields) - set(self.FIELDS)
        if unknown:
            raise ValueError(f'unknown JointState fields {sorted(unknown)}')
        self.names = tuple(names)
        self.fields = tuple(f for f in self.FIELDS if f in fields)
        self.size = len(self.names)
        fmt = ['<4siI']
        constants = []
        off = 8                                   # from the CDR origin: after the stamp

        def put(code, size, align, *values):
            nonlocal off
            pad = -off % align
            fmt.append(f'{pad}x{code}' if pad else code)
            off += pad + size
            constants.extend(values)

        def put_string(text):
            raw = text.encode('utf-8') + b'\x00'
            put('I', 4, 4, len(raw))
            put(f'{len(raw)}s', len(raw), 1, raw)

        put_string(frame_id)
        put('I', 4, 4, len(self.names))
        for name in self.names:
            put_string(name)
        self._constants = tuple(constants)
        # The field counts are constants too, but they sit between the values.
        counts = []
        for f in self.FIELDS:
            n = self.size if f in self.fields else 0
            put('I', 4, 4)
            if n:
                put(f'{n}d', 8 * n, 8)
            counts.append(n)
        self._counts = tuple(counts)
        self._struct = struct.Struct(''.join(fmt))

    def encode(self, stamp_sec: int, stamp_nanosec: int, *values: Sequence[float]) -> bytes:
        """Serialized JointState; ``values`` has one sequence per entry of ``fields``
        (in position, velocity, effort order), each with one float per name."""
        if len(values) != len(self.fields):
            raise ValueError(f'expected {len(self.fields)} value sequences '
                             f'({", ".join(self.fields)}), got {len(values)}')
        args = [CDR_LE, stamp_sec, stamp_nanosec, *self._constants]
        it = iter(values)
        for n in self._counts:
            args.append(n)
            if n:
                v = next(it)
                if len(v) != n:
                    raise ValueError(f'expected {n} values per field, got {len(v)}')
                args.extend(v)
        return self._struct.pack(*args)


_TIME = struct.Struct('<4siI')


def encode_time(sec: int, nanosec: int) -> bytes:
    """A serialized builtin_interfaces/Time, which is also a rosgraph_msgs/Clock (its one
    field): joint_sim's /clock, a message per lockstep step, without a message object."""
    return _TIME.pack(CDR_LE, sec, nanosec)

"""Pins vsa_arm_control.wire: our JointState (de)serialization equals rclpy's.

decode_joint_state(serialize_message(m)) gives m's fields, and
deserialize_message(JointStateEncoder.encode(...)) gives the message built
with rclpy, for names, frame ids and field sets that move every alignment
boundary; both byte orders; the name cache never mixes up two publishers;
a malformed buffer raises ValueError, never another exception; encode_time
is rclpy's serialized Time and Clock.
"""

import math
import struct

import pytest
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from vsa_arm_control import ros_common, wire
from vsa_arm_control.model import JOINTS, MOTORS
from vsa_arm_control.ros_common import read_joint_state
from vsa_arm_control.wire import JointStateData, JointStateEncoder, UnsupportedEncapsulation, \
    decode_joint_state

NAME_SETS = [(), ('a',), tuple(JOINTS), tuple(MOTORS), ('ab', 'abc', 'abcd', 'abcde'),
             ('élbow', '肩'), ('x' * 9,)]
FRAMES = ['', 'a', 'abc', 'base_link']
FIELD_SETS = [('position', 'velocity', 'effort'), ('effort',), ('position',),
              ('position', 'velocity'), ()]
SPECIAL = [0.0, -0.0, 1.5, -2.25e300, 5e-324, math.inf, -math.inf, math.nan]


def message(names, fields, frame_id='', sec=12, nanosec=345, seed=0):
    msg = JointState()
    msg.header.stamp = Time(sec=sec, nanosec=nanosec)
    msg.header.frame_id = frame_id
    msg.name = list(names)
    for k, f in enumerate(fields):
        setattr(msg, f, [SPECIAL[(i + k + seed) % len(SPECIAL)] for i in range(len(names))])
    return msg


def same(a, b):
    """Float sequences equal, NaN equal to NaN, -0.0 distinct from 0.0."""
    return len(a) == len(b) and all(
        (math.isnan(x) and math.isnan(y)) or (x == y and math.copysign(1, x) == math.copysign(1, y))
        for x, y in zip(a, b))


def assert_content(data: JointStateData, msg: JointState):
    assert (data.stamp_sec, data.stamp_nanosec) == (msg.header.stamp.sec, msg.header.stamp.nanosec)
    assert data.frame_id == msg.header.frame_id
    assert data.name == tuple(msg.name)
    for f in ('position', 'velocity', 'effort'):
        assert same(getattr(data, f), list(getattr(msg, f))), f


@pytest.mark.parametrize('names', NAME_SETS)
@pytest.mark.parametrize('frame_id', FRAMES)
@pytest.mark.parametrize('fields', FIELD_SETS)
def test_decode_reads_what_rclpy_serializes(names, frame_id, fields):
    msg = message(names, fields, frame_id)
    assert_content(decode_joint_state(serialize_message(msg)), msg)


@pytest.mark.parametrize('names', NAME_SETS)
@pytest.mark.parametrize('frame_id', FRAMES)
@pytest.mark.parametrize('fields', FIELD_SETS)
def test_encoder_writes_what_rclpy_reads(names, frame_id, fields):
    msg = message(names, fields, frame_id, seed=3)
    encoder = JointStateEncoder(names, fields, frame_id)
    raw = encoder.encode(12, 345, *[list(getattr(msg, f)) for f in encoder.fields])
    back = deserialize_message(raw, JointState)
    assert back.name == msg.name and back.header == msg.header
    for f in ('position', 'velocity', 'effort'):
        assert same(list(getattr(back, f)), list(getattr(msg, f))), f
    assert_content(decode_joint_state(raw), msg)       # and our own decoder agrees


@pytest.mark.parametrize('sec, nanosec', [(0, 0), (-5, 999_999_999), (2 ** 31 - 1, 1)])
def test_stamp_round_trip(sec, nanosec):
    raw = JointStateEncoder(['m'], ('effort',)).encode(sec, nanosec, [1.0])
    data = decode_joint_state(raw)
    assert (data.stamp_sec, data.stamp_nanosec) == (sec, nanosec)
    assert data.stamp_ns == sec * 1_000_000_000 + nanosec


@pytest.mark.parametrize('sec, nanosec', [(0, 0), (-5, 999_999_999), (2 ** 31 - 1, 1)])
def test_encode_time_is_rclpys_time_and_clock(sec, nanosec):
    from rosgraph_msgs.msg import Clock
    time_msg = Time(sec=sec, nanosec=nanosec)
    assert wire.encode_time(sec, nanosec) == serialize_message(time_msg) == \
        serialize_message(Clock(clock=time_msg))
    assert deserialize_message(wire.encode_time(sec, nanosec), Clock).clock == time_msg


def test_the_name_cache_keeps_publishers_apart():
    """Same lengths, different names: each decodes to its own (cache keyed by bytes)."""
    a = JointStateEncoder(['aa', 'bb'], ('effort',)).encode(1, 0, [1.0, 2.0])
    b = JointStateEncoder(['cc', 'dd'], ('effort',)).encode(1, 0, [3.0, 4.0])
    for _ in range(3):
        assert decode_joint_state(a).name == ('aa', 'bb')
        assert decode_joint_state(b).name == ('cc', 'dd')
        assert decode_joint_state(a).effort == (1.0, 2.0)


def test_the_layout_cache_follows_changing_field_lengths():
    """Same names, other fields filled: the cached layout must not be reused blindly."""
    names = ['p', 'q']
    efforts = JointStateEncoder(names, ('effort',)).encode(0, 1, [1.0, 2.0])
    full = JointStateEncoder(names).encode(0, 2, [3.0, 4.0], [5.0, 6.0], [7.0, 8.0])
    for _ in range(3):
        assert decode_joint_state(efforts) == JointStateData(0, 1, '', ('p', 'q'), (), (),
                                                             (1.0, 2.0))
        assert decode_joint_state(full) == JointStateData(0, 2, '', ('p', 'q'), (3.0, 4.0),
                                                          (5.0, 6.0), (7.0, 8.0))


def test_junk_in_padding_is_ignored():
    """rclpy leaves padding bytes unset; only the fields count."""
    raw = bytearray(JointStateEncoder(['elbow_m1'], ('position', 'effort')).encode(
        3, 4, [0.5], [1.5]))
    # 'elbow_m1' + NUL ends at 12 + 4 + 1 + 3 (frame) + 4 (count) + 4 + 9 = 37: 3 pad bytes
    raw[37:40] = b'\xde\xad\xbe'
    data = decode_joint_state(bytes(raw))
    assert data.name == ('elbow_m1',) and data.position == (0.5,) and data.effort == (1.5,)


def test_big_endian_cdr():
    """Encapsulation 0x0000: the same layout, big-endian (written out by hand here)."""
    raw = (b'\x00\x00\x00\x00' + struct.pack('>iI', 7, 8)
           + struct.pack('>I', 1) + b'\x00' + b'\x00' * 3           # frame_id ''
           + struct.pack('>I', 1) + struct.pack('>I', 2) + b'q\x00' + b'\x00' * 2
           + struct.pack('>I', 1) + struct.pack('>d', 0.25)   # position (8-aligned from 4)
           + struct.pack('>I', 0) + struct.pack('>I', 0))            # velocity, effort
    data = decode_joint_state(raw)
    assert data == JointStateData(7, 8, '', ('q',), (0.25,), (), ())


def test_other_encapsulations_are_refused_and_read_joint_state_falls_back(monkeypatch):
    with pytest.raises(UnsupportedEncapsulation):
        decode_joint_state(b'\x00\x07\x00\x00' + bytes(40))
    msg = message(MOTORS, ('position', 'velocity'))

    def refuse(_raw):
        raise UnsupportedEncapsulation('pretend XCDR2')
    monkeypatch.setattr(ros_common, 'decode_joint_state', refuse)
    assert_content(read_joint_state(serialize_message(msg)), msg)


def test_every_truncation_raises_value_error():
    raw = serialize_message(message(MOTORS, ('position', 'velocity', 'effort'), 'frame'))
    for n in range(len(raw)):
        with pytest.raises(ValueError):
            decode_joint_state(raw[:n])


@pytest.mark.parametrize('bad', [
    b'\x00\x01\x00\x00' + bytes(8) + struct.pack('<I', 1000),            # frame_id too long
    b'\x00\x01\x00\x00' + bytes(8) + struct.pack('<I', 2) + b'ab' + bytes(2),  # no NUL
    b'\x00\x01\x00\x00' + bytes(8) + struct.pack('<I', 1) + bytes(3)
    + struct.pack('<I', 2 ** 31),                                         # absurd name count
    b'\x00\x01\x00\x00' + bytes(8) + struct.pack('<I', 1) + bytes(3)
    + struct.pack('<I', 1) + struct.pack('<I', 2) + b'\xff\x00' + bytes(2),  # not UTF-8
])
def test_malformed_messages_raise_value_error(bad):
    with pytest.raises(ValueError):
        decode_joint_state(bad)


def test_encoder_checks_its_inputs():
    enc = JointStateEncoder(MOTORS, ('position', 'velocity'))
    with pytest.raises(ValueError, match='2 value sequences'):
        enc.encode(0, 0, [0.0] * 4)
    with pytest.raises(ValueError, match='4 values'):
        enc.encode(0, 0, [0.0] * 4, [0.0] * 3)
    with pytest.raises(ValueError, match='unknown'):
        JointStateEncoder(MOTORS, ('torque',))


def test_module_is_pure():
    """No rclpy in wire itself (the fallback lives in ros_common)."""
    import ast
    import inspect
    tree = ast.parse(inspect.getsource(wire))
    imported = {a.name.split('.')[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
                for a in n.names}
    imported |= {n.module.split('.')[0] for n in ast.walk(tree)
                 if isinstance(n, ast.ImportFrom) and n.module}
    assert not imported & {'rclpy', 'sensor_msgs', 'std_msgs'}


def test_malformed_bytes_in_another_encapsulation_are_a_value_error():
    """rclpy's own deserializer raises RMWError; read_joint_state turns it into ValueError,
    the error every node already handles (a node must survive any bytes)."""
    from vsa_arm_control.ros_common import read_joint_state
    with pytest.raises(ValueError, match='malformed'):
        read_joint_state(b'\x00\x03\x00\x00' + b'\xff' * 40)

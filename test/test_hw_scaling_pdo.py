"""Pins drive units <-> SI (vsa_arm_hw.scaling), the PDO layout and codec
(vsa_arm_hw.pdo) and the drive object dictionary (vsa_arm_hw.od).

Scaling against hand-computed values: counts per output radian with x4
quadrature for the encoder on the motor or the output shaft, direction sign and
zeroing, torque in per mille of the rated motor torque through the gearbox,
saturation at the INT16/INT32 ranges. PDOs: sizes, COB-IDs, mapping words,
signed packing, wrong lengths refused, and the CAN frame bit counts the bus-load
budget in docs/hardware.md uses.
"""

import math

import pytest

from vsa_arm_hw import cia402 as ds
from vsa_arm_hw import pdo
from vsa_arm_hw.od import drive_object_dictionary, mappable
from vsa_arm_hw.scaling import AxisScaling, TensionScaling, counts_per_rad

MOTOR = counts_per_rad(1000, 'motor', 96.0)


def test_counts_per_rad_x4_quadrature_and_mounting():
    assert MOTOR == pytest.approx(4 * 1000 * 96 / (2 * math.pi))     # 61115.5
    assert counts_per_rad(1000, 'output', 96.0) == pytest.approx(4000 / (2 * math.pi))
    with pytest.raises(ValueError):
        counts_per_rad(1000, 'joint', 96.0)


def test_position_direction_and_zeroing():
    axis = AxisScaling(MOTOR, direction=-1, zero_counts=1000)
    assert axis.position(1000) == 0.0
    assert axis.position(1000 - round(MOTOR)) == pytest.approx(1.0, abs=1e-5)
    assert axis.counts(1.0) == 1000 - round(MOTOR)
    for theta in (-3.0, -0.123456, 0.0, 2.5):
        assert axis.position(axis.counts(theta)) == pytest.approx(theta, abs=0.5 / MOTOR)
    zeroed = axis.zeroed(counts_now=123456, position_now=0.25)
    assert zeroed.position(123456) == pytest.approx(0.25, abs=1 / MOTOR)
    assert zeroed.direction == -1
    # limits come out ordered for 0x607D whatever the direction
    lo, hi = zeroed.position_limits(-1.0, 2.0)
    assert lo < hi and zeroed.position(lo) == pytest.approx(2.0, abs=1e-4)
    assert axis.velocity(MOTOR) == pytest.approx(-1.0)


def test_torque_per_mille_through_the_gearbox():
    axis = AxisScaling.from_rig(1000, 'motor', 96.0, direction=1, rated_torque=0.09,
                                gear_efficiency=0.7)
    unit = 0.09 * 96 * 0.7 / 1000                       # N m at the output per 1 per mille
    assert axis.torque_per_permille == pytest.approx(unit)
    assert axis.permille(6.0) == round(6.0 / unit)      # 992
    assert axis.torque(992) == pytest.approx(992 * unit)
    assert axis.permille_magnitude(6.0) == 992 and axis.permille_magnitude(-6.0) == 992
    assert axis.permille(1e9) == 32767 and axis.permille(-1e9) == -32768
    flipped = AxisScaling.from_rig(1000, 'motor', 96.0, direction=-1)
    assert flipped.permille(1.0) == -flipped.permille(-1.0) < 0
    assert axis.counts(1e9) == (1 << 31) - 1


def test_bad_scaling_is_refused():
    with pytest.raises(ValueError):
        AxisScaling(MOTOR, direction=2)
    with pytest.raises(ValueError):
        AxisScaling.from_rig(1000, 'motor', 96.0, gear_efficiency=1.5)


def test_tension_scaling():
    t = TensionScaling(newton_per_unit=0.05, offset=10)
    assert t.tension(210) == pytest.approx(10.0)
    assert t.raw(10.0) == 210
    assert t.raw(1e6) == 32767


LAYOUT = pdo.drive_layout(pdo.tension_entry(0x2200), joint_encoder=True)


def test_layout_sizes_cob_ids_and_mapping_words():
    assert [p.size for p in LAYOUT.all] == [8, 1, 8, 3, 4]
    assert [p.cob_id(5) for p in LAYOUT.all] == [0x205, 0x305, 0x185, 0x285, 0x385]
    assert [(p.comm_index, p.map_index) for p in LAYOUT.all] == [
        (0x1400, 0x1600), (0x1401, 0x1601), (0x1800, 0x1A00), (0x1801, 0x1A01),
        (0x1802, 0x1A02)]
    assert [p.transmission_type for p in LAYOUT.all] == [1, 1, 1, 10, 1]
    assert LAYOUT.every_cycle == {1, 3}
    assert pdo.CONTROLWORD.mapping == 0x60400010
    assert pdo.JOINT_ENCODER.mapping == 0x60E40120
    assert pdo.parse_mapping(0x607A0020) == (0x607A, 0, 32)
    assert LAYOUT.field('tension') == (1, 2)
    assert LAYOUT.field('joint_position') == (3, 0)
    plain = pdo.drive_layout()
    assert plain.tpdo1.names == ('statusword', 'position') and plain.tpdo3 is None


def test_pack_unpack_signed_and_length_checked():
    data = LAYOUT.rpdo1.pack(0x000F, -123456, -992)
    assert data == bytes.fromhex('0f00') + (-123456).to_bytes(4, 'little', signed=True) \
        + (-992).to_bytes(2, 'little', signed=True)
    assert LAYOUT.rpdo1.unpack(data) == (0x000F, -123456, -992)
    assert LAYOUT.tpdo2.unpack(LAYOUT.tpdo2.pack(10, -5)) == (10, -5)
    for bad in (data[:-1], data + b'\x00', b''):
        with pytest.raises(ValueError):
            LAYOUT.rpdo1.unpack(bad)
    with pytest.raises(ValueError):       # 72 bits do not fit a CAN frame
        pdo.PdoLayout(pdo.RX, 1, (pdo.TARGET_POSITION, pdo.TARGET_POSITION, pdo.MODE))


def test_frame_bits_and_bus_load():
    # 47 bits of frame + IFS, 8 per byte, worst case one stuff bit per 4 of 34 + 8 n
    assert pdo.frame_bits(8) == 47 + 64 + 24 == 135
    assert pdo.frame_bits(0) == 55
    assert pdo.frame_bits(8, worst_case_stuffing=False) == 111
    four = [pdo.drive_layout(pdo.tension_entry(0x2200))] * 4     # TPDO2: 3 bytes, 1/10
    load = pdo.bus_load(four, 500.0)
    assert load['frames_per_cycle'] == pytest.approx(9.4)
    assert load['bits_per_cycle'] == pytest.approx(4 * 135 + 55 + 4 * 135 + 4 * 85 / 10)
    assert load['load'] == pytest.approx(1169 * 500 / 1e6)
    assert pdo.bus_load(four, 1000.0)['load'] > 1.0      # 1 kHz: over capacity
    heartbeat = pdo.bus_load(four, 500.0, per_second=[(1, 200.0)])['load'] - load['load']
    assert heartbeat == pytest.approx(200 * 65 / 1e6)


def test_object_dictionary_has_the_objects_the_bridge_uses():
    od = drive_object_dictionary(3)
    from canopen.objectdictionary import UNSIGNED16
    assert od[ds.CONTROLWORD].data_type == UNSIGNED16
    assert od[0x1400][1].default == 0x203 and od[0x1800][1].default == 0x183
    for entry in (pdo.CONTROLWORD, pdo.TARGET_POSITION, pdo.TARGET_TORQUE, pdo.MODE,
                  pdo.STATUSWORD, pdo.POSITION, pdo.TORQUE, pdo.MODE_DISPLAY,
                  pdo.JOINT_ENCODER, pdo.tension_entry(0x2200)):
        var = mappable(od, entry.index, entry.subindex)
        assert var is not None and len(var) == entry.bits, entry
    assert mappable(od, ds.MAX_TORQUE, 0) is None        # a parameter, not process data
    assert mappable(od, 0x1234, 0) is None
    with pytest.raises(ValueError):
        drive_object_dictionary(0)

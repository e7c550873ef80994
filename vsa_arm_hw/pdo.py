"""Process data objects: what the bridge maps where, and packing with struct (pure).

The layout the bridge writes to every drive at configure (docs/hardware.md
has the bus-load budget of it):

  RPDO1 (0x200 + id, sync)  controlword 0x6040 u16 | target position 0x607A i32 |
                            target torque 0x6071 i16                 8 bytes, every cycle
  RPDO2 (0x300 + id, sync)  modes of operation 0x6060 i8             1 byte, on a change
  TPDO1 (0x180 + id, sync)  statusword 0x6041 u16 | position actual 0x6064 i32
                            [| tension input i16]                    6 or 8 bytes, every SYNC
  TPDO2 (0x280 + id, 1/N)   modes of operation display 0x6061 i8 |
                            torque actual 0x6077 i16                 3 bytes, every N-th SYNC
  TPDO3 (0x380 + id, sync)  joint encoder 0x60E4:01 i32              4 bytes, only on the m1
                                                                     drive of a joint, if any

"sync" is transmission type 1: a drive applies RPDO data at the next SYNC
and sends its TPDOs at every SYNC with the values sampled at it (type N:
every N-th SYNC). Both targets travel in both modes: in CSP the drive follows
the position and ignores the torque, in CST the reverse; the bridge always
fills the unused one sensibly (the actual position, zero torque), so a mode
change (hold position while the effort commands are stale) never jumps.
What the loop needs every cycle (state, position, tension) is in one frame
per drive; the mode and torque actual (for monitoring and motor_states
effort) come every N-th cycle. Velocity is not mapped: the bridge differences
positions sampled at successive SYNCs. docs/hardware.md has the frames and
bits this saves.
"""

from dataclasses import dataclass
import struct
from typing import Tuple

from . import cia402 as ds

RX, TX = 'rx', 'tx'
_CODES = {(8, True): 'b', (8, False): 'B', (16, True): 'h', (16, False): 'H',
          (32, True): 'i', (32, False): 'I'}


@dataclass(frozen=True)
class Entry:
    """One mapped object: index, subindex, size [bits], signedness, short name."""

    index: int
    subindex: int
    bits: int
    signed: bool
    name: str

    @property
    def mapping(self) -> int:
        """The UNSIGNED32 a PDO mapping parameter holds: index << 16 | sub << 8 | bits."""
        return self.index << 16 | self.subindex << 8 | self.bits

    @property
    def code(self) -> str:
        return _CODES[(self.bits, self.signed)]


CONTROLWORD = Entry(ds.CONTROLWORD, 0, 16, False, 'controlword')
TARGET_POSITION = Entry(ds.TARGET_POSITION, 0, 32, True, 'target_position')
TARGET_TORQUE = Entry(ds.TARGET_TORQUE, 0, 16, True, 'target_torque')
MODE = Entry(ds.MODES_OF_OPERATION, 0, 8, True, 'mode')
STATUSWORD = Entry(ds.STATUSWORD, 0, 16, False, 'statusword')
POSITION = Entry(ds.POSITION_ACTUAL, 0, 32, True, 'position')
TORQUE = Entry(ds.TORQUE_ACTUAL, 0, 16, True, 'torque')
MODE_DISPLAY = Entry(ds.MODES_OF_OPERATION_DISPLAY, 0, 8, True, 'mode_display')
JOINT_ENCODER = Entry(ds.ADDITIONAL_POSITION_ACTUAL, 1, 32, True, 'joint_position')


def tension_entry(index: int, subindex: int = 0) -> Entry:
    """The tension sensor's input object (INTEGER16), wherever the drive has it."""
    return Entry(index, subindex, 16, True, 'tension')


def parse_mapping(value: int):
    """(index, subindex, bits) of a PDO mapping parameter value."""
    return value >> 16, (value >> 8) & 0xFF, value & 0xFF


@dataclass(frozen=True)
class PdoLayout:
    """One PDO: receive (rx, master -> drive) or transmit (tx), number 1-4, its entries."""

    kind: str
    number: int
    entries: Tuple[Entry, ...]
    transmission_type: int = 1

    def __post_init__(self):
        if self.kind not in (RX, TX) or not 1 <= self.number <= 4:
            raise ValueError(f'PDO kind rx/tx and number 1-4, got {self.kind} {self.number}')
        if sum(e.bits for e in self.entries) > 64:
            raise ValueError(f'{self.name}: {sum(e.bits for e in self.entries)} bits > 64')
        object.__setattr__(self, '_struct',
                           struct.Struct('<' + ''.join(e.code for e in self.entries)))

    @property
    def name(self) -> str:
        return f'{"R" if self.kind == RX else "T"}PDO{self.number}'

    @property
    def comm_index(self) -> int:
        return (0x1400 if self.kind == RX else 0x1800) + self.number - 1

    @property
    def map_index(self) -> int:
        return (0x1600 if self.kind == RX else 0x1A00) + self.number - 1

    def cob_id(self, node_id: int) -> int:
        """The predefined connection set COB-ID of this PDO for a node."""
        base = 0x200 if self.kind == RX else 0x180
        return base + 0x100 * (self.number - 1) + node_id

    @property
    def size(self) -> int:
        """Bytes in the frame."""
        return self._struct.size

    @property
    def names(self) -> Tuple[str, ...]:
        return tuple(e.name for e in self.entries)

    def pack(self, *values) -> bytes:
        """The frame data for one value per entry (ints, in entry order)."""
        return self._struct.pack(*values)

    def unpack(self, data) -> tuple:
        """The values in a frame; ValueError if its length is not this layout's."""
        if len(data) != self._struct.size:
            raise ValueError(f'{self.name}: {len(data)} bytes, the mapping has '
                             f'{self._struct.size}')
        return self._struct.unpack(bytes(data))


@dataclass(frozen=True)
class DriveLayout:
    """The PDOs the bridge maps on one drive (tpdo3 only with a joint encoder)."""

    rpdo1: PdoLayout
    rpdo2: PdoLayout
    tpdo1: PdoLayout
    tpdo2: PdoLayout
    tpdo3: PdoLayout = None

    @property
    def all(self):
        return tuple(p for p in (self.rpdo1, self.rpdo2, self.tpdo1, self.tpdo2, self.tpdo3)
                     if p is not None)

    @property
    def transmitted(self):
        return tuple(p for p in (self.tpdo1, self.tpdo2, self.tpdo3) if p is not None)

    @property
    def every_cycle(self):
        """The TPDO numbers a complete cycle has from this drive."""
        return frozenset(p.number for p in self.transmitted if p.transmission_type <= 1)

    def field(self, name: str):
        """(TPDO number, position in its values) of a transmitted field, or None."""
        for pdo in self.transmitted:
            if name in pdo.names:
                return pdo.number, pdo.names.index(name)
        return None


def drive_layout(tension: Entry = None, joint_encoder: bool = False,
                 status_divider: int = 10) -> DriveLayout:
    """The bridge's mapping for one drive: with its tension input and/or joint encoder;
    TPDO2 (mode display, torque actual) every ``status_divider``-th SYNC."""
    tx1 = [STATUSWORD, POSITION] + ([tension] if tension is not None else [])
    return DriveLayout(
        rpdo1=PdoLayout(RX, 1, (CONTROLWORD, TARGET_POSITION, TARGET_TORQUE)),
        rpdo2=PdoLayout(RX, 2, (MODE,)),
        tpdo1=PdoLayout(TX, 1, tuple(tx1)),
        tpdo2=PdoLayout(TX, 2, (MODE_DISPLAY, TORQUE), transmission_type=status_divider),
        tpdo3=PdoLayout(TX, 3, (JOINT_ENCODER,)) if joint_encoder else None,
    )


# --- the bus-load budget (docs/hardware.md) --------------------------------------

def frame_bits(data_bytes: int, worst_case_stuffing: bool = True) -> int:
    """Bits on the wire of a CAN 2.0A data frame (11-bit id) with ``data_bytes`` bytes.

    44 bits of frame + 3 of interframe space + 8 per byte; bit stuffing adds at
    most one bit per 4 of the 34 + 8 n stuffed bits (SOF to CRC).
    """
    bits = 47 + 8 * data_bytes
    if worst_case_stuffing:
        bits += (34 + 8 * data_bytes - 1) // 4
    return bits


def cycle_frames(layouts, sync=True):
    """[(label, data bytes, frames per cycle)] of one SYNC cycle for these drive layouts
    (a TPDO sent every N-th SYNC counts 1/N; RPDO2 only goes out on a mode change)."""
    frames = [(f'RPDO1 drive {i}', lay.rpdo1.size, 1.0) for i, lay in enumerate(layouts)]
    if sync:
        frames.append(('SYNC', 0, 1.0))
    for i, lay in enumerate(layouts):
        for p in lay.transmitted:
            frames.append((f'{p.name} drive {i}', p.size, 1.0 / max(p.transmission_type, 1)))
    return frames


def bus_load(layouts, rate_hz: float, bitrate: float = 1e6, worst_case_stuffing=True,
             per_second=()) -> dict:
    """Frames and bits per cycle (averaged) and the bus load fraction at ``rate_hz``;
    ``per_second``: [(data bytes, frames/s)] of non-cyclic traffic (heartbeats)."""
    frames = cycle_frames(layouts)
    bits = sum(share * frame_bits(n, worst_case_stuffing) for _, n, share in frames)
    extra = sum(rate * frame_bits(n, worst_case_stuffing) for n, rate in per_second)
    return {'frames_per_cycle': sum(share for _, _, share in frames), 'bits_per_cycle': bits,
            'load': (bits * rate_hz + extra) / bitrate,
            'cycle_time_us': bits / bitrate * 1e6}

"""Drive units <-> SI for one axis (pure, no rclpy).

Position: an incremental encoder with ``lines`` lines per revolution, read in
x4 quadrature (4 counts per line), on the motor shaft (before the gearbox,
``gear_ratio`` motor turns per output turn) or on the output shaft. The suite's
motor angle theta is the gearbox *output* angle, so

    counts_per_rad = 4 lines (gear_ratio if on the motor else 1) / (2 pi)
    theta = direction (counts - zero_counts) / counts_per_rad

``direction`` (+1 / -1) says whether a positive count is a positive theta;
``zero_counts`` is the count at theta = 0 (found at configure: zeroing).

Torque: CiA 402 sends torque in per mille of the motor's rated torque
(0x6076, at the motor shaft). At the output shaft

    tau = direction * per_mille / 1000 * rated_torque * gear_ratio * gear_efficiency

Tension: a force sensor read as a raw integer (e.g. millivolts of an analog
input): F = (raw - offset) * newton_per_unit.
"""

from dataclasses import dataclass, replace
import math

INT16 = (-(1 << 15), (1 << 15) - 1)
INT32 = (-(1 << 31), (1 << 31) - 1)
MOUNTS = ('motor', 'output')


def counts_per_rad(lines: int, mount: str, gear_ratio: float) -> float:
    """Encoder counts per radian of the output shaft (x4 quadrature)."""
    if mount not in MOUNTS:
        raise ValueError(f'encoder mount must be one of {MOUNTS}, got {mount!r}')
    if lines <= 0 or gear_ratio <= 0:
        raise ValueError('encoder lines and gear ratio must be > 0')
    return 4.0 * lines * (gear_ratio if mount == 'motor' else 1.0) / (2.0 * math.pi)


def _clamp_int(value: float, bounds) -> int:
    lo, hi = bounds
    return int(min(max(round(value), lo), hi))


@dataclass(frozen=True)
class AxisScaling:
    """counts <-> rad and per mille <-> N m for one drive (output-shaft SI units)."""

    counts_per_rad: float            # counts per output rad
    direction: int = 1               # +1 or -1
    zero_counts: int = 0             # counts at theta = 0
    torque_per_permille: float = 1e-3   # N m at the output per 1 per mille

    def __post_init__(self):
        if self.direction not in (1, -1):
            raise ValueError(f'direction must be +1 or -1, got {self.direction!r}')
        if not (self.counts_per_rad > 0 and self.torque_per_permille > 0):
            raise ValueError('counts_per_rad and torque_per_permille must be > 0')

    @classmethod
    def from_rig(cls, lines, mount, gear_ratio, direction=1, zero_counts=0,
                 rated_torque=0.09, gear_efficiency=1.0):
        """From the encoder, gearbox and motor data (rated torque [N m] at the motor)."""
        if not (rated_torque > 0 and 0 < gear_efficiency <= 1):
            raise ValueError('rated torque must be > 0 and gear efficiency in (0, 1]')
        return cls(counts_per_rad(lines, mount, gear_ratio), int(direction), int(zero_counts),
                   rated_torque * gear_ratio * gear_efficiency / 1000.0)

    # position
    def position(self, counts: int) -> float:
        """theta [rad] of a position count."""
        return self.direction * (counts - self.zero_counts) / self.counts_per_rad

    def counts(self, position: float) -> int:
        """The count [INT32] at theta = position [rad] (rounded, saturated)."""
        return _clamp_int(self.zero_counts + self.direction * position * self.counts_per_rad,
                          INT32)

    def velocity(self, counts_per_second: float) -> float:
        """theta' [rad/s] of a count rate."""
        return self.direction * counts_per_second / self.counts_per_rad

    def position_limits(self, low: float, high: float):
        """(min, max) counts of the theta interval [low, high] rad (ordered for 0x607D)."""
        a, b = self.counts(low), self.counts(high)
        return (a, b) if a <= b else (b, a)

    def zeroed(self, counts_now: int, position_now: float) -> 'AxisScaling':
        """The same scaling with zero_counts such that counts_now reads position_now."""
        zero = round(counts_now - self.direction * position_now * self.counts_per_rad)
        return replace(self, zero_counts=int(zero))

    # torque
    def torque(self, permille: int) -> float:
        """Output-shaft torque [N m] of a per mille value."""
        return self.direction * permille * self.torque_per_permille

    def permille(self, torque: float) -> int:
        """The per mille value [INT16] of an output-shaft torque [N m] (rounded, saturated)."""
        return _clamp_int(self.direction * torque / self.torque_per_permille, INT16)

    def permille_magnitude(self, torque: float) -> int:
        """|torque| in per mille, rounded down (for limits: never above the torque given)."""
        return int(min(abs(torque) / self.torque_per_permille + 1e-9, INT16[1]))


@dataclass(frozen=True)
class TensionScaling:
    """Raw sensor value -> tendon tension [N]: F = (raw - offset) * newton_per_unit."""

    newton_per_unit: float = 0.01
    offset: float = 0.0

    def tension(self, raw: int) -> float:
        return (raw - self.offset) * self.newton_per_unit

    def raw(self, tension: float) -> int:
        """The INT16 reading of a tension [N] (what the sensor's drive input shows)."""
        return _clamp_int(tension / self.newton_per_unit + self.offset, INT16)

"""What the bridge knows about each drive, and one cycle's measurement (pure)."""

from dataclasses import dataclass, field
import math
from typing import NamedTuple, Optional, Tuple

from . import cia402 as ds
from .cia402 import State


class Measurement(NamedTuple):
    """One cycle of the rig, in the suite's units (motors order, then joints order)."""

    stamp_ns: int
    theta: Tuple[float, ...]          # rad
    theta_dot: Tuple[float, ...]      # rad/s
    torque: Tuple[float, ...]         # N m at the output
    tension: Tuple[float, ...]        # N
    q: Tuple[float, ...]              # rad
    q_dot: Tuple[float, ...]          # rad/s
    tau_e: Tuple[float, ...]          # N m
    stiffness: Tuple[float, ...]      # N m/rad
    observable: Tuple[bool, ...]      # q known (tensions: a taut tendon per joint)


@dataclass
class Drive:
    """What the bridge knows about one drive (from its replies) and sends to it."""

    motor: str
    node_id: int
    state: Optional[State] = None
    statusword: int = 0
    mode_display: int = 0
    counts: int = 0
    torque_permille: int = 0
    tension_raw: int = 0
    joint_counts: int = 0
    got: set = field(default_factory=set)        # TPDO numbers received this cycle
    controlword: int = 0
    mode: int = ds.MODE_CSP                      # the mode the bridge wants
    mode_sent: int = 0                           # the last mode sent, and when (cycle)
    mode_sent_cycle: int = -1000
    mode_mismatch: int = 0
    target: Optional[float] = None               # rad, CSP target in force
    target_rate: float = 0.0                     # rad/s, its rate (position mode)
    holding: bool = True
    hold_reported: bool = False                  # a stale-command hold was announced
    late: bool = False                           # its command older than INPUT_LATE_S
    at_limit: Optional[float] = None             # effort mode: held at this limit [rad]
    setpoint: Optional[float] = None             # rad, last good position setpoint
    setpoint_at: float = -math.inf
    effort: Optional[float] = None               # N m, last good torque command
    effort_at: float = -math.inf
    effort_cycle: int = -1000                    # the cycle of the state it answers
    error_code: int = 0                          # last EMCY / 0x603F
    nmt_state: Optional[int] = None
    heartbeat_at: Optional[float] = None
    missed_total: int = 0

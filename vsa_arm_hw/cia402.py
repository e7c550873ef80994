"""CiA 402 drive profile definitions (pure, no rclpy, no bus).

One source for both sides of the bus: the bridge decodes statuswords and
chooses controlwords with these, the simulated drive (vsa_arm_sim.cia402_drive)
runs the same power state machine.

Power state machine (CiA 402-2, section "PDS FSA"): states, the statusword
bit patterns that show them, the controlword commands and the numbered
transitions between them. A command with no transition from a state is
either a *hold* (it keeps the state, e.g. quick stop while quick stop is
active) or *illegal* (e.g. enable operation while switch on disabled: the
drive must first be shut down). ``transition`` tells the three apart; a
drive ignores an illegal command, the simulated one also reports it.

Objects used (index: name, type, unit):
  0x6040 controlword UNSIGNED16      0x6041 statusword UNSIGNED16
  0x6060 modes of operation INT8     0x6061 modes of operation display INT8
  0x6064 position actual INT32 [counts]
  0x6065 following error window UNSIGNED32 [counts]; 0x6066 timeout UNSIGNED16 [ms]
  0x6071 target torque INT16 [per mille of 0x6076]; 0x6077 torque actual INT16 [per mille]
  0x6072 max torque UNSIGNED16 [per mille]; 0x6076 motor rated torque UNSIGNED32 [mN m]
  0x607A target position INT32 [counts]; 0x607D software position limit INT32 x 2 [counts]
  0x605A quick stop option code INT16; 0x6085 quick stop deceleration UNSIGNED32 [counts/s^2]
  0x605E fault reaction option code INT16 (2: stop on the quick stop ramp, then disable)
  0x603F error code UNSIGNED16; 0x6007 abort connection option code INT16
  0x60E4 additional position actual value INT32 [counts] (a second encoder)
"""

import enum

# --- object indices ------------------------------------------------------------

DEVICE_TYPE = 0x1000            # UNSIGNED32; low 16 bits = profile 402
ERROR_REGISTER = 0x1001
COMM_CYCLE_PERIOD = 0x1006      # UNSIGNED32 [us]
HEARTBEAT_CONSUMER = 0x1016     # ARRAY of UNSIGNED32: node id << 16 | time [ms]
HEARTBEAT_PRODUCER = 0x1017     # UNSIGNED16 [ms]
ABORT_CONNECTION_OPTION = 0x6007
ERROR_CODE = 0x603F
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
QUICK_STOP_OPTION = 0x605A
FAULT_REACTION_OPTION = 0x605E  # INT16: 0 disable at once, 2 quick stop ramp then disable
MODES_OF_OPERATION = 0x6060
MODES_OF_OPERATION_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064
FOLLOWING_ERROR_WINDOW = 0x6065
FOLLOWING_ERROR_TIMEOUT = 0x6066
TARGET_TORQUE = 0x6071
MAX_TORQUE = 0x6072
MOTOR_RATED_TORQUE = 0x6076
TORQUE_ACTUAL = 0x6077
TARGET_POSITION = 0x607A
SOFTWARE_POSITION_LIMIT = 0x607D   # sub 1 = min, sub 2 = max
QUICK_STOP_DECELERATION = 0x6085
ADDITIONAL_POSITION_ACTUAL = 0x60E4
SUPPORTED_DRIVE_MODES = 0x6502

PROFILE_402 = 402               # low word of 0x1000 for a CiA 402 drive

# --- modes of operation (0x6060 / 0x6061) ----------------------------------------

MODE_CSP = 8                    # cyclic synchronous position
MODE_CST = 10                   # cyclic synchronous torque
MODE_NAMES = {0: 'none', MODE_CSP: 'cyclic synchronous position',
              MODE_CST: 'cyclic synchronous torque'}
SUPPORTED_MODES_BITS = {MODE_CSP: 1 << 7, MODE_CST: 1 << 9}   # 0x6502 bits

# --- abort connection option code (0x6007) and quick stop option code (0x605A) ----

ABORT_NO_ACTION = 0
ABORT_FAULT = 1
ABORT_DISABLE_VOLTAGE = 2
ABORT_QUICK_STOP = 3
# 0x605A: 2 = quick stop ramp then switch on disabled; 6 = quick stop ramp and
# stay in quick stop active (the motor keeps holding position).
QUICK_STOP_THEN_DISABLE = 2
QUICK_STOP_AND_HOLD = 6
QUICK_STOP_HOLD_CODES = frozenset((5, 6, 7, 8))
FAULT_REACTION_DISABLE = 0
FAULT_REACTION_QUICK_STOP = 2

# --- EMCY error codes (CiA 301 / 402) ----------------------------------------------

EMCY_NO_ERROR = 0x0000
EMCY_GENERIC = 0x1000
EMCY_CURRENT = 0x2310           # continuous over-current
EMCY_HEARTBEAT = 0x8130         # life guard / heartbeat error
EMCY_PDO_LENGTH = 0x8210        # PDO not processed due to length error
EMCY_PDO_LENGTH_EXCEEDED = 0x8220
EMCY_FOLLOWING_ERROR = 0x8611
EMCY_COMMAND_REJECTED = 0xFF01  # device specific: controlword command illegal in this state
EMCY_TEXT = {
    EMCY_NO_ERROR: 'no error / error reset',
    EMCY_GENERIC: 'generic error',
    EMCY_CURRENT: 'continuous over-current',
    EMCY_HEARTBEAT: 'heartbeat of the host lost (communication loss)',
    EMCY_PDO_LENGTH: 'PDO not processed: length error',
    EMCY_PDO_LENGTH_EXCEEDED: 'PDO length exceeded',
    EMCY_FOLLOWING_ERROR: 'following error',
    EMCY_COMMAND_REJECTED: 'controlword command not allowed in this state',
}


def emcy_text(code: int) -> str:
    """A readable name of an EMCY / 0x603F error code."""
    if code in EMCY_TEXT:
        return EMCY_TEXT[code]
    groups = ((0xF000, 0x2000, 'current'), (0xF000, 0x3000, 'voltage'),
              (0xF000, 0x4000, 'temperature'), (0xFF00, 0x5000, 'device hardware'),
              (0xF000, 0x6000, 'device software'), (0xFF00, 0x7000, 'additional modules'),
              (0xF000, 0x8000, 'monitoring'), (0xFF00, 0x9000, 'external error'),
              (0xFF00, 0xFF00, 'device specific'))
    for mask, value, text in groups:
        if code & mask == value:
            return text
    return 'unknown'


# --- SDO abort codes (CiA 301) ----------------------------------------------------

SDO_ABORT_READ_ONLY = 0x06010002
SDO_ABORT_NOT_IN_OD = 0x06020000
SDO_ABORT_NOT_MAPPABLE = 0x06040041
SDO_ABORT_PDO_TOO_LONG = 0x06040042
SDO_ABORT_INCOMPATIBLE = 0x06040043
SDO_ABORT_LENGTH = 0x06070010
SDO_ABORT_VALUE_RANGE = 0x06090030
SDO_ABORT_DEVICE_STATE = 0x08000022


# --- the power state machine --------------------------------------------------------

class State(enum.Enum):
    NOT_READY_TO_SWITCH_ON = 'not ready to switch on'
    SWITCH_ON_DISABLED = 'switch on disabled'
    READY_TO_SWITCH_ON = 'ready to switch on'
    SWITCHED_ON = 'switched on'
    OPERATION_ENABLED = 'operation enabled'
    QUICK_STOP_ACTIVE = 'quick stop active'
    FAULT_REACTION_ACTIVE = 'fault reaction active'
    FAULT = 'fault'


S = State
# Statusword bits
SW_READY_TO_SWITCH_ON = 1 << 0
SW_SWITCHED_ON = 1 << 1
SW_OPERATION_ENABLED = 1 << 2
SW_FAULT = 1 << 3
SW_VOLTAGE_ENABLED = 1 << 4
SW_QUICK_STOP = 1 << 5           # 0 = quick stop active
SW_SWITCH_ON_DISABLED = 1 << 6
SW_WARNING = 1 << 7
SW_REMOTE = 1 << 9
SW_TARGET_REACHED = 1 << 10
SW_INTERNAL_LIMIT = 1 << 11
SW_FOLLOWING_ERROR = 1 << 13     # CSP: following error

# (mask, value, state) in the order CiA 402 lists them.
_STATUS_PATTERNS = (
    (0x4F, 0x00, S.NOT_READY_TO_SWITCH_ON),
    (0x4F, 0x40, S.SWITCH_ON_DISABLED),
    (0x6F, 0x21, S.READY_TO_SWITCH_ON),
    (0x6F, 0x23, S.SWITCHED_ON),
    (0x6F, 0x27, S.OPERATION_ENABLED),
    (0x6F, 0x07, S.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, S.FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, S.FAULT),
)
# The state bits each state shows (plus voltage enabled where power is on).
_STATE_BITS = {
    S.NOT_READY_TO_SWITCH_ON: 0x00,
    S.SWITCH_ON_DISABLED: 0x40,
    S.READY_TO_SWITCH_ON: 0x21 | SW_VOLTAGE_ENABLED,
    S.SWITCHED_ON: 0x23 | SW_VOLTAGE_ENABLED,
    S.OPERATION_ENABLED: 0x27 | SW_VOLTAGE_ENABLED,
    S.QUICK_STOP_ACTIVE: 0x07 | SW_VOLTAGE_ENABLED,
    S.FAULT_REACTION_ACTIVE: 0x0F | SW_VOLTAGE_ENABLED,
    S.FAULT: 0x08,
}


def decode_statusword(statusword: int):
    """The State a statusword shows, or None for a pattern no state has."""
    for mask, value, state in _STATUS_PATTERNS:
        if statusword & mask == value:
            return state
    return None


def encode_statusword(state: State, *, warning=False, target_reached=False,
                      internal_limit=False, following_error=False, remote=True) -> int:
    """The statusword a drive in ``state`` reports, with the given flag bits."""
    word = _STATE_BITS[state]
    for flag, bit in ((warning, SW_WARNING), (target_reached, SW_TARGET_REACHED),
                      (internal_limit, SW_INTERNAL_LIMIT), (remote, SW_REMOTE),
                      (following_error, SW_FOLLOWING_ERROR)):
        if flag:
            word |= bit
    return word


class Command(enum.Enum):
    SHUTDOWN = 'shutdown'
    SWITCH_ON = 'switch on'              # the same bits as disable operation
    DISABLE_VOLTAGE = 'disable voltage'
    QUICK_STOP = 'quick stop'
    ENABLE_OPERATION = 'enable operation'
    FAULT_RESET = 'fault reset'


C = Command
CW_FAULT_RESET = 1 << 7
CW_HALT = 1 << 8
# The controlword the master sends for each command (bits 0-3, 7).
CONTROLWORD_OF = {
    C.SHUTDOWN: 0x0006,
    C.SWITCH_ON: 0x0007,
    C.DISABLE_VOLTAGE: 0x0000,
    C.QUICK_STOP: 0x0002,
    C.ENABLE_OPERATION: 0x000F,
    C.FAULT_RESET: 0x0080,
}
# Bits a drive in CSP/CST evaluates; the rest are reserved (or halt, bit 8).
CONTROLWORD_DEFINED_BITS = 0x008F | CW_HALT


def decode_controlword(controlword: int, previous: int = 0) -> Command:
    """The command of a controlword (bits 0-3; fault reset on a rising bit 7)."""
    if controlword & CW_FAULT_RESET and not previous & CW_FAULT_RESET:
        return C.FAULT_RESET
    if not controlword & 0x2:
        return C.DISABLE_VOLTAGE
    if not controlword & 0x4:
        return C.QUICK_STOP
    if not controlword & 0x1:
        return C.SHUTDOWN
    if not controlword & 0x8:
        return C.SWITCH_ON
    return C.ENABLE_OPERATION


# (state, command) -> (next state, CiA 402 transition number)
TRANSITIONS = {
    (S.SWITCH_ON_DISABLED, C.SHUTDOWN): (S.READY_TO_SWITCH_ON, 2),
    (S.READY_TO_SWITCH_ON, C.SWITCH_ON): (S.SWITCHED_ON, 3),
    (S.READY_TO_SWITCH_ON, C.ENABLE_OPERATION): (S.OPERATION_ENABLED, 3),   # 3 then 4
    (S.SWITCHED_ON, C.ENABLE_OPERATION): (S.OPERATION_ENABLED, 4),
    (S.OPERATION_ENABLED, C.SWITCH_ON): (S.SWITCHED_ON, 5),                 # disable operation
    (S.SWITCHED_ON, C.SHUTDOWN): (S.READY_TO_SWITCH_ON, 6),
    (S.READY_TO_SWITCH_ON, C.DISABLE_VOLTAGE): (S.SWITCH_ON_DISABLED, 7),
    (S.READY_TO_SWITCH_ON, C.QUICK_STOP): (S.SWITCH_ON_DISABLED, 7),
    (S.OPERATION_ENABLED, C.SHUTDOWN): (S.READY_TO_SWITCH_ON, 8),
    (S.OPERATION_ENABLED, C.DISABLE_VOLTAGE): (S.SWITCH_ON_DISABLED, 9),
    (S.SWITCHED_ON, C.DISABLE_VOLTAGE): (S.SWITCH_ON_DISABLED, 10),
    (S.SWITCHED_ON, C.QUICK_STOP): (S.SWITCH_ON_DISABLED, 10),
    (S.OPERATION_ENABLED, C.QUICK_STOP): (S.QUICK_STOP_ACTIVE, 11),
    (S.QUICK_STOP_ACTIVE, C.DISABLE_VOLTAGE): (S.SWITCH_ON_DISABLED, 12),
    (S.FAULT, C.FAULT_RESET): (S.SWITCH_ON_DISABLED, 15),
    (S.QUICK_STOP_ACTIVE, C.ENABLE_OPERATION): (S.OPERATION_ENABLED, 16),
}
# Commands that keep a state (no transition, nothing wrong).
HOLDS = {
    S.SWITCH_ON_DISABLED: {C.DISABLE_VOLTAGE, C.QUICK_STOP, C.FAULT_RESET},
    S.READY_TO_SWITCH_ON: {C.SHUTDOWN, C.FAULT_RESET},
    S.SWITCHED_ON: {C.SWITCH_ON, C.FAULT_RESET},
    S.OPERATION_ENABLED: {C.ENABLE_OPERATION, C.FAULT_RESET},
    S.QUICK_STOP_ACTIVE: {C.QUICK_STOP, C.FAULT_RESET},
    # The drive does not evaluate commands while it has (or reacts to) a fault.
    S.FAULT_REACTION_ACTIVE: set(Command),
    S.FAULT: set(Command) - {C.FAULT_RESET},
    S.NOT_READY_TO_SWITCH_ON: set(Command),
}


def transition(state: State, command: Command, quick_stop_option: int = QUICK_STOP_AND_HOLD):
    """(next state, transition number or 0 for a hold), or None if illegal.

    Transition 16 (quick stop active -> operation enabled) exists only for
    quick stop option codes 5-8, where the drive holds in quick stop.
    """
    if command in HOLDS[state]:
        return state, 0
    step = TRANSITIONS.get((state, command))
    if step is None:
        return None
    if step[1] == 16 and quick_stop_option not in QUICK_STOP_HOLD_CODES:
        return None
    return step


# --- the master's side: which command moves a drive towards a goal ------------------

class Goal(enum.Enum):
    """What the bridge wants a drive to do."""

    HALTED = 'halted'          # quick stopped (holding) or disabled; never enabled
    ENABLED = 'enabled'        # operation enabled
    RESET = 'reset'            # fault reset, then switch on disabled


_TOWARDS = {
    Goal.ENABLED: {
        S.SWITCH_ON_DISABLED: C.SHUTDOWN,
        S.READY_TO_SWITCH_ON: C.SWITCH_ON,
        S.SWITCHED_ON: C.ENABLE_OPERATION,
        S.OPERATION_ENABLED: C.ENABLE_OPERATION,
        S.QUICK_STOP_ACTIVE: C.ENABLE_OPERATION,       # transition 16 (option code 5-8)
        S.FAULT: C.QUICK_STOP,                         # faults are reset only on request
        S.FAULT_REACTION_ACTIVE: C.QUICK_STOP,
        S.NOT_READY_TO_SWITCH_ON: C.QUICK_STOP,
    },
    Goal.HALTED: {state: C.QUICK_STOP for state in State},
    Goal.RESET: {
        S.FAULT: C.FAULT_RESET,
        S.FAULT_REACTION_ACTIVE: C.QUICK_STOP,         # bit 7 low: the next reset is an edge
        **{s: C.QUICK_STOP for s in (S.SWITCH_ON_DISABLED, S.READY_TO_SWITCH_ON,
                                     S.SWITCHED_ON, S.OPERATION_ENABLED,
                                     S.QUICK_STOP_ACTIVE, S.NOT_READY_TO_SWITCH_ON)},
    },
}


def command_towards(state: State, goal: Goal, previous_controlword: int = 0) -> int:
    """The controlword that moves a drive in ``state`` one legal step towards ``goal``.

    Every word returned is a legal transition or a hold in ``state``. A fault
    reset needs a rising edge of bit 7: after a word with bit 7 set, a word with
    it low (quick stop, ignored in fault) comes first, so a drive that stays in
    fault sees a new reset edge every second cycle.
    """
    if state is None:
        return CONTROLWORD_OF[C.QUICK_STOP]
    command = _TOWARDS[goal][state]
    if command is C.FAULT_RESET and previous_controlword & CW_FAULT_RESET:
        command = C.QUICK_STOP
    return CONTROLWORD_OF[command]


def is_enabled(state) -> bool:
    return state is S.OPERATION_ENABLED


def is_faulted(state) -> bool:
    return state in (S.FAULT, S.FAULT_REACTION_ACTIVE)


def is_halted(state) -> bool:
    """Quick stopped (holding) or without power to the motor: not following commands."""
    return state is not None and state is not S.OPERATION_ENABLED

"""The hardware bridge's parameters: one schema (pure, no rclpy) and the config it yields.

``BRIDGE_SCHEMA`` (with the arm model under ``model.``) is what the node
declares and validates against (vsa_arm_control.ros_parameters);
``bridge_config(values)`` turns a validated set into the ``BridgeConfig`` the
pure bridge core and the bus runner take. Values marked ASSUMPTION in
config/hardware.yaml are the rig's, to be checked on the bench.
"""

from dataclasses import dataclass
import math
from typing import Optional, Tuple

from vsa_arm_control.model import ArmParams, JOINTS, MOTORS, MODEL_SCHEMA, arm_params_from
from vsa_arm_control.parameters import Param, Schema

from . import cia402 as ds
from .bus import INTERFACES
from .pdo import Entry, tension_entry
from .scaling import AxisScaling, MOUNTS, TensionScaling, counts_per_rad

COMMAND_MODES = ('position', 'effort')
ZEROING_MODES = ('pose', 'offsets', 'tension')
JOINT_ANGLE_SOURCES = ('tension', 'joint_encoder')
TENSION_SOURCES = ('sensor', 'model')
DRIVE_REACTIONS = {'quick_stop': ds.ABORT_QUICK_STOP, 'fault': ds.ABORT_FAULT,
                   'disable_voltage': ds.ABORT_DISABLE_VOLTAGE}
AUTOSTART = ('none', 'configure', 'activate')


def bus_params(interface='socketcan', channel='can0', port=0):
    """The bus.* parameters (shared with drive_sim)."""
    return [
        Param('bus.interface', interface, 'python-can interface: socketcan on the rig, '
              'udp_multicast between processes, virtual inside one', choices=INTERFACES,
              read_only=True),
        Param('bus.channel', channel, 'CAN channel (socketcan: can0; udp_multicast: a '
              'multicast group; virtual: any name)', read_only=True),
        Param('bus.port', port, 'UDP port of udp_multicast (0 = python-can default)',
              low=0, high=65535, read_only=True),
        Param('bus.bitrate', 1_000_000, 'CAN bit rate (socketcan: set on the link)', 'bit/s',
              low=10_000, high=1_000_000, read_only=True),
    ]


def _motor_params():
    out = []
    for i, m in enumerate(MOTORS):
        out += [Param(f'{m}.node_id', i + 1, f'CANopen node id of the {m} drive',
                      low=1, high=127, read_only=True),
                Param(f'{m}.direction', 1, f'+1 if a positive count is a positive {m} '
                      'angle, -1 if the encoder counts the other way', low=-1, high=1,
                      read_only=True),
                Param(f'{m}.zero_offset', 0, f'count of the {m} encoder at theta = 0 '
                      '(zeroing.mode = offsets)', 'counts', read_only=True)]
    for j in JOINTS:
        out.append(Param(f'{j}.joint_encoder_direction', 1, f'+1 if a positive count of '
                         f'the {j} joint encoder is a positive q', low=-1, high=1,
                         read_only=True))
    return out


def _params():
    ro = dict(read_only=True)
    return bus_params() + [
        Param('host_node_id', 127, 'node id of the bridge: its heartbeat (0x700 + id) is '
              'what the drives watch', low=1, high=127, **ro),
        Param('rate', 500.0, 'SYNC rate (one PDO exchange per cycle); four drives fit one '
              '1 Mbit/s bus up to 500 Hz (docs/hardware.md)', 'Hz', low=10.0, high=500.0, **ro),
        Param('status_divider', 10, 'TPDO2 (mode display, torque actual) every N-th SYNC; the '
              'state, position and tension come every SYNC', low=1, high=240, **ro),
        Param('command_mode', 'position', 'position: CSP (mode 8), forwards motor_setpoint; '
              'effort: CST (mode 10), forwards motor_command', choices=COMMAND_MODES, **ro),
        Param('command_timeout', 0.1, 'a command older than this -> hold position', 's',
              low=0.005, high=10.0),
        Param('effort_max_age_cycles', 3, 'effort mode: a motor_command answering a '
              'motor_states older than this many cycles (or none of ours) is stale: hold '
              'position; 0 = judge by command_timeout only', low=0, high=1000),
        Param('watchdog.max_missed_cycles', 3, 'consecutive cycles without every reply -> '
              'quick stop and report', low=1, high=10000),
        Param('heartbeat.period', 0.005, 'period of the bridge heartbeat', 's',
              low=0.001, high=1.0, **ro),
        Param('heartbeat.consumer_time', 0.015, 'drive-side timeout on the bridge heartbeat '
              '(0x1016), then the drive_reaction', 's', low=0.002, high=60.0, **ro),
        Param('heartbeat.drive_period', 0.1, 'heartbeat period of each drive (0x1017)', 's',
              low=0.01, high=10.0, **ro),
        Param('drive_reaction', 'quick_stop', 'what a drive does on communication loss '
              '(0x6007)', choices=tuple(DRIVE_REACTIONS), **ro),
        Param('quick_stop.hold', True, 'true: after a quick stop the drive keeps holding '
              'position (0x605A = 6); false: it then disables (2), the arm is free', **ro),
        Param('quick_stop.deceleration', 20.0, 'quick stop deceleration (0x6085)', 'rad/s^2',
              low=0.1, high=1e4, low_open=False, **ro),
        Param('enable_timeout', 0.5, 'time the drives get to enable on activate', 's',
              low=0.01, high=10.0),
        Param('boot_timeout', 5.0, 'configure: time the drives get to send their boot-up '
              'after the NMT reset', 's', low=0.1, high=60.0),
        Param('encoder.lines', 1000, 'encoder lines per revolution (read x4)', low=1,
              high=1 << 20, **ro),
        Param('encoder.mount', 'motor', 'encoder on the motor shaft (before the gearbox) or '
              'the output shaft', choices=MOUNTS, **ro),
        Param('torque.rated', 0.09, 'motor rated torque at the motor shaft (0x6076)', 'N m',
              low=1e-4, high=100.0, **ro),
        Param('torque.gear_efficiency', 0.7, 'gearbox efficiency: output torque = efficiency '
              'x ratio x motor torque', low=0.01, high=1.0, **ro),
        Param('torque.check_rated', True, 'refuse to configure when a drive reports another '
              '0x6076 (the per mille scaling would be wrong)', **ro),
        Param('zeroing.mode', 'pose', 'pose: the rig stands at zeroing.* at configure; '
              'offsets: <motor>.zero_offset; tension: theta from the measured tensions',
              choices=ZEROING_MODES, **ro),
        Param('zeroing.motor_positions', [0.0, 0.0, 0.0, 0.0], 'theta of each motor at '
              'configure (zeroing.mode = pose)', 'rad', length=4, low=-10.0, high=10.0, **ro),
        Param('zeroing.joint_positions', [0.0, 0.0], 'q at configure (joint encoder zero, and '
              'the q tension zeroing assumes)', 'rad', length=2, low=-math.pi, high=math.pi,
              **ro),
        Param('zeroing.min_tension', 3.0, 'tension zeroing needs at least this on every '
              'tendon', 'N', low=0.0, high=1e4, **ro),
        Param('limits.position_min', -4.5, 'lowest motor angle (target clamp, 0x607D)', 'rad',
              low=-100.0, high=100.0, **ro),
        Param('limits.position_max', 6.0, 'highest motor angle (target clamp, 0x607D)', 'rad',
              low=-100.0, high=100.0, **ro),
        Param('limits.torque', 6.0, 'motor torque limit at the output (clamp, 0x6072)', 'N m',
              low=0.0, high=100.0, low_open=True, **ro),
        Param('limits.velocity', 8.0, 'position mode: fastest target motion', 'rad/s',
              low=0.01, high=100.0, **ro),
        Param('limits.acceleration', 40.0, 'position mode: largest target acceleration '
              '(6 N m / 0.0626 kg m^2 = 96 rad/s^2 less the spring loads)', 'rad/s^2',
              low=0.1, high=1e4, **ro),
        Param('limits.following_error', 0.2, 'CSP following error window (0x6065)', 'rad',
              low=1e-4, high=10.0, **ro),
        Param('limits.following_error_timeout', 0.05, 'CSP following error time (0x6066)', 's',
              low=0.0, high=60.0, **ro),
        Param('joint_angle_source', 'tension', 'q from the tensions and motor angles (via the '
              'spring model) or from joint encoders', choices=JOINT_ANGLE_SOURCES, **ro),
        Param('tension_source', 'sensor', 'F from the tension sensors, or from motor angles '
              'and q (needs joint encoders)', choices=TENSION_SOURCES, **ro),
        Param('tension.object_index', 0x2200, 'drive object the tension sensor is read from '
              '(INTEGER16)', low=0x2000, high=0x6FFF, **ro),
        Param('tension.object_subindex', 0, 'its subindex', low=0, high=255, **ro),
        Param('tension.newton_per_unit', [0.01, 0.01, 0.01, 0.01], 'sensor scale per motor',
              'N', length=4, low=1e-6, high=1e3, **ro),
        Param('tension.offsets', [0.0, 0.0, 0.0, 0.0], 'sensor reading at zero tension per '
              'motor', 'units', length=4, low=-32768.0, high=32767.0, **ro),
        Param('joint_encoder.lines', 1000, 'joint encoder lines per revolution (read x4, on '
              '0x60E4:01 of the joint\'s m1 drive)', low=1, high=1 << 20, **ro),
        Param('velocity_filter_tau', 0.0, 'first-order filter on the differenced motor '
              'velocities (0 = none: the encoders resolve 16 urad; a lag here is phase lag in '
              'the PIDs\' D term)', 's', low=0.0, high=1.0),
        Param('joint_velocity_filter_tau', 0.03, 'first-order filter on the differenced joint '
              'velocities (q from tensions is noisy at low tension; the decoupler\'s damping '
              'injection reads q\')', 's', low=0.0, high=1.0),
        Param('autostart', 'none', 'lifecycle transitions the node makes by itself at start',
              choices=AUTOSTART, **ro),
    ] + _motor_params()


def _checks(values):
    errors = []
    ids = [values[f'{m}.node_id'] for m in MOTORS]
    if len(set(ids)) != 4 or values['host_node_id'] in ids:
        errors.append(f'node ids must be distinct and differ from host_node_id: {ids}, '
                      f'host {values["host_node_id"]}')
    for name in [f'{m}.direction' for m in MOTORS] + [f'{j}.joint_encoder_direction'
                                                      for j in JOINTS]:
        if values[name] == 0:
            errors.append(f'{name}: must be +1 or -1')
    if values['limits.position_min'] >= values['limits.position_max']:
        errors.append('limits.position_min must be below limits.position_max')
    if values['heartbeat.consumer_time'] < 2.0 * values['heartbeat.period']:
        errors.append('heartbeat.consumer_time must be >= 2 x heartbeat.period')
    if values['joint_angle_source'] == 'tension' and values['tension_source'] != 'sensor':
        errors.append('joint_angle_source tension needs tension_source sensor')
    if values['zeroing.mode'] == 'tension' and values['tension_source'] != 'sensor':
        errors.append('zeroing.mode tension needs tension_source sensor')
    limit = values.get('model.actuator.motor_torque_limit')
    if limit is not None and values['limits.torque'] > limit:
        errors.append(f'limits.torque {values["limits.torque"]} N m exceeds the motor '
                      f'torque limit {limit} N m')
    return errors


#: The bridge node's parameters (one schema; the model under ``model.``).
BRIDGE_SCHEMA = Schema(_params(), [_checks]) + MODEL_SCHEMA.prefixed('model.')


@dataclass(frozen=True)
class BridgeConfig:
    """Everything the bridge core and the bus runner need, in SI units."""

    model: ArmParams
    node_ids: Tuple[int, ...]
    axes: Tuple[AxisScaling, ...]               # before zeroing (zero offsets from params)
    joint_axes: Tuple[Optional[AxisScaling], ...]
    tensions: Tuple[TensionScaling, ...]
    tension_object: Optional[Entry]
    values: dict                                 # the validated parameter set
    rate: float
    command_mode: str
    command_timeout: float
    max_missed_cycles: int
    joint_angle_source: str
    tension_source: str
    position_limits: Tuple[float, float]
    torque_limit: float
    velocity_limit: float
    acceleration_limit: float
    velocity_filter_tau: float
    joint_velocity_filter_tau: float

    @property
    def period(self) -> float:
        return 1.0 / self.rate


def bridge_config(values: dict) -> BridgeConfig:
    """The BridgeConfig of a validated parameter set (raises ValueError on problems)."""
    problems = BRIDGE_SCHEMA.validate(values)
    if problems:
        raise ValueError('; '.join(problems))
    model = arm_params_from(values, 'model.')
    gear = model.actuator.gear_ratio
    axes = tuple(AxisScaling.from_rig(values['encoder.lines'], values['encoder.mount'], gear,
                                      values[f'{m}.direction'], values[f'{m}.zero_offset'],
                                      values['torque.rated'], values['torque.gear_efficiency'])
                 for m in MOTORS)
    use_joint = values['joint_angle_source'] == 'joint_encoder'
    joint_axes = tuple(
        AxisScaling(counts_per_rad(values['joint_encoder.lines'], 'output', 1.0),
                    values[f'{JOINTS[i // 2]}.joint_encoder_direction'])
        if use_joint and i % 2 == 0 else None for i in range(4))
    use_sensor = values['tension_source'] == 'sensor'
    return BridgeConfig(
        model=model, node_ids=tuple(values[f'{m}.node_id'] for m in MOTORS), axes=axes,
        joint_axes=joint_axes,
        tensions=tuple(TensionScaling(s, o) for s, o in zip(values['tension.newton_per_unit'],
                                                            values['tension.offsets'])),
        tension_object=tension_entry(values['tension.object_index'],
                                     values['tension.object_subindex']) if use_sensor else None,
        values=dict(values), rate=values['rate'], command_mode=values['command_mode'],
        command_timeout=values['command_timeout'],
        max_missed_cycles=values['watchdog.max_missed_cycles'],
        joint_angle_source=values['joint_angle_source'],
        tension_source=values['tension_source'],
        position_limits=(values['limits.position_min'], values['limits.position_max']),
        torque_limit=values['limits.torque'], velocity_limit=values['limits.velocity'],
        acceleration_limit=values['limits.acceleration'],
        velocity_filter_tau=values['velocity_filter_tau'],
        joint_velocity_filter_tau=values['joint_velocity_filter_tau'])


def default_values(**overrides) -> dict:
    """The schema defaults with dotted-name overrides (tests, tools)."""
    values = BRIDGE_SCHEMA.defaults()
    unknown = set(overrides) - set(values)
    if unknown:
        raise KeyError(f'unknown bridge parameters {sorted(unknown)}')
    values.update(overrides)
    return values


def drive_settings(config: BridgeConfig, axis: AxisScaling):
    """[(index, subindex, value)] the bridge writes to a drive at configure (in drive
    units, through its zeroed ``axis``): limits, reactions, heartbeats, cycle, mode."""
    v, c = config.values, config
    lo, hi = axis.position_limits(*c.position_limits)
    return [
        (ds.SOFTWARE_POSITION_LIMIT, 1, lo), (ds.SOFTWARE_POSITION_LIMIT, 2, hi),
        (ds.MAX_TORQUE, 0, axis.permille_magnitude(c.torque_limit)),
        (ds.FOLLOWING_ERROR_WINDOW, 0, round(v['limits.following_error'] * axis.counts_per_rad)),
        (ds.FOLLOWING_ERROR_TIMEOUT, 0, round(v['limits.following_error_timeout'] * 1e3)),
        (ds.QUICK_STOP_OPTION, 0, ds.QUICK_STOP_AND_HOLD if v['quick_stop.hold']
         else ds.QUICK_STOP_THEN_DISABLE),
        (ds.FAULT_REACTION_OPTION, 0, ds.FAULT_REACTION_QUICK_STOP),
        (ds.QUICK_STOP_DECELERATION, 0, round(v['quick_stop.deceleration'] * axis.counts_per_rad)),
        (ds.ABORT_CONNECTION_OPTION, 0, DRIVE_REACTIONS[v['drive_reaction']]),
        (ds.HEARTBEAT_CONSUMER, 1, v['host_node_id'] << 16 |
         max(1, round(v['heartbeat.consumer_time'] * 1e3))),
        (ds.HEARTBEAT_PRODUCER, 0, round(v['heartbeat.drive_period'] * 1e3)),
        (ds.COMM_CYCLE_PERIOD, 0, round(c.period * 1e6)),
        (ds.MODES_OF_OPERATION, 0, ds.MODE_CSP),
    ]

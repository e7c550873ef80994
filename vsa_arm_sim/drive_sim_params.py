"""drive_sim's parameters (pure): one schema, and the DriveSimConfig it yields.

The simulated drives stand for the rig, so their parameters are the rig's
facts (node ids, encoder wiring, power-on counts, sensor scales), which the
bridge must match through its own config; the fault.* parameters inject
faults at run time.
"""

import math

from vsa_arm_control.model import JOINTS, MODEL_SCHEMA, MOTORS, arm_params_from
from vsa_arm_control.parameters import Param, Schema
from vsa_arm_hw.params import bus_params
from vsa_arm_hw.scaling import MOUNTS, TensionScaling
from .cia402_drive import PositionLoopGains
from .drive_sim import DriveSimConfig, DriveWiring

FAULT_PARAMETERS = ('fault.bus_silence', 'fault.drive_fault', 'fault.drive_fault_code',
                    'fault.open_winding')


def _params():
    ro = dict(read_only=True)
    g = PositionLoopGains()
    out = bus_params('udp_multicast', '239.74.163.2', 43113) + [
        Param('control_period', 0.001, 'drive control loops and plant step', 's',
              low=1e-4, high=0.01, **ro),
        Param('initial.joint_positions', [0.0, 0.0], 'q at start', 'rad', length=2,
              low=-math.pi, high=math.pi, **ro),
        Param('initial.motor_positions', [0.0, 0.0, 0.0, 0.0], 'theta at start', 'rad',
              length=4, low=-10.0, high=10.0, **ro),
        Param('encoder.lines', 1000, 'motor encoder lines per revolution (x4)', low=1,
              high=1 << 20, **ro),
        Param('encoder.mount', 'motor', 'motor or output shaft', choices=MOUNTS, **ro),
        Param('torque.rated', 0.09, 'motor rated torque (0x6076)', 'N m', low=1e-4,
              high=100.0, **ro),
        Param('torque.gear_efficiency', 0.7, 'gearbox efficiency', low=0.01, high=1.0, **ro),
        Param('tension.enabled', True, 'tension sensors wired to the drives', **ro),
        Param('tension.object_index', 0x2200, 'the drives\' input object for them',
              low=0x2000, high=0x6FFF, **ro),
        Param('tension.newton_per_unit', 0.01, 'sensor scale', 'N', low=1e-6, high=1e3, **ro),
        Param('joint_encoder.lines', 0, 'joint encoders on the m1 drives (0 = none)', low=0,
              high=1 << 20, **ro),
        Param('position_loop.p', g.p, 'drive position loop P', 'N m/rad', low=0.0, high=1e5,
              **ro),
        Param('position_loop.i', g.i, 'drive position loop I', 'N m/(rad s)', low=0.0,
              high=1e5, **ro),
        Param('position_loop.d', g.d, 'drive position loop D', 'N m s/rad', low=0.0, high=1e4,
              **ro),
        Param('truth_rate', 100.0, 'rate of ~/joint_states and ~/motor_states (the plant\'s '
              'true state)', 'Hz', low=1.0, high=1000.0, **ro),
        Param('fault.bus_silence', False, 'true: the drives neither send nor hear anything'),
        Param('fault.drive_fault', '', 'set to a motor name: that drive faults (EMCY with '
              'fault.drive_fault_code); set back to "" to re-arm', choices=('',) + MOTORS),
        Param('fault.drive_fault_code', 0x2310, 'error code of an injected drive fault',
              low=0x1000, high=0xFFFF),
        Param('fault.open_winding', [''], 'motors whose winding is open (no torque: the '
              'drive\'s following error trips in CSP)'),
    ]
    for i, m in enumerate(MOTORS):
        out += [Param(f'{m}.node_id', i + 1, f'node id of the {m} drive', low=1, high=127, **ro),
                Param(f'{m}.direction', 1, f'{m} encoder direction', low=-1, high=1, **ro),
                Param(f'{m}.power_on_counts', 0, f'{m} encoder count at start', 'counts', **ro)]
    return out


def _checks(values):
    errors = []
    ids = [values[f'{m}.node_id'] for m in MOTORS]
    if len(set(ids)) != 4:
        errors.append(f'node ids must be distinct: {ids}')
    bad = [m for m in values['fault.open_winding'] if m and m not in MOTORS]
    if bad:
        errors.append(f'fault.open_winding: unknown motors {bad}; expected {list(MOTORS)}')
    if any(values[f'{m}.direction'] == 0 for m in MOTORS):
        errors.append('<motor>.direction must be +1 or -1')
    return errors


DRIVE_SIM_SCHEMA = Schema(_params(), [_checks]) + MODEL_SCHEMA.prefixed('model.')


def drive_sim_config(values: dict) -> DriveSimConfig:
    problems = DRIVE_SIM_SCHEMA.validate(values)
    if problems:
        raise ValueError('; '.join(problems))
    tension = (values['tension.object_index'], 0) if values['tension.enabled'] else None
    wiring = tuple(DriveWiring(
        node_id=values[f'{m}.node_id'], encoder_lines=values['encoder.lines'],
        encoder_mount=values['encoder.mount'], direction=values[f'{m}.direction'],
        power_on_counts=values[f'{m}.power_on_counts'], rated_torque=values['torque.rated'],
        gear_efficiency=values['torque.gear_efficiency'], tension_object=tension,
        tension=TensionScaling(values['tension.newton_per_unit']),
        joint_encoder_lines=values['joint_encoder.lines'] if i % 2 == 0 else 0)
        for i, m in enumerate(MOTORS))
    return DriveSimConfig(
        wiring=wiring, model=arm_params_from(values, 'model.'),
        initial_joint_positions=tuple(values['initial.joint_positions']),
        initial_motor_positions=tuple(values['initial.motor_positions']),
        control_period=values['control_period'],
        gains=PositionLoopGains(p=values['position_loop.p'], i=values['position_loop.i'],
                                d=values['position_loop.d']))


__all__ = ['DRIVE_SIM_SCHEMA', 'FAULT_PARAMETERS', 'drive_sim_config', 'JOINTS']

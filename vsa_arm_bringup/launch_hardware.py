"""The hardware part of ``vsa_arm_launch``: ``--hardware [--simulated-drives]``.

    vsa_arm_launch --hardware                     # the rig: bridge configured, halted
    vsa_arm_launch --hardware --activate          # ... and enabled (the drives hold)
    vsa_arm_launch --hardware --simulated-drives  # drive_sim + bridge, active by itself
    vsa_arm_launch --hardware --command-mode effort --can-channel can1

The nodes come from vsa_arm_hw.launch_specs.hardware_suite (the decoupler and
the estimator, the four PIDs in effort mode only, drive_sim with simulated
drives, the hardware_bridge; no joint_sim), the parameters from the suite's
params file and then config/hardware.yaml (``--hardware-params-file``). The
bridge's ``autostart`` parameter takes it through its lifecycle: to active
with simulated drives, to inactive (configured: drives set up, zeroed and
halted) on the rig unless ``--activate``; from there an operator activates it
with the standard lifecycle service (/vsa_arm/hardware_bridge/change_state).
``--bridge-param`` values go over everything; a ``limits.acceleration`` among
them also becomes the decoupler's ``motor_acceleration_limit`` in position
mode (its damping keeps to what the bridge lets the drive targets do).

Simulated drives run on a udp_multicast bus (a UDP port of the ROS domain) in
their own process, or on a python-can virtual bus in --single-process. They
are up (publishing their truth) before the bridge's process starts ROS, and
stop after it: on Ctrl-C/SIGTERM the bridge quick-stops every drive, waits
for each to report it, and closes the bus.
"""

from dataclasses import replace
import uuid

from vsa_arm_control.config import find_params_file

DRIVES_UP_TIMEOUT = 30.0     # s drive_sim gets to start before the launch fails


class HardwareLaunchError(Exception):
    """The hardware options do not fit together, or the drives did not come up."""


def add_arguments(parser):
    group = parser.add_argument_group('hardware (docs/hardware.md)')
    group.add_argument('--hardware', action='store_true',
                       help='drive the rig through hardware_bridge (CANopen) instead of '
                            'simulating the arm')
    group.add_argument('--simulated-drives', action='store_true',
                       help='with --hardware: simulated CiA 402 drives (drive_sim) on a '
                            'udp_multicast bus (virtual with --single-process)')
    group.add_argument('--command-mode', choices=('position', 'effort'),
                       help='position: the drives close the position loops (CSP); effort: '
                            'the PIDs do (CST) (default: command_mode of the hardware file)')
    group.add_argument('--activate', action='store_true',
                       help='real drives: take the bridge to active (enabled) after configure '
                            '(default: it stops at inactive, the drives halted)')
    group.add_argument('--hardware-params-file',
                       help='params file of the bridge (default: the installed '
                            'config/hardware.yaml)')
    group.add_argument('--can-interface', help='python-can interface (default: the file\'s, '
                       'socketcan)')
    group.add_argument('--can-channel', help='CAN channel, e.g. can0')
    group.add_argument('--can-bitrate', type=int, help='bit/s (socketcan: set on the link)')
    group.add_argument('--bridge-param', action='append', default=[], metavar='NAME:=VALUE',
                       type=bridge_param, help='a hardware_bridge parameter, over every '
                       'params file and the launcher\'s choices (repeatable; VALUE in YAML, '
                       'e.g. watchdog.max_missed_cycles:=1000)')


def bridge_param(text):
    """'NAME:=VALUE' -> (NAME, VALUE parsed as YAML, as ros2 run's -p does), checked
    against the bridge's schema: an unknown name or a value outside the parameter's own
    range or type is a usage error (checks across parameters are the node's, at its
    start); integers given for doubles become doubles."""
    import argparse
    import yaml
    from vsa_arm_hw.params import BRIDGE_SCHEMA
    name, sep, value = text.partition(':=')
    if not (sep and name):
        raise argparse.ArgumentTypeError(f'{text!r}: expected NAME:=VALUE')
    if name not in BRIDGE_SCHEMA:
        raise argparse.ArgumentTypeError(f'{name}: hardware_bridge has no such parameter '
                                         '(docs/parameters.md, hardware_bridge)')
    param, value = BRIDGE_SCHEMA[name], yaml.safe_load(value)
    if param.type == 'double':
        value = _as_float(value)
    elif param.type == 'double_array' and isinstance(value, list):
        value = [_as_float(v) for v in value]
    problem = param.problem(value)
    if problem:
        raise argparse.ArgumentTypeError(problem)
    return name, value


def _as_float(value):
    return float(value) if isinstance(value, int) and not isinstance(value, bool) else value


def check_arguments(args):
    """A reason why the hardware options do not fit together, or None."""
    if not args.hardware:
        extra = [o for o, v in (('--simulated-drives', args.simulated_drives),
                                ('--command-mode', args.command_mode),
                                ('--activate', args.activate),
                                ('--hardware-params-file', args.hardware_params_file),
                                ('--can-interface', args.can_interface),
                                ('--can-channel', args.can_channel),
                                ('--can-bitrate', args.can_bitrate),
                                ('--bridge-param', args.bridge_param)) if v]
        return f'{", ".join(extra)} need --hardware' if extra else None
    if args.lockstep:
        return '--lockstep runs on the simulator\'s clock: not with --hardware'
    if args.simulated_drives and (args.can_interface or args.can_channel or args.can_bitrate):
        return '--can-* choose the rig\'s bus: not with --simulated-drives'
    return None


def file_command_mode(path, default='position'):
    """command_mode of the hardware_bridge section of a params file."""
    import yaml
    with open(path) as f:
        doc = yaml.safe_load(f) or {}
    for key, section in doc.items():
        if str(key).rstrip('/').split('/')[-1] == 'hardware_bridge':
            return (section or {}).get('ros__parameters', {}).get('command_mode', default)
    return default


def hardware_specs(args, layout, domain_id):
    """(NodeSpecs, the hardware params file) of --hardware (see the module docstring)."""
    from vsa_arm_hw.launch_specs import HARDWARE_PARAMS_FILE, hardware_suite
    path = args.hardware_params_file or str(find_params_file(HARDWARE_PARAMS_FILE))
    mode = args.command_mode or file_command_mode(path)
    specs = hardware_suite(simulated_drives=args.simulated_drives, command_mode=mode,
                           activate=True if args.activate else None,
                           interface=args.can_interface, channel=args.can_channel,
                           bitrate=args.can_bitrate, domain_id=domain_id)
    given = dict(args.bridge_param)
    bus = {}
    if args.simulated_drives and layout == 'single':     # one process: no sockets needed
        bus = {'bus.interface': 'virtual', 'bus.channel': f'vsa_arm_{uuid.uuid4().hex}',
               'bus.port': 0}
    # The decoupler's damping keeps to the drives' target acceleration (position mode)
    follow = {'motor_acceleration_limit': float(given['limits.acceleration'])} \
        if mode == 'position' and 'limits.acceleration' in given else {}
    specs = [replace(s, parameters={**s.parameters, **bus, **given})
             if s.name == 'hardware_bridge' else
             replace(s, parameters={**s.parameters, **bus}) if s.name == 'drive_sim' else
             replace(s, parameters={**s.parameters, **follow}) if s.name == 'decoupler' else s
             for s in specs]
    return specs, path


def drives_up(client):
    """drive_sim publishes its truth (it runs: the bridge will find its drives booted)."""
    from sensor_msgs.msg import JointState
    return client.latest('drive_sim/joint_states', JointState) is not None


def release_in_order(running, client, timeout=DRIVES_UP_TIMEOUT):
    """Let the held processes start ROS; one with drive_sim first, and the rest only once
    its drives are up. Raises HardwareLaunchError if they do not come up."""
    where = running.process_of.get('drive_sim')
    if where is None:
        running.release()
        return
    names = list(running.groups)
    for name in names[:names.index(where) + 1]:
        running.release(name)
    if not client.spin_until(lambda: drives_up(client), timeout):
        raise HardwareLaunchError(f'drive_sim did not come up within {timeout:g} s')
    for name in names[names.index(where) + 1:]:
        running.release(name)

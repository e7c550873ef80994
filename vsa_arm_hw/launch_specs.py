"""What ``vsa_arm_launch --hardware [--simulated-drives]`` starts (for the launcher).

    from vsa_arm_hw.launch_specs import hardware_suite, HARDWARE_PARAMS_FILE
    specs = hardware_suite(simulated_drives=True, command_mode='effort')

returns vsa_arm_bringup.suite.NodeSpec entries (name, module, class, parameter
overrides) to start with the params files config/vsa_arm.yaml and then
config/hardware.yaml (``find_params_file(HARDWARE_PARAMS_FILE)``):

* always the decoupler and the hardware_bridge;
* the four motor_pid nodes only in effort mode (in position mode the drives
  close the position loops, CSP);
* drive_sim with --simulated-drives;
* in effort mode the decoupler's motor_acceleration_limit set to 0: the bridge
  shapes no drive targets then (config/hardware.yaml sets it to the bridge's
  limits.acceleration for position mode).

The bridge is told what to do by itself (parameter ``autostart``): with
simulated drives it goes to active; with real drives it stops at inactive
(configured: bus up, drives set up and zeroed, halted) unless
``activate=True``; an operator then activates it with the standard lifecycle
service (``ros2 lifecycle set /vsa_arm/hardware_bridge activate``).

With simulated drives both ends share the machine's CPU with the rest of the
suite, so ``tolerant_timing`` (default on) relaxes the watchdogs from the
rig's 6 ms / 15 ms to 250 ms each way: the bridge's silence watchdog
(125 missed cycles at 500 Hz) allows a host hiccup of the drives' process as
long as the drives' heartbeat consumer allows one of the bridge's; off, the
rig's values apply.
"""

from dataclasses import replace

from vsa_arm_bringup.suite import NodeSpec, control_nodes

HARDWARE_PARAMS_FILE = 'hardware.yaml'
BRIDGE = NodeSpec('hardware_bridge', 'vsa_arm_hw.hardware_bridge_node', 'HardwareBridgeNode')
DRIVE_SIM = NodeSpec('drive_sim', 'vsa_arm_sim.drive_sim_node', 'DriveSimNode')
SIMULATED_BUS = ('udp_multicast', '239.74.163.2', 43113)
TOLERANT_TIMING = {'watchdog.max_missed_cycles': 125, 'heartbeat.consumer_time': 0.25}


def simulated_bus(domain_id: int = 0):
    """(interface, channel, port) for simulated drives: one UDP port per ROS domain,
    so suites on different domains never share a simulated bus."""
    interface, channel, port = SIMULATED_BUS
    return interface, channel, port + 1 + int(domain_id) % 200


def hardware_suite(simulated_drives=False, command_mode='position', activate=None,
                   interface=None, channel=None, bitrate=None, domain_id=0,
                   tolerant_timing=True):
    """The NodeSpecs of the suite on hardware (see the module docstring).

    interface/channel/bitrate override config/hardware.yaml for the real bus;
    with simulated drives the bus is udp_multicast on a port of ``domain_id``.
    """
    if command_mode not in ('position', 'effort'):
        raise ValueError(f'command_mode must be position or effort, got {command_mode!r}')
    activate = simulated_drives if activate is None else bool(activate)
    bridge = {'command_mode': command_mode,
              'autostart': 'activate' if activate else 'configure'}
    specs = [s for s in control_nodes() if command_mode == 'effort' or
             not s.name.endswith('_pid')]
    if command_mode == 'effort':      # the PIDs drive the motors by torque: no shaping
        specs = [replace(s, parameters={**s.parameters, 'motor_acceleration_limit': 0.0})
                 if s.name == 'decoupler' else s for s in specs]
    if simulated_drives:
        interface, channel, port = simulated_bus(domain_id)
        bus = {'bus.interface': interface, 'bus.channel': channel, 'bus.port': port}
        bridge.update(bus)
        if tolerant_timing:
            bridge.update(TOLERANT_TIMING)
        specs.append(NodeSpec(DRIVE_SIM.name, DRIVE_SIM.module, DRIVE_SIM.cls, dict(bus)))
    else:
        for key, value in (('bus.interface', interface), ('bus.channel', channel),
                           ('bus.bitrate', bitrate)):
            if value is not None:
                bridge[key] = value
    specs.append(NodeSpec(BRIDGE.name, BRIDGE.module, BRIDGE.cls, bridge))
    return specs

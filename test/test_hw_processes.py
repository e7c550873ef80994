"""Pins the hardware_bridge as its own process against simulated drives on udp_multicast.

The bridge runs as a console-script-like process (``python -m
vsa_arm_hw.hardware_bridge_node``, autostart activate, position mode, CI timing
as in test/hw_suite.py); the four drives run in this process on a private UDP
port. Across the process boundary: configure -> active (the drives report
operation enabled), motor_setpoint from here moves the simulated motors to the
targets (within 0.01 rad) and the bridge's motor_states agree with the
simulated truth; then SIGTERM of the bridge leaves every drive quick-stopped
(holding, not disabled) and the process exits 0. No frame was refused.

The commands of docs/hardware.md without the launcher: drive_sim and the bridge
as two console-script processes on config/vsa_arm.yaml + config/hardware.yaml
(+ config/bridge_simulated_drives.yaml for the bridge) reach active with every
drive enabled and the bridge's joint_states flowing; the rig's command's
``-p autostart:=configure`` applies (a -p loses to a node section of a later
file when an earlier one has a /** section, so hardware.yaml must not set it).
"""

import os
import signal
import subprocess
import sys
import time

import pytest
import rclpy
from rclpy.context import Context
from sensor_msgs.msg import JointState

from hw_suite import CI_TIMING, HARDWARE_YAML
from polling import wait_for
from vsa_arm_control.config import find_params_file
from vsa_arm_bringup.suite import overrides_file
from vsa_arm_control.model import MOTORS
from vsa_arm_hw.bus import open_bus
from vsa_arm_hw.cia402 import State as S
from vsa_arm_hw.hardware_bridge_node import HardwareBridgeNode
from vsa_arm_sim.drive_sim import DriveSimulator
from vsa_arm_sim.drive_sim_params import DRIVE_SIM_SCHEMA, drive_sim_config

GROUP = '239.74.163.9'


def test_bridge_process_over_udp_multicast_and_sigterm(ros):
    port = 45000 + (os.getpid() * 7 + ros.domain_id) % 10000
    values = dict(DRIVE_SIM_SCHEMA.defaults())
    config = drive_sim_config(values)        # the rig's defaults: hardware.yaml's bridge matches
    sim = DriveSimulator(config, open_bus('udp_multicast', GROUP, port=port)).start()
    params = {'bus.interface': 'udp_multicast', 'bus.channel': GROUP, 'bus.port': port,
              'autostart': 'activate', 'command_mode': 'position', 'elbow_m2.direction': 1,
              **CI_TIMING}
    extra = overrides_file({'hardware_bridge': params}, '/vsa_arm')
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros.domain_id))
    proc = subprocess.Popen(
        [sys.executable, '-m', 'vsa_arm_hw.hardware_bridge_node', '--ros-args',
         '-r', '__ns:=/vsa_arm', '-r', '__node:=hardware_bridge',
         '--params-file', str(find_params_file()), '--params-file', str(HARDWARE_YAML),
         '--params-file', extra], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)
    try:
        states = lambda: sim.snapshot()[3]                           # noqa: E731
        assert wait_for(lambda: states() == [S.OPERATION_ENABLED] * 4, 60.0), states()
        probe = ros.probe()
        motor_states = probe.listen('motor_states', JointState, keep=5)
        pub = probe.publisher('motor_setpoint', JointState)
        ros.wait_for_subscribers(pub, timeout=30.0)
        target = [0.3, -0.2, 0.25, 0.1]

        def there():
            pub.publish(JointState(name=list(MOTORS), position=target))
            return all(abs(a - b) <= 0.01 for a, b in zip(sim.snapshot()[1][4:8], target))
        assert ros.spin_until(there, timeout=30.0), sim.snapshot()[1][4:8]
        assert ros.spin_until(lambda: motor_states, timeout=10.0)
        measured = list(motor_states[-1].position)
        assert measured == pytest.approx(list(sim.snapshot()[1][4:8]), abs=0.01)
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(timeout=20.0)
        assert code == 0, proc.stdout.read()[-3000:]
        assert states() == [S.QUICK_STOP_ACTIVE] * 4                 # halted, holding
        time.sleep(0.2)
        assert sim.snapshot()[1][4:8] == pytest.approx(target, abs=0.02)   # still holding
        assert sim.rejected == []
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.unlink(extra)
        sim.stop()


CONFIG = HARDWARE_YAML.parent
SIMULATED_DRIVES_YAML = CONFIG / 'bridge_simulated_drives.yaml'


def _documented_command(script, *files, port_file):
    """``script --ros-args -r __ns:=/vsa_arm --params-file ...`` as docs/hardware.md has
    it, the console script run as its module; ``port_file`` last (a private UDP port)."""
    module = {'drive_sim': 'vsa_arm_sim.drive_sim_node',
              'hardware_bridge': 'vsa_arm_hw.hardware_bridge_node'}[script]
    args = [a for f in (find_params_file(), HARDWARE_YAML, *files, port_file)
            for a in ('--params-file', str(f))]
    return [sys.executable, '-m', module, '--ros-args', '-r', '__ns:=/vsa_arm', *args]


def test_the_documented_drive_sim_and_bridge_commands_reach_active(ros):
    port = 45000 + (os.getpid() * 11 + ros.domain_id + 5000) % 10000
    # last: a private UDP port for both, and the bridge on the tests' timing (a loaded
    # machine must not trip it while it enables)
    ports = overrides_file({'drive_sim': {'bus.port': port},
                            'hardware_bridge': {'bus.port': port, **CI_TIMING}}, '/vsa_arm')
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros.domain_id))
    probe = ros.probe()
    joints = probe.listen('joint_states', JointState, keep=5)
    truth = probe.listen('drive_sim/joint_states', JointState, keep=1)

    def start(argv):
        procs.append(subprocess.Popen(argv, env=env, stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, text=True))
    procs = []
    try:
        # drive_sim first, as on the rig the drives are powered before the bridge starts
        start(_documented_command('drive_sim', port_file=ports))
        assert ros.spin_until(lambda: truth, timeout=60.0), 'drive_sim published nothing'
        start(_documented_command('hardware_bridge', SIMULATED_DRIVES_YAML, port_file=ports))
        # joint_states come from the bridge only while it is active (drives enabled)
        if not ros.spin_until(lambda: len(joints) >= 5, timeout=60.0):
            for proc in procs:
                proc.send_signal(signal.SIGINT)
            pytest.fail('no joint_states from the bridge: ' + ' | '.join(
                proc.communicate(timeout=20.0)[0][-2000:] for proc in procs))
        bridge = ros.get_parameters('/vsa_arm/hardware_bridge',
                                    ['autostart', 'bus.interface', 'bus.channel',
                                     'watchdog.max_missed_cycles'])
        assert bridge == {'autostart': 'activate', 'bus.interface': 'udp_multicast',
                          'bus.channel': '239.74.163.2',
                          'watchdog.max_missed_cycles': CI_TIMING['watchdog.max_missed_cycles']}
    finally:
        for proc in reversed(procs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in reversed(procs):
            try:
                proc.wait(timeout=20.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        os.unlink(ports)


def test_a_bare_p_autostart_applies_over_the_shipped_files():
    context = Context()
    rclpy.init(args=['--ros-args', '-r', '__ns:=/vsa_arm',
                     '--params-file', str(find_params_file()),
                     '--params-file', str(HARDWARE_YAML), '-p', 'autostart:=configure'],
               context=context)
    try:
        node = HardwareBridgeNode(context=context)     # not spun: the bus stays closed
        try:
            assert node.values['autostart'] == 'configure'
            assert node.values['bus.interface'] == 'socketcan'    # the file's, for the rig
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)

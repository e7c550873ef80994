"""Pins the hardware_bridge as its own process against simulated drives on udp_multicast.

The bridge runs as a console-script-like process (``python -m
vsa_arm_hw.hardware_bridge_node``, autostart activate, position mode, CI timing
as in test/hw_suite.py); the four drives run in this process on a private UDP
port. Across the process boundary: configure -> active (the drives report
operation enabled), motor_setpoint from here moves the simulated motors to the
targets (within 0.01 rad) and the bridge's motor_states agree with the
simulated truth; then SIGTERM of the bridge leaves every drive quick-stopped
(holding, not disabled) and the process exits 0. No frame was refused.
"""

import os
import signal
import subprocess
import sys
import time

import pytest
from sensor_msgs.msg import JointState

from hw_suite import CI_TIMING, HARDWARE_YAML
from polling import wait_for
from vsa_arm_control.config import find_params_file
from vsa_arm_bringup.suite import overrides_file
from vsa_arm_control.model import MOTORS
from vsa_arm_hw.bus import open_bus
from vsa_arm_hw.cia402 import State as S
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

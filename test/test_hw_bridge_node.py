"""Pins the hardware_bridge lifecycle node against simulated drives, in one process.

The suite of vsa_arm_hw.launch_specs on a private python-can virtual bus
(test/hw_suite.py): in position mode (decoupler -> motor_setpoint -> bridge,
CSP) and in effort mode (decoupler -> four motor_pid -> motor_command ->
bridge, CST) the arm reaches feasible (q_d, K_d) with |q - q_d| <= 0.01 rad,
both in the bridge's joint_states (computed from measured tensions and motor
angles) and in the simulated truth, K within 3 %; the drives refused no frame
the bridge sent. Through the standard lifecycle services: configure leaves the
drives halted, activate enables them without a jump, deactivate quick-stops.
A drive fault is reported on /diagnostics with its error code and stays until
~/recover; ~/halt latches a quick stop; bus silence quick-stops and is reported.
"""

import time

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
import pytest
from std_srvs.srv import Trigger

from hw_suite import HardwareSuite
from vsa_arm_hw.cia402 import State as S
from vsa_arm_hw.launch_specs import hardware_suite


def call(suite, srv_type, name, request, timeout=15.0):
    return suite.client.call(srv_type, name, request, timeout)


def change_state(suite, transition_id):
    return call(suite, ChangeState, '/vsa_arm/hardware_bridge/change_state',
                ChangeState.Request(transition=Transition(id=transition_id))).success


def drive_states(suite):
    return suite.drive_sim.sim.snapshot()[3]


CASES = [((0.6, 0.3), (6.0, 4.0)), ((-0.5, 0.8), (4.5, 6.0))]   # as test_integration


@pytest.mark.parametrize('mode', ['position', 'effort'])
def test_tracks_setpoints(mode):
    with HardwareSuite(command_mode=mode, pretensioned=True) as arm:
        assert arm.wait_active(), f'bridge not active: {arm.lifecycle_state()}'
        assert arm.spin_until(lambda: arm.joint_states, 10.0), 'no joint_states'
        for q_d, k_d in CASES:
            assert all(r.successful for r in arm.set_stiffness(shoulder=k_d[0], elbow=k_d[1]))
            arm.send_setpoint(shoulder=q_d[0], elbow=q_d[1])
            assert arm.wait_until_at({'shoulder': q_d[0], 'elbow': q_d[1]}, stiffness=k_d), \
                f'{mode}: not at {q_d}: bridge {arm._q(arm.joint_states)}, ' \
                f'truth {arm._q(arm.truth)}, K {list(arm.stiffness_msgs[-1].data)}, ' \
                f'trip {arm.bridge.bus.core.trip}'
        assert arm.bridge.bus.core.trip is None
        assert arm.drive_sim.sim.rejected == []


def test_lifecycle_services_fault_halt_and_recover():
    plant_only = [s for s in hardware_suite(simulated_drives=True)
                  if s.name in ('hardware_bridge', 'drive_sim')]       # nothing commands
    with HardwareSuite(autostart=False, specs=plant_only) as arm:
        assert arm.lifecycle_state() == 'unconfigured'
        assert change_state(arm, Transition.TRANSITION_CONFIGURE)
        assert arm.lifecycle_state() == 'inactive'
        assert drive_states(arm) == [S.SWITCH_ON_DISABLED] * 4        # configured, halted
        before = arm.drive_sim.sim.snapshot()[1][4:8]
        assert change_state(arm, Transition.TRANSITION_ACTIVATE)
        assert drive_states(arm) == [S.OPERATION_ENABLED] * 4
        arm.spin_for(0.3)
        after = arm.drive_sim.sim.snapshot()[1][4:8]
        assert after == pytest.approx(before, abs=0.005)              # enabled: no jump
        # a drive fault: reported with its code, the others quick-stopped, kept until recover
        assert arm.set_parameters('/vsa_arm/drive_sim', {'fault.drive_fault': 'elbow_m1'})[0] \
            .successful
        assert arm.spin_until(lambda: 'elbow_m1' in (arm.bridge.bus.core.trip or ''), 10.0)
        assert arm.spin_until(lambda: '0x2310' in arm.status().get(
            'hardware_bridge: elbow_m1 drive', (0, '', {}))[2].get('error_code', ''), 10.0)
        assert arm.spin_until(lambda: arm.status()['hardware_bridge'][0] == 2, 5.0)
        arm.spin_for(0.3)
        states = drive_states(arm)
        assert states[2] is S.FAULT and states.count(S.QUICK_STOP_ACTIVE) == 3
        assert change_state(arm, Transition.TRANSITION_DEACTIVATE)
        assert change_state(arm, Transition.TRANSITION_ACTIVATE) is False     # trip latched
        assert arm.lifecycle_state() == 'inactive'
        result = call(arm, Trigger, '/vsa_arm/hardware_bridge/recover', Trigger.Request())
        assert result.success, result.message
        assert 'halted' in result.message                              # inactive: not enabled
        assert S.FAULT not in drive_states(arm)
        assert change_state(arm, Transition.TRANSITION_ACTIVATE)
        assert drive_states(arm) == [S.OPERATION_ENABLED] * 4
        result = call(arm, Trigger, '/vsa_arm/hardware_bridge/halt', Trigger.Request())
        assert result.success
        assert drive_states(arm) == [S.QUICK_STOP_ACTIVE] * 4
        assert call(arm, Trigger, '/vsa_arm/hardware_bridge/recover', Trigger.Request()).success
        assert drive_states(arm) == [S.OPERATION_ENABLED] * 4
        assert change_state(arm, Transition.TRANSITION_DEACTIVATE)
        assert arm.spin_until(lambda: drive_states(arm) == [S.QUICK_STOP_ACTIVE] * 4, 5.0)
        assert arm.drive_sim.sim.rejected == []


def test_bus_silence_quick_stops_and_is_reported():
    with HardwareSuite() as arm:
        assert arm.wait_active()
        arm.spin_for(0.5)
        assert arm.set_parameters('/vsa_arm/drive_sim', {'fault.bus_silence': True})[0] \
            .successful
        silent_at = time.monotonic()
        assert arm.spin_until(lambda: 'bus silence' in (arm.bridge.bus.core.trip or ''), 10.0)
        assert 'for 1000 cycles' in arm.bridge.bus.core.trip  # tripped at the 1000th cycle
        # the drives hear no heartbeat: their own 0x6007 reaction quick-stops them
        assert arm.spin_until(lambda: drive_states(arm) == [S.QUICK_STOP_ACTIVE] * 4, 10.0)
        assert time.monotonic() - silent_at >= 2.5          # consumer time 3 s (CI timing)
        assert arm.spin_until(lambda: 'bus silence' in arm.status().get(
            'hardware_bridge', (0, ''))[1], 5.0)

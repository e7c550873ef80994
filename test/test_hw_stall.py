"""Pins that a stalled host does not leave the arm on simulated drives oscillating.

The suite on simulated drives (test/hw_suite.py, position mode, config/hardware.yaml)
moves to a pose; 0.1 s into the move the whole process stops for STALL_S with the
GIL held, as a long garbage collection or a starved CPU does (no node runs, the
drives keep their last targets). The arm must still settle at the pose. With the
damping asking the equilibrium for more acceleration than the bridge lets the drive
targets have (limits.acceleration), the bridge's shaping lagged the damping loop and
the arm settled instead into a lasting +-0.35 rad oscillation at about 1.7 Hz
(decoupler motor_acceleration_limit, docs/hardware.md).
"""

import ctypes

import pytest

from hw_suite import HardwareSuite

POSE = {'shoulder': 0.4, 'elbow': 0.2}
STIFFNESS = (5.0, 5.0)
HOLDS_THE_GIL = ctypes.PyDLL(None)       # a PyDLL call keeps the GIL: every thread waits


@pytest.mark.parametrize('stall_s', [0.15, 0.3])
def test_a_stall_during_a_move_still_settles_at_the_pose(stall_s):
    with HardwareSuite(command_mode='position', pretensioned=True) as arm:
        assert arm.wait_active(), f'bridge not active: {arm.lifecycle_state()}'
        assert all(r.successful for r in arm.set_stiffness(shoulder=STIFFNESS[0],
                                                           elbow=STIFFNESS[1]))
        arm.send_setpoint(**POSE)
        arm.spin_until(lambda: False, 0.1)                   # moving
        HOLDS_THE_GIL.usleep(int(stall_s * 1e6))
        assert arm.wait_until_at(POSE, stiffness=STIFFNESS, hold=1.0, timeout=30.0), \
            f'not settled: q {arm._q(arm.joint_states)}, truth {arm._q(arm.truth)}'

"""Pins the simulated CiA 402 drive's behaviour without a bus (vsa_arm_sim.cia402_drive).

A DriveModel on a frictionless test inertia (J theta'' = tau, exact Euler at
small steps): controlwords applied at SYNC walk the power state machine, an
illegal one is refused with an EMCY; CST applies the target torque (per mille
of the rated torque through the gearbox, clipped at 0x6072) so theta follows
tau t^2 / (2 J); CSP follows a target ramp with the interpolated velocity;
software limits clamp targets (internal limit bit); quick stop decelerates at
0x6085 and holds (option 6); a following error and a lost host heartbeat
trigger their reactions (fault / 0x6007 quick stop) with the right EMCY codes;
a fault is left only on a rising fault reset bit.
"""

import pytest

from vsa_arm_hw import cia402 as ds
from vsa_arm_hw.cia402 import State as S
from vsa_arm_hw.scaling import AxisScaling
from vsa_arm_sim.cia402_drive import DriveModel, PositionLoopGains

J = 0.0626          # kg m^2, the motor inertia at the output shaft
DT = 2e-4


def make(direction=1, zero=0):
    axis = AxisScaling.from_rig(1000, 'motor', 96.0, direction, zero, 0.09, 0.7)
    return DriveModel(1, axis, PositionLoopGains(peak_torque=6.0))


class Rig:
    """A drive on an inertia, SYNC every ``period`` s, Euler steps of DT."""

    def __init__(self, drive, period=2e-3, theta=0.0):
        self.d, self.period, self.t, self.theta, self.omega = drive, period, 0.0, theta, 0.0
        self.drive.control(0.0, DT, theta, 0.0)

    @property
    def drive(self):
        return self.d

    def sync(self, **latched):
        for name, value in latched.items():
            self.d.latch(name, value)
        self.d.sync(self.t)
        for _ in range(round(self.period / DT)):
            self.d.check(self.t)                 # the runtime's supervision, every step here
            tau = self.d.control(self.t, DT, self.theta, self.omega)
            self.omega += tau / J * DT
            self.theta += self.omega * DT
            self.t += DT

    def enable(self, mode):
        self.d.set_mode(mode, self.t)
        for word in (0x06, 0x07, 0x0F):
            self.sync(controlword=word, target_position=self.d.position_counts(self.theta),
                      target_torque=0)
        assert self.d.state is S.OPERATION_ENABLED


def test_enable_sequence_and_an_illegal_command():
    rig = Rig(make())
    rig.sync(controlword=0x0F)                 # enable operation while switch on disabled
    assert rig.d.state is S.SWITCH_ON_DISABLED
    assert rig.d.rejected and rig.d.rejected[-1][0] == 'controlword'
    assert rig.d.emcy[-1][0] == ds.EMCY_COMMAND_REJECTED
    rig.enable(ds.MODE_CSP)
    assert ds.decode_statusword(rig.d.statusword()) is S.OPERATION_ENABLED


def test_cst_torque_and_max_torque():
    drive = make(direction=-1)
    rig = Rig(drive)
    rig.enable(ds.MODE_CST)
    t0, th0 = rig.t, rig.theta
    permille = 300
    tau = drive.scaling.torque(permille)        # N m, plant frame (negative: direction -1)
    for _ in range(100):
        rig.sync(controlword=0x0F, target_torque=permille)
    elapsed = rig.t - t0 - rig.period          # the first period still had the old torque
    assert rig.theta - th0 == pytest.approx(tau * elapsed ** 2 / (2 * J), rel=0.03)
    assert drive.torque_permille() == permille
    drive.max_torque = 100
    rig.sync(controlword=0x0F, target_torque=permille)
    assert drive.torque_permille() == 100


def test_csp_follows_a_ramp_and_the_software_limits():
    drive = make(zero=5000)
    rig = Rig(drive)
    rig.enable(ds.MODE_CSP)
    speed = 1.0                                  # rad/s
    for k in range(400):                          # 0.8 s
        target = drive.position_counts(speed * (k + 1) * rig.period)
        rig.sync(controlword=0x0F, target_position=target)
    assert rig.theta == pytest.approx(speed * 400 * rig.period, abs=0.01)
    assert rig.omega == pytest.approx(speed, abs=0.05)
    drive.limit_max = drive.position_counts(1.0)
    for _ in range(500):
        rig.sync(controlword=0x0F, target_position=drive.position_counts(3.0))
    assert rig.theta == pytest.approx(1.0, abs=0.01)
    assert drive.statusword() & ds.SW_INTERNAL_LIMIT


def test_quick_stop_ramps_at_the_deceleration_and_holds():
    drive = make()
    drive.quick_stop_option = ds.QUICK_STOP_AND_HOLD
    decel = 20.0                                     # rad/s^2
    drive.quick_stop_deceleration = round(decel * drive.scaling.counts_per_rad)
    rig = Rig(drive)
    rig.enable(ds.MODE_CST)
    while rig.omega < 2.0:
        rig.sync(controlword=0x0F, target_torque=900)
    x0, v0 = rig.theta, rig.omega
    rig.sync(controlword=0x02)
    assert drive.state is S.QUICK_STOP_ACTIVE
    for _ in range(300):
        rig.sync(controlword=0x02)
    assert drive.state is S.QUICK_STOP_ACTIVE        # option 6: stays, holding
    assert abs(rig.omega) < 0.02
    assert rig.theta - x0 == pytest.approx(v0 ** 2 / (2 * decel), abs=0.05)
    rig.sync(controlword=0x0F)                       # transition 16: back to enabled
    assert drive.state is S.OPERATION_ENABLED


def test_following_error_faults_and_reset_needs_an_edge():
    drive = make()
    drive.following_window = round(0.05 * drive.scaling.counts_per_rad)
    drive.following_timeout = 20
    rig = Rig(drive)
    rig.enable(ds.MODE_CSP)
    drive.gains = PositionLoopGains(p=0.0, i=0.0, d=0.0)     # a drive that cannot follow
    far = drive.position_counts(0.2)
    for _ in range(20):
        rig.sync(controlword=0x0F, target_position=far)
    assert drive.state is S.FAULT
    assert drive.error_code == ds.EMCY_FOLLOWING_ERROR
    assert ds.EMCY_FOLLOWING_ERROR in [e[0] for e in drive.emcy]
    rig.sync(controlword=0x0F)
    assert drive.state is S.FAULT                             # no reset without an edge
    rig.sync(controlword=0x80)
    assert drive.state is S.SWITCH_ON_DISABLED and drive.error_code == 0
    assert drive.emcy[-1][0] == ds.EMCY_NO_ERROR


def test_heartbeat_loss_applies_the_abort_connection_option():
    drive = make()
    drive.consumer_node, drive.consumer_time_ms = 100, 15
    drive.abort_option = ds.ABORT_QUICK_STOP
    drive.quick_stop_option = ds.QUICK_STOP_AND_HOLD
    rig = Rig(drive)
    rig.enable(ds.MODE_CSP)
    drive.check(rig.t)
    assert drive.state is S.OPERATION_ENABLED        # not monitored before the first beat
    drive.host_heartbeat(99, rig.t)                  # another node's beat does not count
    drive.check(rig.t + 1.0)
    assert drive.state is S.OPERATION_ENABLED
    drive.host_heartbeat(100, rig.t)
    drive.check(rig.t + 0.014)
    assert drive.state is S.OPERATION_ENABLED
    drive.check(rig.t + 0.016)
    assert drive.state is S.QUICK_STOP_ACTIVE
    assert drive.emcy[-1][0] == ds.EMCY_HEARTBEAT
    drive2 = make()
    drive2.consumer_node, drive2.consumer_time_ms = 100, 15
    drive2.abort_option = ds.ABORT_FAULT
    drive2.host_heartbeat(100, 0.0)
    drive2.check(0.02)
    drive2.check(0.021)
    assert drive2.state is S.FAULT and drive2.error_code == ds.EMCY_HEARTBEAT


def test_unsupported_mode_is_refused():
    drive = make()
    assert not drive.set_mode(7, 0.0)
    assert drive.mode == 0 and drive.rejected[-1][0] == 'mode'

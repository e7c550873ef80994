"""The suite on the simulator's clock (SuiteHarness(lockstep=True), vsa_arm_launch --lockstep).

Pins: two lockstep runs of the whole suite in one process give the same
joint_states, stamp for stamp, to the last bit (the arm starts off its
equilibrium, so it moves); the stamps are the simulated time, one step
period apart from one period on (never 0); the decoupler updates once per
step on the plant's time, none missed; no node of the suite takes /clock
(each runs on the stamps of its states), and the estimator, once listened
to, updates on the joint_states stamps at its update_rate with no timer;
``vsa_arm_launch --lockstep`` runs the suite in one process and publishes
/clock.
"""

import os
import struct
import subprocess
import sys

from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from vsa_arm_bringup.testing import SuiteHarness
from vsa_arm_control.rates import LOOP_RATE_HZ

PERIOD_NS = round(1e9 / LOOP_RATE_HZ)
STEPS = 400
OFF_EQUILIBRIUM = {'joint_sim': {'initial.joint_positions': [0.3, -0.2]}}


def lockstep_run():
    """{stamp [ns]: (q, q') as bytes} of the first STEPS states, and the decoupler."""
    with SuiteHarness(lockstep=True, overrides=OFF_EQUILIBRIUM) as arm:
        rows = []
        arm.watch.create_subscription(JointState, 'joint_states', rows.append, 10 * STEPS)
        assert arm.spin_until(lambda: len({stamp(m) for m in rows}) >= STEPS, timeout=120.0)
        decoupler = arm.suite_nodes['decoupler'].health.core
        return ({stamp(m): struct.pack('<8d', *m.position, *m.velocity, *m.effort, 0.0, 0.0)
                 for m in rows}, decoupler.cycles, decoupler.missed)


def stamp(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_two_lockstep_runs_give_the_same_joint_states_to_the_bit():
    first, cycles, missed = lockstep_run()
    second, _, _ = lockstep_run()
    # The probe joins after the sim's first state (published as it is built): it may
    # have that one only when the start waited for a republish.
    stamps = sorted(set(first) & set(second))
    assert stamps[0] <= 2 * PERIOD_NS and len(stamps) >= STEPS - 1
    assert stamps == [stamps[0] + PERIOD_NS * k for k in range(len(stamps))]
    assert all(second[s] == first[s] for s in stamps)
    assert first[stamps[-1]] != first[stamps[0]]                  # the arm moved
    assert cycles >= STEPS - 1 and missed == 0                    # an update per step


def test_no_node_takes_clock_and_the_estimator_updates_on_the_plants_stamps():
    with SuiteHarness(lockstep=True, overrides=OFF_EQUILIBRIUM) as arm:
        estimator = arm.suite_nodes['estimator']
        clock_readers = {i.node_name for i in arm.watch.get_subscriptions_info_by_topic('/clock')}
        assert not clock_readers & set(arm.suite_nodes), clock_readers
        updates = []
        update = estimator.core.update
        estimator.core.update = lambda t, *a: updates.append(t) or update(t, *a)
        estimates = arm.watch.listen('estimated/stiffness', Float64MultiArray, keep=10)
        assert arm.spin_until(lambda: len(updates) >= 50 and estimates, timeout=60.0)
        assert estimator.active and estimator._timer is None
        period = 1.0 / estimator.get_parameter('update_rate').value
        gaps = [b - a for a, b in zip(updates[1:], updates[2:])]
        assert all(abs(g - period) < 1e-9 for g in gaps), gaps[:10]


def test_the_launcher_runs_lockstep_in_one_process_and_publishes_clock(ros):
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros.domain_id))
    probe = ros.probe()
    clock = probe.listen('/clock', Clock, keep=10)
    launcher = subprocess.Popen([sys.executable, '-m', 'vsa_arm_bringup.launch', '--lockstep',
                                 '--quiet', '--discovery-wait', '0', '--duration', '60'],
                                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                text=True)
    try:
        assert ros.spin_until(lambda: len(clock) >= 2 and clock[-1].clock.sec >= 1, 60.0)
    finally:
        launcher.send_signal(2)
        _out, err = launcher.communicate(timeout=30.0)
    assert launcher.returncode == 0, err[-2000:]
    assert '7 nodes in /vsa_arm (one process, lockstep)' in err

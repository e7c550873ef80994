"""``vsa_arm_launch --hardware --simulated-drives``: the whole hardware path on this machine.

Pins:
- the launched suite (decoupler, estimator, drive_sim and hardware_bridge as
  processes on a udp_multicast bus, position mode) comes up with the bridge
  active by itself; a joint setpoint through ArmClient moves the arm there,
  both as the bridge measures it (joint_states) and as drive_sim simulates it
  (drive_sim/joint_states); SIGTERM stops it with exit 0, the bridge's quick
  stop confirmed by every drive (drive_sim stops after the bridge);
- the same in effort mode in one process (the PIDs run, a virtual bus);
- the control process stopped for 0.2-0.4 s during each of five moves (the
  bridge holding its targets once motor_setpoint is older than the rig's
  0.1 s): the arm still settles at each target, it does not keep oscillating;
- process layout: simulated drives start before the bridge and stop after it;
- options that need --hardware, or do not fit it, are refused; --bridge-param
  values reach the bridge over everything else;
- config/hardware.yaml gives the decoupler the bridge's target acceleration
  limit, and so does a --bridge-param limits.acceleration; in effort mode (no
  target shaping) the launcher sets it to 0;
- the CLI drives the bridge: ``vsa_arm lifecycle`` reads and changes its
  lifecycle state, ``vsa_arm trigger`` calls its ~/halt and ~/recover (a halt
  held beyond twice --stall-timeout is no stall: the suite runs on); a plain
  node is named as no lifecycle node.
"""

import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import time

import pytest
from sensor_msgs.msg import JointState

from hw_suite import CI_TIMING
from procfs import child_with_node
from vsa_arm_bringup.client import ArmClient
from vsa_arm_bringup.launch import parse_args
from vsa_arm_bringup.suite import process_groups
from vsa_arm_bringup.testing import reserved_domain
from vsa_arm_hw.launch_specs import hardware_suite

WAIT = 60.0    # s, bounds a failure only
# The bridge's watchdogs stretched for a loaded shared machine (test/hw_suite.py): the
# launcher's own tolerant 250 ms / 250 ms trip when this process or another starves it.
CI_OPTIONS = [a for k, v in CI_TIMING.items() for a in ('--bridge-param', f'{k}:={v}')]


def launch_and_move(*options, target=None, then=None, stiffness=None, during=None):
    """Launch with ``options`` (at ``stiffness`` {joint: K}, if given), move to ``target``
    (``during(arm, launcher)`` right after the setpoint, if given), ``then(env)`` if
    given, SIGTERM; (exit code, log, q of the bridge, q simulated)."""
    target = target or {'shoulder': 0.4, 'elbow': -0.3}
    with contextlib.ExitStack() as stack:
        domain_id = stack.enter_context(reserved_domain())
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
        log = stack.enter_context(tempfile.TemporaryFile('w+'))
        proc = subprocess.Popen(
            [sys.executable, '-m', 'vsa_arm_bringup.launch', '--quiet', '--hardware',
             '--simulated-drives', '--discovery-wait', '0', *CI_OPTIONS, *options],
            env=env, stdout=subprocess.DEVNULL, stderr=log, text=True)
        try:
            arm = stack.enter_context(ArmClient(domain_id=domain_id, timeout=WAIT))
            arm.stream('drive_sim/joint_states', JointState)
            arm.wait_until_ready()
            # the decoupler runs on the bridge's states (a setpoint before them is ignored)
            assert arm.spin_until(arm.decoupler_status), 'no decoupler/status'
            if stiffness is not None:
                assert all(r.successful for r in arm.set_stiffness(stiffness))
            arm.send_setpoint(target)
            if during is not None:
                during(arm, proc)
            reached = arm.wait_until_at(target, tol=0.01, timeout=30.0)
            q_bridge = arm.positions()
            truth = arm.spin_until(lambda: arm.latest('drive_sim/joint_states', JointState))
            q_sim = dict(zip(truth.name, truth.position)) if truth else None
            if then is not None and reached:
                then(env)
            proc.send_signal(signal.SIGTERM)
            code = proc.wait(timeout=WAIT)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        log.seek(0)
        text = log.read()
    assert reached, (q_bridge, text[-3000:])
    return code, text, q_bridge, q_sim


def test_hardware_launch_on_simulated_drives_moves_the_arm_and_stops_cleanly():
    target = {'shoulder': 0.4, 'elbow': -0.3}
    code, log, _q, q_sim = launch_and_move(target=target)
    assert code == 0, log[-3000:]
    assert 'processes control + drives + plant, hardware (simulated drives), position ' \
        'mode' in log
    assert q_sim == pytest.approx(target, abs=0.02)
    assert 'drives quick-stopped, bus closed' in log, log[-3000:]
    assert 'NOT confirmed' not in log


def test_hardware_launch_in_one_process_in_effort_mode():
    target = {'shoulder': -0.3, 'elbow': 0.5}
    code, log, _q, q_sim = launch_and_move('--single-process', '--command-mode', 'effort',
                                           target=target)
    assert code == 0, log[-3000:]
    assert '(one process, hardware (simulated drives), effort mode)' in log
    assert q_sim == pytest.approx(target, abs=0.02)
    assert 'drives quick-stopped, bus closed' in log, log[-3000:]


STALLS_S = (0.2, 0.3, 0.4, 0.3, 0.2)      # one per move, the last to the final target
HOME, AWAY = {'shoulder': 0.0, 'elbow': 0.0}, {'shoulder': 0.4, 'elbow': 0.2}


def test_a_stalled_control_process_during_a_move_still_settles():
    """Five moves between HOME and AWAY in one launch, the control process (the
    decoupler) stopped for STALLS_S 0.1 s into each, the bridge and the drives running
    on: the arm settles at each target. With the damping asking more than the bridge's
    target acceleration limit, one such stall in about five left it oscillating by
    +-0.4 rad (docs/hardware.md); test_hw_stall.py is the sharper pin."""
    def stall(arm, launcher, stall_s):
        control = child_with_node(launcher.pid, 'decoupler')
        arm.spin_until(lambda: False, 0.1)
        os.kill(control, signal.SIGSTOP)
        try:
            arm.spin_until(lambda: False, stall_s)
        finally:
            os.kill(control, signal.SIGCONT)

    def moves(arm, launcher):
        stall(arm, launcher, STALLS_S[0])                 # during the move to AWAY
        for i, stall_s in enumerate(STALLS_S[1:]):
            there = AWAY if i % 2 == 0 else HOME          # where the last move went
            assert arm.wait_until_at(there, tol=0.01, timeout=15.0), \
                f'move {i + 1}: not settled at {there}: q {arm.positions()}'
            arm.send_setpoint(HOME if there is AWAY else AWAY)
            stall(arm, launcher, stall_s)
    # the rig's command_timeout: a stall beyond it makes the bridge hold the targets
    code, log, _q, q_sim = launch_and_move('--bridge-param', 'command_timeout:=0.1',
                                           target=AWAY, during=moves,
                                           stiffness={'shoulder': 5.0, 'elbow': 5.0})
    assert code == 0, log[-3000:]
    assert q_sim == pytest.approx(AWAY, abs=0.02)


def vsa_arm(env, *argv):
    """(exit code, stdout + stderr) of the vsa_arm CLI in its own process."""
    timeout = [] if '-t' in argv else ['-t', '30']
    done = subprocess.run([sys.executable, '-m', 'vsa_arm_bringup.cli', *argv, *timeout],
                          env=env, capture_output=True, text=True, timeout=WAIT)
    return done.returncode, done.stdout + done.stderr


def test_the_cli_drives_the_bridges_lifecycle_halt_and_recover():
    seen = []

    def drive(env):
        seen.append(vsa_arm(env, 'lifecycle', 'hardware_bridge'))
        seen.append(vsa_arm(env, 'trigger', 'hardware_bridge/halt'))
        time.sleep(6.5)        # > twice --stall-timeout (3 s): a halt is no stall, it runs on
        seen.append(vsa_arm(env, 'trigger', 'hardware_bridge/recover'))
        seen.append(vsa_arm(env, 'lifecycle', 'hardware_bridge', 'deactivate'))
        seen.append(vsa_arm(env, 'lifecycle', 'hardware_bridge'))
        seen.append(vsa_arm(env, 'lifecycle', 'hardware_bridge', 'activate'))
        seen.append(vsa_arm(env, 'trigger', 'hardware_bridge/no_such_service', '-t', '2'))
        seen.append(vsa_arm(env, 'lifecycle', 'decoupler', '-t', '2'))
    code, log, _q, _sim = launch_and_move(then=drive)
    assert len(seen) == 8, log[-3000:]
    assert code == 0 and 'stalled' not in log, log[-3000:]
    (get, halt, recover, deactivate, inactive, activate, missing, plain) = seen
    assert get == (0, 'active\n'), get
    assert halt[0] == 0 and recover[0] == 0, (halt, recover, log[-3000:])
    assert deactivate[0] == 0 and 'deactivate -> inactive' in deactivate[1], deactivate
    assert inactive == (0, 'inactive\n'), inactive
    assert activate[0] == 0 and 'activate -> active' in activate[1], activate
    assert missing[0] == 1 and 'not available' in missing[1], missing
    assert plain[0] == 1 and '/vsa_arm/decoupler is not a lifecycle node' in plain[1], plain


def test_simulated_drives_start_before_the_bridge_in_every_layout():
    specs = hardware_suite(simulated_drives=True, command_mode='effort')
    two = process_groups('two', specs)
    assert list(two) == ['control', 'drives', 'plant']
    assert [s.name for s in two['drives']] == ['drive_sim']
    assert [s.name for s in two['plant']] == ['hardware_bridge']
    order = [g[0].name for g in process_groups('per-node', specs).values()]
    assert order.index('drive_sim') == len(order) - 2 and order[-1] == 'hardware_bridge'
    real = process_groups('two', hardware_suite(simulated_drives=False))
    assert list(real) == ['control', 'plant']


@pytest.mark.parametrize('argv', [['--simulated-drives'], ['--command-mode', 'effort'],
                                  ['--hardware', '--lockstep'],
                                  ['--hardware', '--simulated-drives', '--can-channel', 'can1']])
def test_hardware_options_that_do_not_fit_are_refused(argv, capsys):
    with pytest.raises(SystemExit) as exit_:
        parse_args(argv)
    assert exit_.value.code == 2
    assert 'vsa_arm_launch: error:' in capsys.readouterr().err


def test_the_decoupler_keeps_to_the_bridges_target_acceleration_in_position_mode_only():
    import yaml
    from vsa_arm_control.config import find_params_file
    with open(find_params_file('hardware.yaml')) as f:
        config = yaml.safe_load(f)
    bridge = config['/vsa_arm/hardware_bridge']['ros__parameters']
    decoupler = config['/vsa_arm/decoupler']['ros__parameters']
    assert decoupler['motor_acceleration_limit'] == bridge['limits']['acceleration']

    def decoupler_params(mode):
        specs = hardware_suite(simulated_drives=True, command_mode=mode)
        return next(s for s in specs if s.name == 'decoupler').parameters
    assert 'motor_acceleration_limit' not in decoupler_params('position')    # the file's
    assert decoupler_params('effort')['motor_acceleration_limit'] == 0.0


def test_bridge_params_override_the_launchers_choices():
    from vsa_arm_bringup.launch_hardware import hardware_specs
    args = parse_args(['--hardware', '--simulated-drives', '--bridge-param',
                       'watchdog.max_missed_cycles:=700', '--bridge-param', 'rate:=250.0'])
    specs, path = hardware_specs(args, 'two', 3)
    bridge = next(s for s in specs if s.name == 'hardware_bridge').parameters
    assert bridge['watchdog.max_missed_cycles'] == 700 and bridge['rate'] == 250.0
    assert bridge['autostart'] == 'activate' and bridge['bus.interface'] == 'udp_multicast'
    assert path.endswith('hardware.yaml')
    # the decoupler's damping follows a changed target acceleration limit (position mode)
    args = parse_args(['--hardware', '--simulated-drives', '--bridge-param',
                       'limits.acceleration:=60'])
    specs, _ = hardware_specs(args, 'two', 3)
    decoupler = next(s for s in specs if s.name == 'decoupler').parameters
    assert decoupler['motor_acceleration_limit'] == 60.0
    bridge = next(s for s in specs if s.name == 'hardware_bridge').parameters
    assert type(bridge['limits.acceleration']) is float        # 60 is a double here
    args = parse_args(['--hardware', '--simulated-drives', '--bridge-param',
                       'zeroing.motor_positions:=[0, 0, 0.5, 1]'])
    bridge = next(s for s in hardware_specs(args, 'two', 3)[0]
                  if s.name == 'hardware_bridge').parameters
    assert [type(v) for v in bridge['zeroing.motor_positions']] == [float] * 4
    with pytest.raises(SystemExit):
        parse_args(['--hardware', '--bridge-param', 'rate=250'])


@pytest.mark.parametrize('param, reason', [
    ('nosuch:=1', 'nosuch: hardware_bridge has no such parameter'),
    ('watchdog.max_missed_cyles:=1000', 'no such parameter'),        # a typo
    ('limits.acceleration:=-1', 'outside'),
    ('watchdog.max_missed_cycles:=10.5', 'must be an integer')])
def test_a_bridge_param_the_bridge_would_not_take_is_a_usage_error(param, reason, capsys):
    with pytest.raises(SystemExit) as exit_:
        parse_args(['--hardware', '--simulated-drives', '--bridge-param', param])
    assert exit_.value.code == 2
    assert reason in capsys.readouterr().err

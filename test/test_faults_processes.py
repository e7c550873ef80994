"""The fault matrix on processes (docs/faults.md): signals to each process of the suite.

One suite for the module, launched as the user would with the default layout
(``vsa_arm_launch --on-exit restart``: process control = decoupler, the four
PIDs and the estimator; process plant = joint_sim), holding the arm at POSE.
For each process and each fault:

* SIGKILL, SIGTERM: the launcher names the process and how it ended ("was
  killed by SIGKILL", "exited with code 0") and restarts it; the other process
  did not die (its PID is unchanged); every node is back on the graph;
* SIGSTOP then SIGCONT: while stopped, a node that reads it names the stalled
  input late, then stale, on /diagnostics (joint_sim: shoulder_m1's commands
  when control stops, naming shoulder_m1_pid; the decoupler: joint_states
  when the plant stops), and no process died; after SIGCONT the names clear.
  (The launcher's line for a late input is pinned by test_watch.py and
  test_hw_bridge_core.py: while a process is stopped, Fast DDS now and then
  holds up the other processes' deliveries to the launcher, docs/faults.md.)

After every fault the arm comes back within 0.01 rad of the pose it held by
itself, with no new setpoint; after a restart of control the setpoint went
with the old decoupler (the new one holds the arm where it finds it), so POSE
and the stiffness are sent again and must be reached. The launcher restarted
exactly one process for a SIGTERM or SIGKILL and none for a SIGSTOP (a
restarted process is not judged stalled by its predecessor's silence:
test_supervise_policy.py). A failing case prints the launcher's log of the
case (its lines, every node's log, the test's own timestamped notes). The
second suite on one domain: test_launch.py (a second launcher refuses naming
the first).
"""

import contextlib
import os
import re
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray

from vsa_arm_bringup.client import ArmClient
from vsa_arm_bringup.ros_client import ArmError
from vsa_arm_bringup.suite import process_groups, suite
from vsa_arm_bringup.testing import reserved_domain

WAIT = 60.0                     # s, bounds a failure only
POSE = {'shoulder': 0.5, 'elbow': 0.2}
STIFFNESS = (6.0, 4.0)          # N m/rad
POSE_TOL = 0.01                 # rad
NODES = [s.name for s in suite()]
GROUPS = {name: [s.name for s in specs] for name, specs in process_groups('two').items()}
VICTIMS = ('control', 'plant')             # the default layout's processes
FAULTS = ('SIGSTOP', 'SIGTERM', 'SIGKILL')   # a SIGKILLed node lingers on the graph
# while a process is stopped: (reader, the stale input it names)
STALLED_AS = {'control': ('joint_sim', 'shoulder_m1'), 'plant': ('decoupler', 'joint_states')}
ENDED_AS = {'SIGKILL': 'was killed by SIGKILL', 'SIGTERM': 'exited with code 0'}
# The launcher's stall rule, longer than its 3 s default: a stopped process can freeze
# its peer for 2 s and more (a Fast DDS shared-memory lock, docs/faults.md), which
# delays the naming this test waits for before SIGCONT past the default.
# test_supervise_policy.py and test_watch.py pin the rule itself.
STALL_TIMEOUT_S = 10.0


def launcher_name(process):
    """How the launcher names a process: its node, or 'process NAME (its nodes)'."""
    members = GROUPS[process]
    return members[0] if len(members) == 1 else f'process {process} ({", ".join(members)})'


def node_pids(launcher):
    """{node name: pid} of the launcher's per-node processes (from /proc)."""
    out = {}
    for entry in filter(str.isdigit, os.listdir('/proc')):
        try:
            with open(f'/proc/{entry}/stat') as f:
                if int(f.read().rsplit(')', 1)[1].split()[1]) != launcher.pid:
                    continue
            with open(f'/proc/{entry}/cmdline', 'rb') as f:
                args = [a.decode() for a in f.read().split(b'\0') if a]
        except (OSError, IndexError, ValueError):
            continue
        for a in args:
            if '=' in a and a.split('=', 1)[0] in NODES:
                out[a.split('=', 1)[0]] = int(entry)
    return out


class Launched:
    def __init__(self, proc, arm, log_path):
        self.proc, self.arm, self.log_path = proc, arm, log_path
        self.diagnostics = arm.stream('/diagnostics', DiagnosticArray, keep=5000)

    def log_text(self):
        """The launcher's stderr (its lines and its processes' logs) so far."""
        return self.log_path.read_text(errors='replace')

    def note(self, text):
        """A line of the test's own in the log (wall time, as the nodes' lines), so a
        failure shows what the test did between the suite's lines."""
        with self.log_path.open('a') as log:      # appended: never over a node's line
            log.write(f'[test] [{time.time():.9f}] {text}\n')

    def stale(self, reader, key='stale_inputs'):
        """The stale_inputs (or ``key``) the newest report of ``reader`` names ('' if none)."""
        name = f'/vsa_arm/{reader}'
        for array in reversed(self.diagnostics):
            for status in array.status:
                if status.name == name:
                    return {kv.key: kv.value for kv in status.values}.get(key, '')
        return ''

    def pids(self):
        return node_pids(self.proc)

    def at_pose(self):
        """The arm at POSE and STIFFNESS (sent again: a restarted decoupler starts without
        them); returns the pose held [rad]."""
        self.arm.wait_until_ready(WAIT)
        # A restarted node's service may answer before its reply writer has matched this
        # client's reader (the reply is lost): the set is idempotent, ask again.
        for attempt in range(5):
            try:
                results = self.arm.set_stiffness(dict(zip(POSE, STIFFNESS)), timeout=5.0)
                break
            except ArmError as err:
                self.note(f'set_stiffness attempt {attempt + 1}: {err}')
                if attempt == 4:
                    raise
        assert all(r.successful for r in results), [r.reason for r in results]
        self.note(f'stiffness {STIFFNESS} set; pids {self.pids()}')
        self.arm.send_setpoint(**POSE)
        self.note(f'setpoint {POSE} acknowledged')
        assert self.arm.wait_until_at(POSE, tol=0.005, stiffness=STIFFNESS, timeout=WAIT), \
            self.state()
        return self.arm.positions()

    def state(self):
        """What a failure shows of the arm: q, K and the decoupler's status."""
        return (f'q {self.arm.positions()}, K {self.arm.stiffness()}, decoupler/status '
                f'{self.arm.decoupler_status()}')

    def restarts(self, since=0):
        """How many restarts the launcher logged from log offset ``since``. (A line is
        not matched at its start: a dying child's unterminated last words, e.g.
        nanobind's leak report, can share the file's line with the launcher's.)"""
        return len(re.findall(r'\[vsa_arm_launch\] [^\n]*; restart \d+/',
                              self.log_text()[since:]))

    @contextlib.contextmanager
    def log_shown_on_failure(self):
        """On a failure inside, print the log from here on (the launcher's lines, every
        node's warnings and the test's notes; pytest shows it with the failure)."""
        since = len(self.log_text())
        try:
            yield
        except BaseException:
            print(f'\n--- the launcher\'s log during the test ---\n{self.log_text()[since:]}'
                  '--- end of the log ---')
            raise

    def back_at(self, pose, tol=POSE_TOL, hold=0.5):
        """Spin until fresh joint_states (newer than 0.1 s: a dead plant's last message
        does not count) put q within ``tol`` [rad] of ``pose`` for ``hold`` s."""
        since = None

        def there():
            nonlocal since
            age = self.arm.age('joint_states')
            q = self.arm.positions()
            ok = age is not None and age < 0.1 and all(abs(q[j] - pose[j]) <= tol for j in pose)
            now = time.monotonic()
            since = (since or now) if ok else None
            return ok and now - since >= hold
        return self.arm.spin_until(there, WAIT)

    def up(self):
        """Every node's process runs and every node is on the graph."""
        return len(self.pids()) == len(NODES) and \
            {f'/vsa_arm/{n}' for n in NODES} <= set(self.arm.node_names())


@pytest.fixture(scope='module')
def launched():
    with contextlib.ExitStack() as stack:
        domain_id = stack.enter_context(reserved_domain())
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
        log_path = Path(stack.enter_context(tempfile.TemporaryDirectory())) / 'launch.log'
        # Opened for appending: the launcher and its processes share the file, and the
        # test's reads and notes never move their write position.
        with log_path.open('ab') as log:
            proc = subprocess.Popen(
                [sys.executable, '-m', 'vsa_arm_bringup.launch', '--quiet',
                 '--on-exit', 'restart', '--max-restarts', '20', '--discovery-wait', '0',
                 '--stall-timeout', str(STALL_TIMEOUT_S)],
                env=env, stdout=subprocess.DEVNULL, stderr=log)
        try:
            arm = stack.enter_context(ArmClient(domain_id=domain_id, timeout=WAIT))
            suite_ = Launched(proc, arm, log_path)
            assert arm.spin_until(suite_.up, WAIT), arm.node_names()
            yield suite_
        finally:
            for pid in node_pids(proc).values():       # none left stopped
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGCONT)
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=30.0)
            except subprocess.TimeoutExpired:
                proc.kill()


CASES = [(v, f) for v in VICTIMS for f in FAULTS]


@pytest.mark.parametrize('victim, fault', CASES)
def test_a_signal_to_a_process_is_named_survived_and_the_pose_comes_back(launched, victim,
                                                                         fault):
    with launched.log_shown_on_failure():
        signal_and_recover(launched, victim, fault)


def signal_and_recover(launched, victim, fault):
    arm = launched.arm
    assert arm.spin_until(launched.up, WAIT)
    held = launched.at_pose()
    before = launched.pids()
    pid = before[GROUPS[victim][0]]
    launched.note(f'{fault} to {victim} (pid {pid}); pids {before}')
    log_before = len(launched.log_text())
    os.kill(pid, getattr(signal, fault))
    sent, note = time.monotonic(), ''
    if fault == 'SIGSTOP':
        reader, name = STALLED_AS[victim]
        try:
            assert arm.spin_until(
                lambda: name in launched.stale(reader, 'late_inputs').split(','), WAIT), \
                (reader, launched.stale(reader, 'late_inputs'))
            note = f'{reader} named {name} late {time.monotonic() - sent:.3f} s after, '
            assert arm.spin_until(lambda: name in launched.stale(reader).split(','), WAIT), \
                (reader, launched.stale(reader))
            note += f'stale {time.monotonic() - sent:.3f} s after; '
            assert launched.pids() == before, 'a process died or restarted'
        finally:
            os.kill(pid, signal.SIGCONT)
            launched.note(f'SIGCONT to {victim} (pid {pid})')
        assert arm.spin_until(lambda: name not in launched.stale(reader).split(','), WAIT), \
            launched.stale(reader)
    else:
        wanted = f'{launcher_name(victim)} {ENDED_AS[fault]}; restart'
        assert arm.spin_until(lambda: wanted in launched.log_text()[log_before:], WAIT), \
            f'the launcher did not log {wanted!r}'
        note = f'named by the launcher {time.monotonic() - sent:.3f} s after; '
        mine = set(GROUPS[victim])
        assert arm.spin_until(lambda: launched.up() and
                              launched.pids()[GROUPS[victim][0]] != pid, WAIT)
        after = launched.pids()
        assert {n: p for n, p in after.items() if n not in mine} == \
            {n: p for n, p in before.items() if n not in mine}, 'another process died'
        arm.wait_until_ready(WAIT)
        launched.note(f'{victim} restarted and ready; pids {after}')
    assert launched.proc.poll() is None
    if victim == 'control' and fault != 'SIGSTOP':
        # the setpoint went with the decoupler: the new one holds where it found the arm
        # (which fell while no PID ran); the suite follows a setpoint sent again
        held = launched.at_pose()
    assert launched.back_at(held), f'held {held}; {launched.state()}'
    assert launched.restarts(log_before) == (0 if fault == 'SIGSTOP' else 1), \
        'the launcher restarted more than the signalled process (its log above)'
    print(f'\n{victim} {fault}: {note}back within {POSE_TOL} rad '
          f'{time.monotonic() - sent:.2f} s after the signal')


def test_the_docs_state_the_process_case_count():
    text = (Path(__file__).resolve().parents[1] / 'docs' / 'faults.md').read_text()
    assert f'{len(VICTIMS) * len(FAULTS)} process faults' in text
